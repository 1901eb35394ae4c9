"""`searchlight models train`: the shipped run's settings, and where the data is looked for."""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
from pathlib import Path

from drone_agent.training.data import RECIPES
from drone_agent.training.holdout import write_holdout
from drone_agent.training.train import STOCK_ONNX, TrainConfig, train
from drone_agent.vision.detectors.base import models_dir
from searchlight.errors import StartupError

log = logging.getLogger(__name__)

SHIPPED_STEPS = 300
SHIPPED_BATCH = 12
CALIBRATION_CROPS = 96


def repo_root() -> Path:
    return Path(__file__).resolve().parents[2]


def data_root() -> Path:
    """``../shared/data`` beside the repository, or ``$SEARCHLIGHT_DATA_DIR``."""
    return Path(os.environ.get("SEARCHLIGHT_DATA_DIR", repo_root().parent / "shared" / "data"))


def _labelled(folder: Path, what: str) -> Path:
    if not (folder / "labels.json").is_file():
        raise StartupError(
            f"no {what} at {folder} (labels.json missing); give its flag or set SEARCHLIGHT_DATA_DIR"
        )
    return folder


def _data(args: argparse.Namespace) -> tuple[Path, Path, Path, Path]:
    """(training set, land training set, cut-outs, aerial_dev), each checked."""
    data = _labelled(args.data or data_root() / "aerial_train", "training set")
    land = _labelled(args.land or data_root() / "aerial_land", "land training set")
    cutouts = args.cutouts or data_root() / "person_cutouts"
    if not (cutouts / "cutouts.json").is_file():
        raise StartupError(f"no person cut-outs at {cutouts} (cutouts.json missing); give --cutouts")
    dev = _labelled(args.val or data_root() / "aerial_dev", "validation set")
    if args.recipe not in RECIPES:
        raise StartupError(f"--recipe {args.recipe!r}: not one of {', '.join(RECIPES)}")
    return data, land, cutouts, dev


def choose_operating_point(manifest: Path, dev: Path, holdout: Path) -> None:
    """``validate.choose_and_record`` on aerial_dev and the land hold-out; its summary on stdout."""
    from drone_agent.training.validate import choose_and_record

    summary = choose_and_record(manifest, [dev, holdout], holdout, threads=1)
    json.dump(summary, sys.stdout, indent=2)
    sys.stdout.write("\n")


def soup(args: argparse.Namespace) -> int:
    from drone_agent.training.data import load_training_set
    from drone_agent.training.soup import soup as make_soup

    data, land, cutouts, dev = _data(args)
    for m in args.models:
        if not m.is_file():
            raise StartupError(f"{m}: no such file")
    calibration = None
    if not args.no_int8:
        recipe = RECIPES[args.recipe]
        ts = load_training_set(data, land, cutouts, seed=args.seed, patch_shares=recipe.patch_shares)
        calibration = (ts, CALIBRATION_CROPS, args.seed, recipe)
    manifest = make_soup(args.models, args.out, models_dir() / STOCK_ONNX, calibration)
    log.info("soup of %d models: %s", len(args.models), manifest)
    if not args.no_val:
        holdout = write_holdout(land, data, args.out / "holdout_land", RECIPES[args.recipe].reviewed)
        choose_operating_point(manifest, dev, holdout)
    return 0


def run(args: argparse.Namespace) -> int:
    data, land, cutouts, dev = _data(args)
    if args.stride4_head and args.no_context:
        raise StartupError("--stride4-head reads the context step's features: drop --no-context")
    if args.ema is not None and not (0.0 < args.ema < 1.0):
        raise StartupError(f"--ema {args.ema}: a decay between 0 and 1 (0.998: about the last 500 steps)")
    if args.init_from is not None and not args.init_from.is_file():
        raise StartupError(f"--init-from {args.init_from}: no such file")
    tuning = {
        k: v
        for k, v in (
            ("lr", args.lr),
            ("warmup", args.warmup),
            ("validate_every", args.validate_every),
            ("giou", args.giou),
        )
        if v is not None
    }
    if args.steps is not None and args.steps < 0:
        raise StartupError(f"--steps {args.steps}: must be 0 or more (0: export --init-from as it is)")
    for k, v in tuning.items():
        if not (math.isfinite(v) and v > 0) and not (k in ("warmup", "giou") and v == 0):
            raise StartupError(f"--{k.replace('_', '-')} {v}: must be a positive number")
    run_dir = args.run_dir or repo_root() / "out" / "train"
    run_dir.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(run_dir / "train.log")
    handler.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
    logging.getLogger().addHandler(handler)
    holdout = write_holdout(land, data, run_dir / "holdout_land", RECIPES[args.recipe].reviewed)
    out = args.out or models_dir()
    cfg = TrainConfig(
        data=data,
        out_dir=out,
        stock_model=models_dir() / STOCK_ONNX,
        init_from=args.init_from,
        land=land,
        cutouts=cutouts,
        validation=(holdout, dev),
        run_dir=run_dir,
        steps=SHIPPED_STEPS if args.steps is None else args.steps,
        batch=args.batch or SHIPPED_BATCH,
        seed=args.seed,
        ema=args.ema or 0.0,
        threads=args.threads,
        context=not args.no_context,
        fine=args.stride4_head,
        limit_images=args.limit_images,
        calibration_crops=0 if args.no_int8 else CALIBRATION_CROPS,
        augment=RECIPES[args.recipe],
        **tuning,
    )
    log.info("run %s: %s", run_dir, json.dumps(cfg.recipe()))
    res = train(cfg, resume=args.resume)
    log.info("trained in %.0f s (step %d exported): %s", res.seconds, res.selected_step, res.onnx)
    if not args.no_val:
        choose_operating_point(out / f"{res.onnx.stem}.json", dev, holdout)
    return 0
