"""`searchlight models fetch mobilenet-ssd`: download the paper's Caffe model, checked, where online.

`searchlight models train`: fine-tune the aerial person SSD from the training data (PyTorch, the
``train`` extra), export it to ONNX with its static int8 variant, and choose its operating point
on the validation set.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import urllib.request
from pathlib import Path

from searchlight.errors import StartupError

# The MD5 sums are the ones published alongside these files; the sha256 of what was checked is then
# written next to them, and the detector verifies it at every load.
MOBILENET_SSD = {
    "MobileNetSSD_deploy.prototxt": (
        "https://raw.githubusercontent.com/chuanqi305/MobileNet-SSD/master/voc/MobileNetSSD_deploy.prototxt",
        "aa2a13fe1fba2c3b7e067067a6749e7e",
    ),
    "MobileNetSSD_deploy.caffemodel": (
        "https://raw.githubusercontent.com/PINTO0309/MobileNet-SSD-RealSense/master/caffemodel/MobileNetSSD/"
        "MobileNetSSD_deploy.caffemodel",
        "8bed6fa43361685f4c78f1c084be7775",
    ),
}


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    f = sub.add_parser("fetch", help="download a model that is not shipped with Searchlight")
    f.add_argument("model", choices=["mobilenet-ssd"])
    f.add_argument("--dest", type=Path, help="folder (default: the models folder's mobilenet-ssd/)")
    f.add_argument("--timeout", type=float, default=30.0, help="seconds per download")
    t = sub.add_parser(
        "train", help="fine-tune the aerial person SSD (ssdlite-aerial); needs the train extra"
    )
    t.add_argument("--data", type=Path, default=None, help="training set (default: the shared aerial_train)")
    t.add_argument(
        "--land", type=Path, default=None, help="land training set (default: the shared aerial_land)"
    )
    t.add_argument(
        "--cutouts", type=Path, default=None, help="people to paste (default: the shared person_cutouts)"
    )
    t.add_argument("--val", type=Path, default=None, help="validation set (default: the shared aerial_dev)")
    t.add_argument("--out", type=Path, default=None, help="output folder (default: the models folder)")
    t.add_argument(
        "--run-dir", type=Path, default=None, help="checkpoints, log and hold-out folder (default: out/train)"
    )
    t.add_argument("--resume", action="store_true", help="continue the run in --run-dir from its checkpoint")
    t.add_argument("--no-context", action="store_true", help="the two-head network without the top-down step")
    t.add_argument(
        "--stride4-head",
        action="store_true",
        help="a third head at stride 4 for people under 16 px (an FPN's P2 level; needs the context step)",
    )
    t.add_argument(
        "--init-from",
        type=Path,
        default=None,
        metavar="MODEL.onnx",
        help="continue from this fp32 model's weights (one `models train` exported) instead of the stock SSD",
    )
    t.add_argument(
        "--recipe",
        default="land1",
        help="crop recipe: land1, small-land, land-negatives, land-hard, land-annotated, "
        "land-annotated-hard (the shipped runs') and others; see RECIPES in drone_agent/training/data.py",
    )
    t.add_argument("--lr", type=float, default=None, help="peak learning rate (default 1e-3)")
    t.add_argument("--warmup", type=int, default=None, help="linear warm-up steps (default 50)")
    t.add_argument(
        "--giou",
        type=float,
        default=None,
        metavar="WEIGHT",
        help="add WEIGHT x (1 - generalised IoU) of the decoded boxes to the box loss, e.g. 2 (default 0)",
    )
    t.add_argument(
        "--ema",
        type=float,
        default=None,
        metavar="DECAY",
        help="validate and export the weights' moving average with this decay a step, e.g. 0.998 "
        "(default: the last step's weights)",
    )
    t.add_argument(
        "--validate-every", type=int, default=None, help="steps between checkpoint validations (default 100)"
    )
    t.add_argument(
        "--steps",
        type=int,
        default=None,
        help="optimiser steps (default: the shipped run's; 0 with --init-from: re-export, quantise and "
        "validate that model)",
    )
    t.add_argument("--batch", type=int, default=None, help="crops per step")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=2, help="PyTorch threads (the figures depend on it)")
    t.add_argument("--limit-images", type=int, default=0, help="only N training images (smoke tests)")
    t.add_argument("--no-int8", action="store_true", help="skip the static int8 model")
    t.add_argument("--no-val", action="store_true", help="skip choosing the operating point")
    s = sub.add_parser(
        "soup",
        help="average the weights of models that `models train` continued from one start (a weight soup)",
    )
    s.add_argument(
        "models",
        nargs="+",
        type=Path,
        metavar="MODEL.onnx",
        help="fp32 models or soups, each with its manifest",
    )
    s.add_argument("--out", type=Path, required=True, help="output folder")
    s.add_argument("--data", type=Path, default=None, help="training set, for int8 calibration crops")
    s.add_argument(
        "--land", type=Path, default=None, help="land training set (default: the shared aerial_land)"
    )
    s.add_argument("--cutouts", type=Path, default=None, help="people to paste into calibration crops")
    s.add_argument("--val", type=Path, default=None, help="validation set (default: the shared aerial_dev)")
    s.add_argument("--recipe", default="land-negatives", help="crop recipe of the calibration crops")
    s.add_argument("--seed", type=int, default=0, help="seed of the calibration crops")
    s.add_argument("--no-int8", action="store_true", help="skip the static int8 model")
    s.add_argument("--no-val", action="store_true", help="skip choosing the operating point")


def fetch(dest: Path, timeout: float) -> dict[str, str]:
    dest.mkdir(parents=True, exist_ok=True)
    sums: dict[str, str] = {}
    for name, (url, md5) in MOBILENET_SSD.items():
        target = dest / name
        try:
            with urllib.request.urlopen(url, timeout=timeout) as r:
                data = r.read()
        except OSError as e:
            raise StartupError(
                f"cannot download {name} ({e}); offline? copy {name} into {dest} by hand "
                f"(MD5 {md5}) and run this again"
            ) from e
        got = hashlib.md5(data).hexdigest()  # the published checksum is an MD5
        if got != md5:
            raise StartupError(f"{name} from {url}: MD5 {got}, expected {md5}; not saved")
        target.write_bytes(data)
        sums[name] = hashlib.sha256(data).hexdigest()
        print(f"{target}: sha256 {sums[name]}", file=sys.stderr)
    (dest / "sha256.json").write_text(json.dumps(sums, indent=2) + "\n")
    return sums


def run(args: argparse.Namespace) -> int:
    if args.action in ("train", "soup"):
        return train(args)
    from drone_agent.vision.detectors.caffe_ssd import mobilenet_ssd_dir

    fetch(args.dest or mobilenet_ssd_dir(), args.timeout)
    return 0


def train(args: argparse.Namespace) -> int:
    import logging

    try:
        from drone_agent.training import cli
    except ModuleNotFoundError as e:
        raise StartupError(
            f"training needs PyTorch ({e.name} is not installed); "
            "install it with: pip install 'searchlight[train]'"
        ) from e
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    return cli.soup(args) if args.action == "soup" else cli.run(args)
