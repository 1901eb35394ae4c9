"""Hard negatives: the places in the land training frames where the starting model sees a person
that is not there.

At the operating point the false-alarm limit on empty land frames sets the threshold, and the
threshold sets the recall. Random people-free crops rarely land on what fools the network (posts,
bins, bright clothes on a line, shadows), so a recipe with ``hard_focus`` centres part of its
people-free crops on these spots instead (``data.crop_source``).

Mining runs the detector as the product runs it (onnxruntime, whole frame, native scale, network
alone) on every Manipal and AU-AIR training frame, once at the start of a run: the spots depend
only on the starting model and the frames, so a resumed run finds the same ones.
"""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from drone_agent.training.data import FloatArray, Source, TrainingSet
from drone_agent.vision.detectors.aerial_ssd import AerialConfig, AerialSsdDetector

log = logging.getLogger(__name__)

MINED_KINDS = ("mp", "au")
"""Frames whose labels can be trusted to hold every person (HERIDAL crops may not; TinyPerson is sea)."""


def clear_of(boxes: FloatArray, people: FloatArray, margin: float = 0.5) -> npt.NDArray[np.bool_]:
    """Which ``boxes`` lie clear of every labelled person, grown by ``margin`` of its size on each
    side (a box on a person's legs or shadow is a localisation error, not a false person)."""
    if len(boxes) == 0 or len(people) == 0:
        return np.ones(len(boxes), dtype=bool)
    w = (people[:, 2] - people[:, 0])[:, None] * margin
    h = (people[:, 3] - people[:, 1])[:, None] * margin
    bx1, by1, bx2, by2 = (boxes[None, :, i] for i in range(4))
    overlap = (
        (bx2 > people[:, 0:1] - w)
        & (bx1 < people[:, 2:3] + w)
        & (by2 > people[:, 1:2] - h)
        & (by1 < people[:, 3:4] + h)
    )
    return np.asarray(~overlap.any(axis=0))


def mine(
    ts: TrainingSet,
    model: Path,
    manifest: Path,
    min_score: float,
    per_frame: int = 16,
    threads: int = 2,
    reviewed: bool = False,
) -> int:
    """Set ``Source.hard`` on every frame of ``MINED_KINDS``: at most ``per_frame`` of the model's
    boxes scored ``min_score`` or more away from the labelled people (and, if ``reviewed``, from
    the unlabelled ones), best first. Returns how many."""
    det = AerialSsdDetector(
        AerialConfig(
            threshold=min_score,
            threads=threads,
            model_path=str(model),
            manifest_path=str(manifest),
            warm_up=False,
            proposals=False,
        )
    )
    total = 0
    try:
        for kind in MINED_KINDS:
            for s in ts.sources.get(kind, []):
                s.hard = spots(det, s, per_frame, reviewed)
                total += len(s.hard)
    finally:
        det.close()
    log.info("hard negatives: %d spots at score >= %.2f in the land training frames", total, min_score)
    return total


def spots(det: AerialSsdDetector, s: Source, per_frame: int, reviewed: bool = False) -> FloatArray:
    bgr = np.ascontiguousarray(cv2.cvtColor(s.image, cv2.COLOR_RGB2BGR), dtype=np.uint8)
    found = sorted(det.detect(bgr), key=lambda d: -d.score)
    boxes: FloatArray = np.array([d.xyxy() for d in found], dtype=np.float64).reshape(-1, 4)
    people = np.concatenate([s.boxes, s.unlabelled]) if reviewed else s.boxes
    return boxes[clear_of(boxes, people)][:per_frame]
