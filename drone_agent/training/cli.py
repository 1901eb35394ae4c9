"""`searchlight models train`: the shipped run's settings, and where the data is looked for."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

from drone_agent.errors import StartupError
from drone_agent.training.train import STOCK_ONNX, TrainConfig, train
from drone_agent.vision.detectors.base import models_dir

log = logging.getLogger(__name__)

SHIPPED_STEPS = 500
SHIPPED_BATCH = 16


def data_root() -> Path:
    """``../shared/data`` beside the repository, or ``$SEARCHLIGHT_DATA_DIR``."""
    repo = Path(__file__).resolve().parents[2]
    return Path(os.environ.get("SEARCHLIGHT_DATA_DIR", repo.parent / "shared" / "data"))


def run(args: argparse.Namespace) -> int:
    data = args.data or data_root() / "aerial_train"
    if not (data / "labels.json").is_file():
        raise StartupError(
            f"no training set at {data} (labels.json missing); give --data or set SEARCHLIGHT_DATA_DIR"
        )
    out = args.out or models_dir()
    cfg = TrainConfig(
        data=data,
        out_dir=out,
        stock_model=models_dir() / STOCK_ONNX,
        steps=args.steps or SHIPPED_STEPS,
        batch=args.batch or SHIPPED_BATCH,
        seed=args.seed,
        threads=args.threads,
        limit_images=args.limit_images,
        calibration_crops=0 if args.no_int8 else 96,
        checkpoint=args.checkpoint,
    )
    res = train(cfg)
    log.info("trained in %.0f s: %s", res.seconds, res.onnx)
    if not args.no_val:
        from drone_agent.training.validate import choose_and_record

        val = args.val or data_root() / "aerial_dev"
        summary = choose_and_record(out / f"{res.onnx.stem}.json", val, data, threads=1)
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
    return 0
