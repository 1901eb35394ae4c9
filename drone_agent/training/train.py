"""Fine-tune the aerial SSD: seeded training loop, ONNX export, static int8, manifest.

    searchlight models train            # the shipped model, from ../shared/data/aerial_train

One numpy generator makes every crop and one torch seed every initial weight, with a fixed
thread count, so a run is repeatable on the same machine (CPU kernels are deterministic at a fixed
thread count; another CPU may differ in the last bits).
"""

from __future__ import annotations

import copy
import json
import logging
import math
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from drone_agent.training.data import AugmentConfig, Sample, TrainingSet, load_training_set, make_sample
from drone_agent.training.loss import AnchorGrid, match, ssd_loss
from drone_agent.training.model import AerialSsd, load_stock_weights
from drone_agent.vision.detectors.aerial_ssd import AnchorLayer, aerial_anchors
from drone_agent.vision.detectors.base import sha256_file
from drone_agent.vision.detectors.nms import nms
from drone_agent.vision.detectors.ssd import decode_boxes
from drone_agent.vision.evaluate import ScoredBoxes, evaluate

log = logging.getLogger(__name__)

AERIAL_ANCHORS: tuple[AnchorLayer, ...] = (
    AnchorLayer(8, ((12.0, 6.0), (20.0, 10.0), (12.0, 12.0))),
    AnchorLayer(16, ((32.0, 16.0), (52.0, 26.0), (32.0, 32.0))),
)
"""Anchor (height, width) px: people stand about twice as tall as wide in oblique drone views; the
square ones catch people seen from straight above or lying down."""

ZOOMED_TEXTURED = AugmentConfig(tp_scale=(1.5, 5.0), texture_fraction=0.3, paste_ellipse=0.5)
"""Issue 8's recipe, not shipped (models/README.md): TinyPerson zoomed 1.5-5x, a third of the crops
on scikit-image photographs, people pasted without a halo; run with ``holdout_every=10``."""

STOCK_ONNX = "ssdlite_mobilenet_v2_person.onnx"
NAME = "ssdlite_aerial"

# The mode the shipped model runs in, chosen on the validation set (models/README.md): colour-anomaly
# proposals verified on 128 px crops at 1.5x, merged with the whole frame. A retrained model is
# validated, and its threshold chosen, in the same mode.
PROPOSAL_MODE = {"crop": 128, "zoom": 1.5, "max_proposals": 24, "whole_frame": True}


@dataclass(frozen=True, slots=True)
class TrainConfig:
    data: Path
    out_dir: Path
    stock_model: Path
    steps: int = 3000
    batch: int = 16
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup: int = 50
    seed: int = 0
    threads: int = 2
    limit_images: int = 0
    """Only this many training images (0: all); for smoke tests."""
    calibration_crops: int = 96
    """Training crops the int8 model is calibrated on (0: no int8 model)."""
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    log_every: int = 50
    checkpoint: Path | None = None
    """Where to save the weights every ``checkpoint_every`` steps (to look at a run in progress)."""
    checkpoint_every: int = 100
    holdout_every: int = 0
    """Every n-th training image is held out to judge checkpoints (0, the shipped run: none, and the
    last step is exported)."""
    eval_every: int = 50
    """Steps between judgements on the held-out crops; the best one is exported."""
    eval_crops: int = 128
    eval_augment: AugmentConfig = field(
        default_factory=lambda: AugmentConfig(
            tp_scale=(1.5, 5.0), paste_ellipse=0.5, texture_fraction=0.0, colour=False, flip=False
        )
    )
    """How the held-out crops are cut (people mostly 12-60 px): fixed whatever the training recipe,
    so runs compare."""


@dataclass(slots=True)
class TrainResult:
    onnx: Path
    int8: Path | None
    losses: list[float]
    seconds: float
    images: int
    persons: int
    crops: int
    selected_step: int = 0
    """The step whose weights were exported (the last unless a held-out set chose another)."""
    holdout: dict[int, float] = field(default_factory=dict)
    """Held-out AP50 by step."""


