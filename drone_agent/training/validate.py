"""Choose the aerial SSD's operating point on the validation set and record it, with the figures.

The rule is fixed in advance, not tuned: the score threshold that maximises F2 (recall weighted
twice precision, since a missed person costs a search far more than a second look at a false
alarm) on the validation set, among thresholds that keep false alarms on the training set's empty
frames at most ``max_false_alarms`` per frame. Only numpy and onnxruntime: no PyTorch here.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from drone_agent.vision.detectors.aerial_ssd import AerialConfig, create_aerial
from drone_agent.vision.detectors.base import Detector
from drone_agent.vision.evaluate import LabelledImage, ScoredBoxes, evaluate, load_dataset, match

MIN_SCORE = 0.05
THRESHOLDS = tuple(round(0.05 + 0.01 * i, 2) for i in range(91))


def run_detector(det: Detector, images: list[LabelledImage]) -> tuple[list[ScoredBoxes], float]:
    """Detections on every image, and the mean milliseconds per image."""
    found = []
    total = 0.0
    for im in images:
        frame = cv2.imread(str(im.file))
        if frame is None:
            raise OSError(f"cannot read {im.file}")
        t0 = time.perf_counter()
        dets = det.detect(np.asarray(frame, dtype=np.uint8))
        total += time.perf_counter() - t0
        found.append(
            ScoredBoxes(
                np.array([d.xyxy() for d in dets], dtype=np.float64).reshape(-1, 4),
                np.array([d.score for d in dets], dtype=np.float64),
            )
        )
    return found, 1000.0 * total / max(len(images), 1)


def false_alarms_per_frame(found: list[ScoredBoxes], threshold: float) -> float:
    """On frames without people every detection is a false alarm."""
    return sum(int((f.scores >= threshold).sum()) for f in found) / max(len(found), 1)


def f2_by_threshold(
    found: list[ScoredBoxes], truths: list[np.ndarray]
) -> dict[float, tuple[float, float, float]]:
    """threshold -> (precision, recall, F2)."""
    m = match(found, truths)
    out = {}
    for t in THRESHOLDS:
        above = m.scores >= t
        tp = int((m.tp & above).sum())
        n = int(above.sum())
        p = tp / n if n else 0.0
        r = tp / m.n_positive if m.n_positive else 0.0
        f2 = 5 * p * r / (4 * p + r) if p + r else 0.0
        out[t] = (p, r, f2)
    return out


def choose_threshold(
    found: list[ScoredBoxes],
    truths: list[np.ndarray],
    empty_found: list[ScoredBoxes],
    max_false_alarms: float = 0.5,
) -> float:
    """The rule: max F2 on the validation detections among thresholds with at most
    ``max_false_alarms`` per empty training frame (the highest threshold when none qualifies)."""
    curve = f2_by_threshold(found, truths)
    allowed = [t for t in THRESHOLDS if false_alarms_per_frame(empty_found, t) <= max_false_alarms] or [
        THRESHOLDS[-1]
    ]
    return max(allowed, key=lambda t: (curve[t][2], t))


def report(
    found: list[ScoredBoxes], images: list[LabelledImage], threshold: float, ms: float
) -> dict[str, Any]:
    rep = evaluate(found, [im.persons for im in images], threshold=threshold)

    def r(x: float | None) -> float | None:
        return None if x is None else round(x, 4)

    return {
        "ap50": r(rep.ap50),
        "precision": r(rep.precision),
        "recall": r(rep.recall),
        "threshold": threshold,
        "false_alarms_per_frame": r(rep.false_alarms_per_frame),
        "ap50_by_height": {k: r(v) for k, v in rep.ap50_by_height.items()},
        "persons_by_height": rep.persons_by_height,
        "ms_per_frame": round(ms, 1),
        "images": rep.images,
        "persons": rep.persons,
    }


def choose_and_record(
    manifest_path: Path, val_dir: Path, train_dir: Path, threads: int = 1, max_false_alarms: float = 0.5
) -> dict[str, Any]:
    """Evaluate fp32 (and int8) in the manifest's mode (scale, proposals), choose the threshold,
    write both into the manifest."""
    manifest = json.loads(manifest_path.read_text())
    val = load_dataset(val_dir)
    empty = [im for im in load_dataset(train_dir) if len(im.persons) == 0]
    truths = [im.persons for im in val]
    summary: dict[str, Any] = {}
    variants = ["fp32"] + (["int8"] if "int8" in manifest else [])
    found_by: dict[str, tuple[list[ScoredBoxes], float, list[ScoredBoxes]]] = {}
    for variant in variants:
        det = create_aerial(
            AerialConfig(
                variant=variant, threshold=MIN_SCORE, threads=threads, manifest_path=str(manifest_path)
            )
        )
        found, ms = run_detector(det, val)
        neg, _ = run_detector(det, empty)
        found_by[variant] = (found, ms, neg)
    found, _, neg = found_by["fp32"]
    threshold = choose_threshold(found, truths, neg, max_false_alarms)
    old = manifest.get("operating_point", {})
    mode = "whole frame" if not old.get("proposals") else "colour-anomaly proposals on zoomed crops"
    manifest["operating_point"] = {
        "threshold": threshold,
        "scale": old.get("scale", 1.0),
        "tiles": None,
        "proposals": old.get("proposals"),
        "rule": f"{mode} at the manifest's scale; the threshold maximising F2 on the validation set "
        f"with at most {max_false_alarms} false alarms per empty training frame",
        "chosen_on": val_dir.name,
    }
    validation: dict[str, Any] = {}
    for variant, (f, vms, n) in found_by.items():
        validation[variant] = report(f, val, threshold, vms) | {
            "false_alarms_per_empty_training_frame": round(false_alarms_per_frame(n, threshold), 3),
            "empty_training_frames": len(n),
            "threads": threads,
        }
    if "int8" in validation:
        a, b = validation["fp32"]["ap50"], validation["int8"]["ap50"]
        manifest["int8"]["drift"] = {"ap50_fp32": a, "ap50_int8": b, "ap50_difference": round(b - a, 4)}
    manifest["validation"] = {"data": val_dir.name} | validation
    manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
    summary = {"operating_point": manifest["operating_point"], "validation": manifest["validation"]}
    return summary
