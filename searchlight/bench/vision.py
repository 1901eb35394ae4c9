"""`searchlight bench detector`: every detector and runtime on the same frames, interleaved; then the
vision pipeline against the detector alone and against a naive serial loop, on the same video; the
vision process's memory with the default detector on camera-sized frames; and the default
detector's compute per frame, projected onto Raspberry Pi boards.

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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drone_agent.vision.capture import FrameSource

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
    parser.add_argument("--no-rss", action="store_true", help="skip the memory probes")
    parser.add_argument(
        "--no-compare", action="store_true", help="skip the table of every detector (memory and compute only)"
    )
    parser.add_argument(
        "--rss-frames", type=int, default=20, help="results the vision-process memory probe waits for"
    )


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
    from drone_agent.vision.detectors import Detector, create
    from searchlight.errors import StartupError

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

    from drone_agent.jpeg import encode_jpeg
    from drone_agent.vision.annotate import annotate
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
    vw, vh = (int(v) for v in args.video_size.lower().split("x"))
    video_frames, _ = load_frames(args.data, 30, (vw, vh))
    compute = detector_compute((vh, vw))
    log.info("default detector: %s GMAC per %dx%d frame", compute["gmac_per_frame"], vw, vh)
    rss = None if args.no_rss else vision_process_memory(video_frames, args.rss_frames)
    log.info("vision process memory: %s", rss)
    if args.no_compare:
        json.dump({**compute, "rss_mb": rss}, sys.stdout)
        sys.stdout.write("\n")
        return 0
    log.info("benchmarking on %d frames of %s at %dx%d", len(frames), src, w, h)
    detectors = bench_detectors(frames, rss=not args.no_rss)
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
        **compute,
        "rss_mb": rss,
    }
    json.dump(result, sys.stdout)
    sys.stdout.write("\n")
    return 0


# Effective throughput of a Raspberry Pi's four CPU cores on depthwise-separable networks, in GMAC/s:
# MobileNetV2 (0.30 GMAC at 224x224) timed by ncnn's benchncnn, 4 threads, fp32 (Tencent/ncnn,
# benchmark/README.md: Pi 3 Model B+ 1.4 GHz 111.7 ms, Pi 4 Model B 1.8 GHz 61.9 ms). The Pi 3B
# runs the same Cortex-A53 at 1.2 GHz: the 3B+ figure scaled by clock. For the Pi 5, Raspberry Pi's
# launch figure of two to three times the Pi 4's CPU performance (its announcement, September
# 2023): the midpoint. onnxruntime is no faster: on a Pi 5 ncnn fp32 ran a median 2.1x faster than
# onnxruntime fp32 over 13 detectors (visionanalysis.org, "ncnn FP32 vs ONNX FP32 on RPi5"), so
# these projections are what an ncnn-class runtime would reach, an upper bound for this one.
MOBILENET_V2_GMAC = 0.30
BOARD_THROUGHPUT_GMAC_S: dict[str, float] = {
    "pi3b": round(MOBILENET_V2_GMAC / 0.1117 * 1.2 / 1.4, 2),
    "pi4": round(MOBILENET_V2_GMAC / 0.0619, 2),
    "pi5": round(MOBILENET_V2_GMAC / 0.0619 * 2.5, 2),
}
THROUGHPUT_SOURCE = (
    "ncnn benchncnn MobileNetV2 (0.30 GMAC), 4 threads fp32: Pi 3B+ 111.7 ms (Pi 3B: scaled to 1.2 GHz), "
    "Pi 4 61.9 ms (Tencent/ncnn benchmark/README.md); Pi 5: 2.5x the Pi 4 (Raspberry Pi: 2-3x CPU). "
    "onnxruntime fp32 measured about 2x slower than ncnn on a Pi 5: an upper bound for it"
)


def conv_gmac(model: Path, shape: tuple[int, ...]) -> float:
    """Multiply-accumulates (10^9) of every Conv and Gemm in one run of ``model`` on an input of
    ``shape``, from the shapes onnxruntime itself used (its profiler records each node's input and
    output shapes; graph optimisations are off so that every node is the model's own)."""
    import numpy as np
    import onnxruntime as ort

    with tempfile.TemporaryDirectory(prefix="searchlight-gmac-") as tmp:
        so = ort.SessionOptions()
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
        so.enable_profiling = True
        so.profile_file_prefix = str(Path(tmp) / "profile")
        so.log_severity_level = 3
        sess = ort.InferenceSession(str(model), so, providers=["CPUExecutionProvider"])
        sess.run(None, {sess.get_inputs()[0].name: np.zeros(shape, np.float32)})
        events = json.loads(Path(sess.end_profiling()).read_text())
    macs = 0
    for e in events:
        a = e.get("args", {})
        if e.get("cat") != "Node" or not str(e.get("name", "")).endswith("_kernel_time"):
            continue
        shapes = [next(iter(d.values())) for d in a.get("input_type_shape", [])]
        out = [next(iter(d.values())) for d in a.get("output_type_shape", [])]
        if a.get("op_name") == "Conv":  # weights: (out channels, in channels / groups, kh, kw)
            _, cin_g, kh, kw = shapes[1]
            macs += int(np.prod(out[0])) * cin_g * kh * kw
        elif a.get("op_name") == "Gemm":  # (M x K) x (K x N)
            macs += int(np.prod(out[0])) * int(shapes[0][-1])
    return macs / 1e9


def network_passes(det: Any, frame_hw: tuple[int, int]) -> list[tuple[str, tuple[int, int], int]]:
    """(what, input frame size, how many) of the frames ``det`` gives its network for one camera
    frame: the whole frame and the proposal crops (at most ``max_proposals``) or tiles."""
    from drone_agent.vision.tiling import ProposalDetector, TiledDetector, tile_grid

    if isinstance(det, ProposalDetector):
        side = round(min(det.cfg.crop, *frame_hw) * det.cfg.zoom)
        crops = [("proposal", (side, side), det.cfg.max_proposals)]
        whole = [("whole_frame", frame_hw, 1)] if det.cfg.whole_frame else []
        return whole + crops
    if isinstance(det, TiledDetector):
        grid = tile_grid(*frame_hw, det.cfg.tile, det.cfg.overlap)
        x1, y1, x2, y2 = grid[0]
        whole = [("whole_frame", frame_hw, 1)] if det.cfg.whole_frame else []
        return [*whole, ("tile", (y2 - y1, x2 - x1), len(grid))]
    return [("whole_frame", frame_hw, 1)]


def detector_compute(frame_hw: tuple[int, int]) -> dict[str, Any]:
    """GMAC per camera frame of the default detector at its operating point, counted on the calls it
    really makes (strips with their margins, crops in batches), and the frame rate that projects to
    on a Pi 3B, 4 and 5."""
    import numpy as np

    from drone_agent.vision.detector_choice import default_detector
    from drone_agent.vision.detectors.ssd_common import SsdBase

    choice = default_detector()
    det = choice.create()
    net = getattr(det, "inner", det)
    if not isinstance(net, SsdBase) or net.model_path is None:
        return {"gmac_per_frame": None, "projected_fps": None, "throughput_gmac_s": BOARD_THROUGHPUT_GMAC_S}
    cache: dict[tuple[int, ...], float] = {}
    passes = []
    total = 0.0
    for what, hw, count in network_passes(det, frame_hw):
        input_hw = net.preprocess(np.zeros((*hw, 3), np.uint8)).shape[:2]
        gmac = 0.0
        for _, n, rows, _ in net.runs((input_hw[0], input_hw[1]), count):
            shape = (n, rows[1] - rows[0], input_hw[1], 3)
            if shape not in cache:
                cache[shape] = conv_gmac(net.model_path, shape)
            gmac += cache[shape]
        passes.append({"pass": what, "size": [hw[1], hw[0]], "count": count, "gmac": round(gmac, 3)})
        total += gmac
    net.close()
    return {
        "detector": choice.name,
        "gmac_per_frame": round(total, 3),
        "gmac_passes": passes,
        "projected_fps": {b: round(t / total, 3) for b, t in BOARD_THROUGHPUT_GMAC_S.items()},
        "throughput_gmac_s": BOARD_THROUGHPUT_GMAC_S,
        "throughput_source": THROUGHPUT_SOURCE,
    }


HEAVY_MODULES = (
    "scipy",
    "torch",
    "pydantic",
    "sqlalchemy",
    "fastapi",
    "skimage",
    "matplotlib",
    "PIL",
    "viser",
)
"""Packages the vision process never needs: each costs it memory (scipy alone about 30 MB)."""


@dataclass
class ModuleCensus(FrameSource):
    """A source that, once open in the vision process, writes the names of the modules that process
    has imported to ``path`` (one a line); otherwise ``inner`` itself."""

    inner: FrameSource
    path: str
    _written: bool = field(default=False, init=False, repr=False)

    def __post_init__(self) -> None:
        self.live = self.inner.live

    def open(self) -> None:
        self.inner.open()

    def read(self) -> Any:
        frame = self.inner.read()
        if not self._written:  # after the first frame: the detector and the source are both loaded
            Path(self.path).write_text("\n".join(sorted(sys.modules)))
            self._written = True
        return frame

    def close(self) -> None:
        self.inner.close()

    def start(self) -> None:
        self.inner.start()

    def stop(self) -> None:
        self.inner.stop()


def process_rss_mb(pid: int) -> tuple[float, float]:
    """(resident, peak resident) MB of process ``pid`` from /proc."""
    out = {"VmRSS": 0.0, "VmHWM": 0.0}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            key, _, value = line.partition(":")
            if key in out:
                out[key] = float(value.split()[0]) / 1024.0
    return out["VmRSS"], out["VmHWM"]


def vision_process_memory(frames: list[Any], results: int) -> dict[str, Any]:
    """Resident memory of the vision process running the default detector at its operating point,
    as the agent starts it, on a looping recording of ``frames``: steady (the median after the first
    quarter of the results) and peak, and the heavy modules it imported."""
    import statistics

    from drone_agent.vision.capture import VideoCaptureSource
    from drone_agent.vision.detector_choice import default_detector
    from drone_agent.vision.pipeline import VisionPipeline

    choice = default_detector()
    with tempfile.TemporaryDirectory(prefix="searchlight-rss-") as tmp:
        video = Path(tmp) / "camera.avi"
        write_video(frames, len(frames), video)
        census = Path(tmp) / "modules.txt"
        source = ModuleCensus(VideoCaptureSource(str(video), loop=True, realtime=True), str(census))
        samples: list[float] = []
        with VisionPipeline(source, choice.pipeline_config()) as vp:
            assert vp.pid is not None
            last = 0
            while len(samples) < results:
                r = vp.wait_result(last, timeout_s=60)
                if r is None:
                    break
                last = r.seq
                samples.append(process_rss_mb(vp.pid)[0])
            peak = process_rss_mb(vp.pid)[1]
        modules = census.read_text().split() if census.exists() else []
    heavy = sorted({m.split(".")[0] for m in modules} & set(HEAVY_MODULES))
    steady = samples[len(samples) // 4 :]
    h, w = frames[0].shape[:2]
    return {
        "steady": round(statistics.median(steady), 1) if steady else None,
        "peak": round(peak, 1),
        "results": len(samples),
        "frame_size": [w, h],
        "detector": choice.name,
        "heavy_modules": heavy,
    }
