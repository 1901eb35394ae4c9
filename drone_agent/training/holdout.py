"""The land hold-out as a labelled folder, and whole-frame validation of a model in training.

``write_holdout`` gathers the held-out scene groups (``splits``) into one folder that ``searchlight
eval --data`` reads: the Manipal frames and AU-AIR empty frames by relative path, the HERIDAL crops
rescaled to the 1280x720 scale. ``FrameValidator`` scores an exported checkpoint on such folders as
the detector runs it (whole frame, native scale, network alone), to pick checkpoints.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from drone_agent.training.splits import HELD_OUT_GROUPS, HR_SCALE, scene_group
from drone_agent.training.unlabelled import unlabelled_in
from drone_agent.vision.detectors.aerial_ssd import AerialConfig, AerialSsdDetector
from drone_agent.vision.evaluate import LabelledImage, detect_all, evaluate, load_dataset


def write_holdout(land_dir: Path, train_dir: Path, dest: Path, reviewed: bool = False) -> Path:
    """``dest/labels.json`` over the held-out groups of aerial_land and aerial_train; returns
    ``dest``. If ``reviewed``, frames known to show a person their labels miss are left out."""
    dest.mkdir(parents=True, exist_ok=True)
    entries = []
    for im in load_dataset(land_dir) + load_dataset(train_dir):
        if scene_group(im.file.name) not in HELD_OUT_GROUPS:
            continue
        if reviewed and len(unlabelled_in(im.file.name)):
            continue
        if im.file.name.startswith("hr_"):
            img = im.read()
            h, w = round(im.height * HR_SCALE), round(im.width * HR_SCALE)
            small = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
            cv2.imwrite(str(dest / im.file.name), small, [cv2.IMWRITE_JPEG_QUALITY, 95])
            name, boxes = im.file.name, im.persons * HR_SCALE
        else:
            name, boxes, h, w = os.path.relpath(im.file, dest), im.persons, im.height, im.width
        entries.append({"file": name, "width": w, "height": h, "persons": np.round(boxes, 2).tolist()})
    labels = {
        "images": entries,
        "source": f"held-out scene groups {sorted(HELD_OUT_GROUPS)} of aerial_land and aerial_train; "
        f"HERIDAL crops scaled by {HR_SCALE}",
        "license": "as the source sets: research / non-commercial",
    }
    (dest / "labels.json").write_text(json.dumps(labels, indent=1) + "\n")
    return dest


@dataclass(slots=True)
class FrameSet:
    name: str
    frames: list[npt.NDArray[np.uint8]]
    """BGR, as the camera gives them."""
    truths: list[npt.NDArray[np.float64]]


def load_frames(name: str, images: list[LabelledImage]) -> FrameSet:
    return FrameSet(name, [im.read() for im in images], [im.persons for im in images])


@dataclass(frozen=True, slots=True)
class FrameValidator:
    """Scores an exported checkpoint with the detector itself (onnxruntime, whole frame, native
    scale, network alone): what the product would see, and ten times faster than PyTorch here."""

    sets: tuple[FrameSet, ...]
    manifest: Path
    """A manifest with the same anchors (the shipped one): only its anchors and input are read."""
    threads: int = 1
    min_score: float = 0.05
    threshold: float = 0.5

    def scores(self, onnx_path: Path) -> dict[str, dict[str, float | None]]:
        """Per set: AP50, and recall and false alarms per empty frame at ``threshold``."""
        det = AerialSsdDetector(
            AerialConfig(
                threshold=self.min_score,
                threads=self.threads,
                model_path=str(onnx_path),
                manifest_path=str(self.manifest),
                warm_up=False,
                proposals=False,
            )
        )
        res: dict[str, dict[str, float | None]] = {}
        for fs in self.sets:
            found, _ = detect_all(det, fs.frames)
            rep = evaluate(found, fs.truths, threshold=self.threshold)
            res[fs.name] = {
                "ap50": rep.ap50,
                "recall": rep.recall,
                "fa_per_empty": rep.false_alarms_per_empty_frame,
            }
        det.close()
        return res


def selection_score(scores: dict[str, dict[str, float | None]]) -> float:
    """What picks the checkpoint: the mean AP50 over the validation sets."""
    aps = [float(s["ap50"] or 0.0) for s in scores.values()]
    return sum(aps) / max(len(aps), 1)
