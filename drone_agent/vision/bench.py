"""`searchlight bench detector`: every detector and runtime on the same frames, interleaved; then the
vision pipeline against the detector alone and against a naive serial loop, on the same video.

One JSON object on stdout; progress on stderr. Frames are the aerial development images resized to
640x480 where the shared data set is present, else synthetic scenes.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

# (registry name, runtime label, threads)
CONFIGS: list[tuple[str, str, int]] = [
    ("ssdlite", "onnxruntime-fp32", 1),
    ("ssdlite", "onnxruntime-fp32", 2),
    ("ssdlite-int8", "onnxruntime-int8", 1),
    ("ssdlite-int8", "onnxruntime-int8", 2),
    ("ssdlite-opencv", "opencv-dnn-fp32", 1),
    ("hog", "opencv-hog", 1),
    ("haar", "opencv-haar", 1),
    ("mobilenet-ssd", "opencv-dnn-caffe", 1),
]


BLOCK = 5


def default_data() -> Path:
    root = Path(__file__).resolve().parents[2]
    return Path(os.environ.get("SEARCHLIGHT_DATA_DIR", root.parent / "shared" / "data")) / "aerial_dev"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", type=Path, default=None, help="folder of images (default: aerial_dev)")
    parser.add_argument("--frames", type=int, default=30, help="frames per detector (default 30)")
    parser.add_argument("--size", default="640x480", help="frame size WxH (default 640x480)")
    parser.add_argument("--video-frames", type=int, default=240, help="frames in the pipeline video")
    parser.add_argument(
        "--video-size",
        default="1280x720",
        help="pipeline video frame size WxH (default 1280x720, the camera's)",
    )
    parser.add_argument("--no-pipeline", action="store_true", help="detectors only")
    parser.add_argument("--no-rss", action="store_true", help="skip the per-detector memory probes")


def load_frames(data: Path | None, n: int, size: tuple[int, int]) -> tuple[list[Any], str]:
    import cv2
    import numpy as np

    from drone_agent.vision.capture import SyntheticScene

    folder = data or default_data()
    files = sorted(folder.glob("*.jpg")) if folder.is_dir() else []
    if files:
        imgs = [
            np.asarray(
                cv2.resize(np.asarray(cv2.imread(str(f))), size, interpolation=cv2.INTER_AREA), np.uint8
            )
            for f in files
        ]
        src = f"{folder.name} ({len(files)} images, resized)"
    else:
        scene = SyntheticScene(*size)
        imgs = [scene(i * 7) for i in range(30)]
        src = "synthetic scenes"
    return [imgs[i % len(imgs)] for i in range(n)], src


def rss_probe(name: str, threads: int, size: tuple[int, int]) -> float | None:
    """Peak RSS (MB) of a fresh process that loads one detector and runs it on a few frames."""
    code = (
        "import numpy as np\n"
        "from drone_agent.vision.detectors import create\n"
        "from drone_agent.vision.pipeline import peak_rss_kb\n"
        f"d = create({name!r}, threads={threads})\n"
        f"f = (np.random.default_rng(0).random(({size[1]}, {size[0]}, 3)) * 255).astype(np.uint8)\n"
        "for _ in range(5): d.detect(f)\n"
        "print(peak_rss_kb())\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    if r.returncode != 0:
        return None
    return round(float(r.stdout.strip().splitlines()[-1]) / 1024.0, 1)


def bench_detectors(frames: list[Any], rss: bool) -> list[dict[str, Any]]:
    from drone_agent.errors import StartupError
    from drone_agent.vision.detectors import Detector, create

    dets: list[tuple[tuple[str, str, int], Detector]] = []
    for cfg in CONFIGS:
        name, _, threads = cfg
        try:
            dets.append((cfg, create(name, threads=threads)))
        except StartupError as e:
            log.warning("skipping %s: %s", name, e)
    totals = [0.0] * len(dets)
    # Interleaved in blocks: every detector runs on frames i..i+BLOCK before any moves on, so a burst
    # of load from elsewhere on the machine falls on all of them alike; within a block each runs in
    # steady state (frame-by-frame alternation measured each one with the others' data in its caches,
    # 10-15 % slower than it runs in the product).
    for start in range(0, len(frames), BLOCK):
        for k, (_, d) in enumerate(dets):
            t0 = time.perf_counter()
            for f in frames[start : start + BLOCK]:
                d.detect(f)
            totals[k] += time.perf_counter() - t0
    size = (frames[0].shape[1], frames[0].shape[0])
    out = []
    for (cfg, d), total in zip(dets, totals, strict=True):
        name, runtime, threads = cfg
        ms = 1000 * total / len(frames)
        out.append(
            {
                "name": name,
                "runtime": runtime,
                "threads": threads,
                "ms_per_frame": round(ms, 2),
                "fps": round(1000 / ms, 1),
                "peak_rss_mb": rss_probe(name, threads, size) if rss else None,
                "stages_ms": d.timer.summary(),
            }
        )
        log.info("%s %s x%d: %.1f ms/frame", name, runtime, threads, ms)
    return out


def write_video(frames: list[Any], n: int, path: Path) -> None:
    import cv2

    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (w, h))
    for i in range(n):
        vw.write(frames[i % len(frames)])
    vw.release()


def decode_all(path: Path) -> list[Any]:
    import cv2

    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        out.append(f)
    cap.release()
    return out


def bench_pipeline(frames: list[Any], n: int) -> dict[str, Any]:
    import cv2
    import numpy as np

    from drone_agent.vision.annotate import annotate, encode_jpeg
    from drone_agent.vision.capture import VideoCaptureSource
    from drone_agent.vision.detectors import create
    from drone_agent.vision.pipeline import PipelineConfig, VisionPipeline

    with tempfile.TemporaryDirectory(prefix="searchlight-bench-") as tmp:
        video = Path(tmp) / "bench.avi"
        write_video(frames, n, video)
        decoded = decode_all(video)
        det = create("ssdlite", threads=1)

        def alone() -> float:
            t0 = time.perf_counter()
            for f in decoded:
                det.detect(f)
            return len(decoded) / (time.perf_counter() - t0)

        def serial() -> float:
            cap = cv2.VideoCapture(str(video))
            k = 0
            t0 = time.perf_counter()
            while True:
                ok, f = cap.read()
                if not ok:
                    break
                frame = np.asarray(f, dtype=np.uint8)
                encode_jpeg(annotate(frame, det.detect(frame), f"#{k}"))
                k += 1
            cap.release()
            return k / (time.perf_counter() - t0)

        def pipeline() -> tuple[float, float, dict[str, int]]:
            cfg = PipelineConfig(detector="ssdlite", detector_config={"threads": 1})
            with VisionPipeline(VideoCaptureSource(str(video)), cfg) as vp:
                first = vp.wait_result(0, timeout_s=30)
                assert first is not None, "the pipeline produced nothing"
                t0 = time.perf_counter()
                last = first
                while True:
                    r = vp.wait_result(last.seq, timeout_s=5)
                    if r is None:
                        break
                    last = r
                    t1 = time.perf_counter()
                c = last.counters
                fps = (last.seq - first.seq) / (t1 - t0) if last.seq > first.seq else 0.0
                return (
                    fps,
                    c.peak_rss_mb,
                    {
                        "captured": c.captured,
                        "dropped_capture": c.dropped_capture,
                        "dropped_encode": c.dropped_encode,
                        "published": c.published,
                    },
                )

        # Interleaved three times, best of each: the machine is shared, and the best run is the least
        # disturbed (the pipeline needs both cores, so it suffers most from other load).
        a, s, p = [], [], []
        for _ in range(3):
            a.append(alone())
            s.append(serial())
            p.append(pipeline())
        best_p = max(p, key=lambda x: x[0])
        res = {
            "fps": round(best_p[0], 1),
            "detector_alone_fps": round(max(a), 1),
            "serial_fps": round(max(s), 1),
            "over_detector_alone": round(best_p[0] / max(a), 3),
            "over_serial": round(best_p[0] / max(s), 3),
            "vision_process_peak_rss_mb": round(best_p[1], 1),
            "frames": len(decoded),
            "frame_size": [decoded[0].shape[1], decoded[0].shape[0]],
            "counters": best_p[2],
            "detector": "ssdlite (onnxruntime fp32, 1 thread)",
        }
        log.info("pipeline %s", res)
        return res


def run(args: argparse.Namespace) -> int:
    w, h = (int(v) for v in args.size.lower().split("x"))
    frames, src = load_frames(args.data, args.frames, (w, h))
    log.info("benchmarking on %d frames of %s at %dx%d", len(frames), src, w, h)
    detectors = bench_detectors(frames, rss=not args.no_rss)
    vw, vh = (int(v) for v in args.video_size.lower().split("x"))
    video_frames, _ = load_frames(args.data, 30, (vw, vh))
    by = {(d["name"], d["threads"]): d["fps"] for d in detectors}
    ssd = by.get(("ssdlite", 1))

    def ratio(other: str) -> float | None:
        o = by.get((other, 1))
        return round(ssd / o, 2) if ssd and o else None

    result: dict[str, Any] = {
        # Other work on the machine shows up here; figures taken under load are not comparable.
        "load_average_1min_at_end": round(os.getloadavg()[0], 2),
        "frames": len(frames),
        "frame_size": [w, h],
        "source": src,
        "cpu_count": os.cpu_count(),
        "detectors": detectors,
        "ratios": {
            "ssd_over_hog": ratio("hog"),
            "ssd_over_haar": ratio("haar"),
            "paper": "3 fps vs 1 vs 0.053",
        },
        "pipeline": None if args.no_pipeline else bench_pipeline(video_frames, args.video_frames),
    }
    json.dump(result, sys.stdout)
    sys.stdout.write("\n")
    return 0