def samples_to_batch(
    samples: list[Sample], grid: AnchorGrid
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    images = torch.from_numpy(np.stack([s.image for s in samples]).astype(np.float32))
    labels, targets = zip(*(match(grid, s.boxes, s.ignore) for s in samples), strict=True)
    return images, torch.from_numpy(np.stack(labels)), torch.from_numpy(np.stack(targets))


def lr_at(step: int, cfg: TrainConfig) -> float:
    """Linear warm-up, then cosine decay to zero."""
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    t = (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup)
    return cfg.lr * 0.5 * (1 + math.cos(math.pi * min(t, 1.0)))


def build_model(stock_model: Path, seed: int) -> AerialSsd:
    torch.manual_seed(seed)
    model = AerialSsd()
    load_stock_weights(model, stock_model)
    return model


@dataclass(slots=True)
class Holdout:
    """Fixed crops from the held-out images, and the AP50 the model reaches on them."""

    samples: list[Sample]
    anchors: npt.NDArray[np.float32]

    @staticmethod
    def build(held: TrainingSet, cfg: TrainConfig) -> Holdout:
        rng = np.random.default_rng(cfg.seed + 2)
        side = cfg.eval_augment.crop
        samples = [make_sample(held, rng, cfg.eval_augment) for _ in range(cfg.eval_crops)]
        return Holdout(samples, aerial_anchors(AERIAL_ANCHORS, (side, side)))

    def ap50(self, model: AerialSsd, min_score: float = 0.05) -> float:
        found = []
        side = self.samples[0].image.shape[0]
        with torch.no_grad():
            for i in range(0, len(self.samples), 16):
                chunk = self.samples[i : i + 16]
                box, logits = model(torch.from_numpy(np.stack([s.image for s in chunk]).astype(np.float32)))
                for enc, lg, s in zip(box.numpy(), logits.numpy(), chunk, strict=True):
                    found.append(_detections(enc, lg, self.anchors, side, s, min_score))
        rep = evaluate(found, [s.boxes for s in self.samples])
        return float(rep.ap50 or 0.0)


def _detections(
    enc: npt.NDArray[np.float32],
    logits: npt.NDArray[np.float32],
    anchors: npt.NDArray[np.float32],
    side: int,
    s: Sample,
    min_score: float,
) -> ScoredBoxes:
    """As the detector decodes them; those centred in an ignore region count neither way."""
    scores = 1.0 / (1.0 + np.exp(-logits[:, 1].astype(np.float64)))
    idx = np.flatnonzero(scores >= min_score)
    b = decode_boxes(enc[idx], anchors[idx]) * side
    xyxy = np.stack([b[:, 1], b[:, 0], b[:, 3], b[:, 2]], axis=1).astype(np.float64)
    keep = np.asarray(nms(xyxy, scores[idx], 0.45, 200), dtype=np.intp)
    xyxy, sc = xyxy[keep].reshape(-1, 4), scores[idx][keep]
    if len(s.ignore) and len(xyxy):
        cx, cy = (xyxy[:, 0] + xyxy[:, 2]) / 2, (xyxy[:, 1] + xyxy[:, 3]) / 2
        g = s.ignore
        inside = (
            (cx[:, None] >= g[None, :, 0])
            & (cx[:, None] <= g[None, :, 2])
            & (cy[:, None] >= g[None, :, 1])
            & (cy[:, None] <= g[None, :, 3])
        ).any(axis=1)
        xyxy, sc = xyxy[~inside], sc[~inside]
    return ScoredBoxes(xyxy, sc)


def train_model(
    cfg: TrainConfig, ts: TrainingSet | None = None, held: TrainingSet | None = None
) -> tuple[AerialSsd, list[float], float, TrainingSet, dict[int, float]]:
    """The training loop alone: the fine-tuned model (the held-out set's best checkpoint, if one is
    given), the loss of every step, seconds taken, the set, and the held-out AP50 by step."""
    torch.set_num_threads(cfg.threads)
    torch.use_deterministic_algorithms(True)
    if ts is None:
        ts, held = load_training_set(
            cfg.data, cfg.limit_images, cfg.holdout_every, textures=cfg.augment.texture_fraction > 0
        )
    holdout = Holdout.build(held, cfg) if held is not None and held.tp else None
    scores: dict[int, float] = {}
    best: tuple[float, dict[str, torch.Tensor]] | None = None
    rng = np.random.default_rng(cfg.seed)
    model = build_model(cfg.stock_model, cfg.seed)
    frozen = model.frozen_prefix()
    for m in frozen:
        for p in m.parameters():
            p.requires_grad_(False)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    grid = AnchorGrid.build(AERIAL_ANCHORS, cfg.augment.crop)
    losses: list[float] = []
    t0 = time.perf_counter()
    model.train()
    for step in range(cfg.steps):
        batch = [make_sample(ts, rng, cfg.augment) for _ in range(cfg.batch)]
        images, labels, targets = samples_to_batch(batch, grid)
        for g in opt.param_groups:
            g["lr"] = lr_at(step, cfg)
        box, logits = model(images)
        parts = ssd_loss(box, logits, labels, targets)
        opt.zero_grad(set_to_none=True)
        parts.total.backward()  # type: ignore[no-untyped-call]  # torch leaves backward() unannotated
        torch.nn.utils.clip_grad_norm_(params, 10.0)
        opt.step()
        losses.append(float(parts.total.detach()))
        if cfg.checkpoint is not None and (step + 1) % cfg.checkpoint_every == 0:
            torch.save(model.state_dict(), cfg.checkpoint)
        if (
            holdout is not None
            and cfg.eval_every
            and ((step + 1) % cfg.eval_every == 0 or step == cfg.steps - 1)
        ):
            model.eval()
            ap = scores[step + 1] = holdout.ap50(model)
            model.train()
            # Ties go to the later step: it has seen more data.
            if best is None or ap >= best[0]:
                best = (ap, copy.deepcopy(model.state_dict()))
            log.info("step %d held-out AP50 %.4f (best %.4f)", step + 1, ap, best[0])
        if cfg.log_every and (step % cfg.log_every == 0 or step == cfg.steps - 1):
            recent = losses[-cfg.log_every :]
            log.info(
                "step %d/%d loss %.4f (cls %.4f box %.4f, %d positives) %.0f s",
                step,
                cfg.steps,
                sum(recent) / len(recent),
                float(parts.cls),
                float(parts.box),
                parts.positives,
                time.perf_counter() - t0,
            )
    if best is not None:
        model.load_state_dict(best[1])
    model.eval()
    return model, losses, time.perf_counter() - t0, ts, scores


def export_onnx(model: AerialSsd, path: Path, example_hw: tuple[int, int] = (320, 320)) -> Path:
    """ONNX (opset 13) with dynamic batch, height and width; sides must be multiples of 16."""
    model.eval()
    x = torch.zeros((1, *example_hw, 3), dtype=torch.float32)
    path.parent.mkdir(parents=True, exist_ok=True)
    with torch.no_grad():
        torch.onnx.export(
            model,
            (x,),
            str(path),
            dynamo=False,
            input_names=["image"],
            output_names=["box_encodings", "class_logits"],
            dynamic_axes={
                "image": {0: "batch", 1: "height", 2: "width"},
                "box_encodings": {0: "batch", 1: "anchors"},
                "class_logits": {0: "batch", 1: "anchors"},
            },
            opset_version=13,
            do_constant_folding=True,
        )
    return path


def calibration_crops(
    ts: TrainingSet, n: int, seed: int, cfg: AugmentConfig
) -> list[npt.NDArray[np.float32]]:
    """Training crops without colour jitter, the int8 model's calibration inputs."""
    rng = np.random.default_rng(seed + 1)
    plain = AugmentConfig(**{**asdict(cfg), "colour": False, "flip": False})
    return [make_sample(ts, rng, plain).image[None].astype(np.float32) for _ in range(n)]


def quantize(fp32: Path, int8: Path, crops: list[npt.NDArray[np.float32]]) -> Path:
    """Static int8 QDQ, per-channel weights, uint8 activations, MinMax on the calibration crops."""
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(CalibrationDataReader):  # type: ignore[misc]  # onnxruntime ships no type hints
        def __init__(self) -> None:
            self.it: Iterator[npt.NDArray[np.float32]] = iter(crops)

        def get_next(self) -> dict[str, npt.NDArray[np.float32]] | None:
            x = next(self.it, None)
            return None if x is None else {"image": x}

    pre = int8.with_name(int8.stem + "_pre.onnx")
    quant_pre_process(str(fp32), str(pre), skip_symbolic_shape=True)
    try:
        quantize_static(
            str(pre),
            str(int8),
            Reader(),
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
        )
    finally:
        pre.unlink(missing_ok=True)
    return int8


def manifest_for(cfg: TrainConfig, res: TrainResult) -> dict[str, Any]:
    m: dict[str, Any] = {
        "name": "ssdlite-aerial-person",
        "file": res.onnx.name,
        "sha256": sha256_file(res.onnx),
        "source": {
            "base": f"{STOCK_ONNX} (stock SSDLite-MobileNetV2 person, MIT): backbone and first box predictor",
            "training_data": "aerial_train: TinyPerson-derived frames (CC BY 4.0 as declared by the Roboflow "
            "uploader; TinyPerson itself states no licence) and AU-AIR sample frames (non-commercial)",
            "licence": "weights derived from MIT-licensed weights, trained on CC BY 4.0 and non-commercial "
            "data: treat as research / non-commercial use",
        },
        "classes": {"1": "person"},
        "person_class": 1,
        "input": {
            "name": "image",
            "layout": "NHWC",
            "shape": [None, None, None, 3],
            "dtype": "float32",
            "colour": "RGB",
            "range": "0..255; the frame scaled by operating_point.scale and padded with black (bottom, "
            "right) to multiples of 16",
            "normalisation": "inside the graph: x * 2/255 - 1",
        },
        "outputs": {
            "box_encodings": "N x K x 4 (ty, tx, th, tw), Faster R-CNN coder, scales (10, 10, 5, 5)",
            "class_logits": "N x K x 2 (background, person); score = sigmoid(person logit)",
        },
        "anchors": {
            "generator": "grid: per layer, anchors centred on each cell of stride px, (height, width) px; "
            "layer by layer, row-major, anchor fastest",
            "layers": [
                {"stride": a.stride, "sizes_hw": [list(s) for s in a.sizes_hw]} for a in AERIAL_ANCHORS
            ],
        },
        "training": {
            "command": "searchlight models train",
            "steps": cfg.steps,
            "batch": cfg.batch,
            "crop": cfg.augment.crop,
            "crops_seen": res.crops,
            "lr": cfg.lr,
            "seed": cfg.seed,
            "threads": cfg.threads,
            "images": res.images,
            "persons": res.persons,
            "seconds": round(res.seconds, 1),
            "final_loss": round(float(np.mean(res.losses[-50:])), 4) if res.losses else None,
            "augment": {k: v for k, v in asdict(cfg.augment).items()},
            "selected_step": res.selected_step,
            "holdout": {
                "rule": f"every {cfg.holdout_every}th training image held out; the step with the best AP50 "
                f"on {cfg.eval_crops} fixed crops of them (checked every {cfg.eval_every} steps) is exported",
                "ap50_by_step": {str(k): round(v, 4) for k, v in res.holdout.items()},
            }
            if res.holdout
            else None,
        },
        "operating_point": {"threshold": 0.5, "scale": 1.0, "tiles": None, "proposals": dict(PROPOSAL_MODE)},
    }
    if res.int8 is not None:
        m["int8"] = {
            "file": res.int8.name,
            "sha256": sha256_file(res.int8),
            "quantisation": "onnxruntime.quantization.quantize_static, QDQ, per-channel, weights int8 "
            "(symmetric), activations uint8, MinMax calibration",
            "calibration": f"{cfg.calibration_crops} training crops ({cfg.augment.crop} px, "
            "no colour jitter)",
        }
    return m


def write_manifest(path: Path, manifest: dict[str, Any]) -> None:
    path.write_text(json.dumps(manifest, indent=2) + "\n")


def train(cfg: TrainConfig) -> TrainResult:
    """Train, export, quantise and write the manifest (operating point still the default)."""
    model, losses, seconds, ts, holdout = train_model(cfg)
    onnx_path = export_onnx(model, cfg.out_dir / f"{NAME}.onnx")
    int8_path = None
    if cfg.calibration_crops:
        crops = calibration_crops(ts, cfg.calibration_crops, cfg.seed, cfg.augment)
        int8_path = quantize(onnx_path, cfg.out_dir / f"{NAME}_int8.onnx", crops)
    selected = max(holdout, key=lambda k: (holdout[k], k)) if holdout else cfg.steps
    res = TrainResult(
        onnx_path,
        int8_path,
        losses,
        seconds,
        ts.images,
        ts.persons,
        cfg.steps * cfg.batch,
        selected_step=selected,
        holdout=holdout,
    )
    write_manifest(cfg.out_dir / f"{NAME}.json", manifest_for(cfg, res))
    return res
