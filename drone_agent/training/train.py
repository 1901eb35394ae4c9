"""Fine-tune the aerial SSD: seeded, resumable training loop, ONNX export, static int8, manifest.

    searchlight models train --run-dir out/train            # the shipped model
    searchlight models train --run-dir out/train --resume   # continue a stopped run

One numpy generator makes every crop and one torch seed every initial weight, with a fixed
thread count, so a run is repeatable on the same machine (CPU kernels are deterministic at a fixed
thread count; another CPU may differ in the last bits). A checkpoint holds the weights, the
optimiser, the step and both generators' states, so a resumed run continues the same stream.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from drone_agent.training import hard_negatives
from drone_agent.training.data import AugmentConfig, Sample, TrainingSet, load_training_set, make_sample
from drone_agent.training.holdout import FrameValidator, load_frames, selection_score
from drone_agent.training.loss import AnchorGrid, match, ssd_loss
from drone_agent.training.model import AerialSsd, load_onnx_weights, load_stock_weights
from drone_agent.training.quantization import quantize
from drone_agent.training.validate import PROPOSAL_MODE
from drone_agent.training.weight_average import WeightAverage
from drone_agent.vision.detectors.aerial_ssd import MANIFEST, AnchorLayer
from drone_agent.vision.detectors.base import sha256_file
from drone_agent.vision.evaluate import load_dataset
from searchlight.errors import StartupError

log = logging.getLogger(__name__)

AERIAL_ANCHORS: tuple[AnchorLayer, ...] = (
    AnchorLayer(8, ((12.0, 6.0), (20.0, 10.0), (12.0, 12.0))),
    AnchorLayer(16, ((32.0, 16.0), (52.0, 26.0), (32.0, 32.0))),
)
"""Anchor (height, width) px: people stand about twice as tall as wide in oblique drone views; the
square ones catch people seen from straight above or lying down."""
FINE_ANCHORS = AnchorLayer(4, ((8.0, 4.0), (10.0, 10.0), (14.0, 7.0)))
"""The stride-4 head's (``AerialSsd(fine=True)``): people 6-16 px tall, the ones the stride-8 head
sees as one cell."""


def anchor_layers_for(fine: bool) -> tuple[AnchorLayer, ...]:
    """The anchors of the network's outputs, in their order."""
    return (FINE_ANCHORS, *AERIAL_ANCHORS) if fine else AERIAL_ANCHORS


STOCK_ONNX = "ssdlite_mobilenet_v2_person.onnx"
NAME = "ssdlite_aerial"

CHECKPOINT = "checkpoint.pt"
BEST = "best.pt"

# Recipe keys added after checkpoints were written, with the value those checkpoints ran with.
RECIPE_DEFAULTS: dict[str, Any] = {"giou": 0.0, "augment": {"paste": {"group": 0.0}, "reviewed": False}}


def with_defaults(written: dict[str, Any], defaults: dict[str, Any] = RECIPE_DEFAULTS) -> dict[str, Any]:
    """A checkpoint's recipe with the keys it predates filled in (nested dicts merged)."""
    out = dict(written)
    for k, v in defaults.items():
        if k not in out:
            out[k] = v
        elif isinstance(v, dict) and isinstance(out[k], dict):
            out[k] = with_defaults(out[k], v)
    return out


@dataclass(frozen=True, slots=True)
class TrainConfig:
    data: Path
    """aerial_train (TinyPerson, AU-AIR)."""
    out_dir: Path
    """Where the ONNX files and the manifest are written."""
    stock_model: Path
    init_from: Path | None = None
    """An ONNX model that ``export_onnx`` wrote (the shipped one): training continues from its
    weights instead of the stock SSD's."""
    land: Path | None = None
    """aerial_land (its held-out scene groups are never trained on)."""
    cutouts: Path | None = None
    """person_cutouts, pasted into land crops."""
    validation: tuple[Path, ...] = ()
    """Labelled folders that pick the checkpoint (the land hold-out, aerial_dev): never trained on."""
    run_dir: Path | None = None
    """Checkpoints, the best weights and the land hold-out folder (None: nothing saved on the way)."""
    steps: int = 300
    batch: int = 12
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup: int = 50
    giou: float = 0.0
    """Weight of the generalised-IoU term on the positives' decoded boxes (``ssd_loss``; 0: smooth L1
    on the encodings alone, as every run before land17)."""
    ema: float = 0.0
    """Validate and export the moving average of the weights, with this decay a step
    (``WeightAverage``; 0: the weights as the last step left them)."""
    seed: int = 0
    threads: int = 2
    context: bool = True
    """The stride-8 head also sees the stride-16 features (``AerialSsd``)."""
    fine: bool = False
    """A third head at stride 4 (``AerialSsd(fine=True)``)."""
    limit_images: int = 0
    """Only this many training images (0: all); for smoke tests."""
    tp_patches: int = 600
    """At most this many TinyPerson people are cut out for pasting (GrabCut takes a few ms each)."""
    calibration_crops: int = 96
    """Training crops the int8 model is calibrated on (0: no int8 model)."""
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    log_every: int = 25
    checkpoint_every: int = 25
    validate_every: int = 100
    """Steps between whole-frame validations; the best one is exported."""

    def recipe(self) -> dict[str, Any]:
        """What a resumed run must share with the checkpoint (not where files go or how it logs)."""
        keep = (
            "steps",
            "batch",
            "lr",
            "weight_decay",
            "warmup",
            "giou",
            "ema",
            "seed",
            "context",
            "fine",
            "limit_images",
            "tp_patches",
        )
        # The starting weights by content, so a resumed run refuses a changed file under the same name.
        init = sha256_file(self.init_from) if self.init_from is not None else None
        return (
            {k: getattr(self, k) for k in keep}
            | {"augment": json.loads(json.dumps(asdict(self.augment)))}
            | {"init_from": init}
        )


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
    """The step whose weights were exported (the last unless validation chose another)."""
    validation: dict[int, dict[str, Any]] = field(default_factory=dict)
    """Whole-frame validation figures by step."""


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


def build_model(
    stock_model: Path, seed: int, context: bool = False, init_from: Path | None = None, fine: bool = False
) -> AerialSsd:
    """The network from the stock SSD's weights, then, if given, every weight ``init_from`` holds."""
    torch.manual_seed(seed)
    model = AerialSsd(context=context, fine=fine)
    load_stock_weights(model, stock_model)
    if init_from is not None:
        n = load_onnx_weights(model, init_from)
        log.info("weights from %s (%d tensors)", init_from, n)
    return model


@dataclass(slots=True)
class RunState:
    """Everything a stopped run needs to continue as if it had not stopped."""

    model: AerialSsd
    opt: torch.optim.Optimizer
    rng: np.random.Generator
    step: int = 0
    losses: list[float] = field(default_factory=list)
    seconds: float = 0.0
    validation: dict[int, dict[str, Any]] = field(default_factory=dict)
    best_step: int = 0
    best_score: float = -1.0
    average: WeightAverage | None = None

    @contextmanager
    def exported_weights(self) -> Iterator[AerialSsd]:
        """The model with the weights a run validates and exports: the average where it keeps one."""
        if self.average is None:
            yield self.model
        else:
            with self.average.applied(self.model):
                yield self.model

    def save(self, path: Path, recipe: dict[str, Any]) -> None:
        """Atomically: a run killed while saving keeps its previous checkpoint."""
        tmp = path.with_name(path.name + ".tmp")
        torch.save(
            {
                "recipe": recipe,
                "step": self.step,
                "model": self.model.state_dict(),
                "optimizer": self.opt.state_dict(),
                "numpy_rng": self.rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(),
                "losses": self.losses,
                "seconds": self.seconds,
                "validation": self.validation,
                "best_step": self.best_step,
                "best_score": self.best_score,
                "average": self.average.state_dict() if self.average is not None else None,
            },
            tmp,
        )
        os.replace(tmp, path)

    def load(self, path: Path, recipe: dict[str, Any]) -> None:
        ck = torch.load(path, weights_only=False)
        written = with_defaults(ck["recipe"])
        if written != recipe:
            diff = sorted(k for k in set(recipe) | set(written) if recipe.get(k) != written.get(k))
            raise StartupError(
                f"{path} was written by another recipe (differs in {', '.join(diff)}); "
                "use another --run-dir or the same settings"
            )
        self.model.load_state_dict(ck["model"])
        self.opt.load_state_dict(ck["optimizer"])
        self.rng.bit_generator.state = ck["numpy_rng"]
        torch.set_rng_state(ck["torch_rng"])
        self.step, self.losses, self.seconds = ck["step"], ck["losses"], ck["seconds"]
        self.validation = {int(k): v for k, v in ck["validation"].items()}
        self.best_step, self.best_score = ck["best_step"], ck["best_score"]
        if self.average is not None:
            self.average.load_state_dict(ck["average"])


def run_manifest(cfg: TrainConfig) -> Path:
    """The shipped manifest with this network's anchors (the shipped model's may be another
    network's: two heads or three), beside the checkpoints: what the detector needs to run them."""
    m = json.loads((cfg.stock_model.parent / MANIFEST).read_text())
    m["anchors"]["layers"] = anchors_json(anchor_layers_for(cfg.fine))
    manifest = (cfg.run_dir or cfg.out_dir) / "validate.json"
    manifest.parent.mkdir(parents=True, exist_ok=True)
    write_manifest(manifest, m)
    return manifest


def validator(cfg: TrainConfig, manifest: Path) -> FrameValidator | None:
    """Whole-frame validation on ``cfg.validation``, the checkpoints run with ``manifest``
    (``run_manifest``); None without validation sets."""
    sets = tuple(load_frames(folder.name, load_dataset(folder)) for folder in cfg.validation)
    if not sets:
        return None
    return FrameValidator(sets, manifest, threads=cfg.threads)


def anchors_json(layers: tuple[AnchorLayer, ...]) -> list[dict[str, Any]]:
    return [{"stride": a.stride, "sizes_hw": [list(s) for s in a.sizes_hw]} for a in layers]


def train_model(
    cfg: TrainConfig, ts: TrainingSet | None = None, resume: bool = False
) -> tuple[AerialSsd, RunState, TrainingSet]:
    """The training loop alone, from the checkpoint in ``cfg.run_dir`` if ``resume``: the model with
    the best validated weights (the last if nothing validates), the run's state, and the set."""
    torch.set_num_threads(cfg.threads)
    torch.use_deterministic_algorithms(True)
    if cfg.run_dir is not None:
        cfg.run_dir.mkdir(parents=True, exist_ok=True)
    if ts is None:
        ts = load_training_set(
            cfg.data,
            cfg.land,
            cfg.cutouts,
            cfg.limit_images,
            cfg.tp_patches,
            cfg.seed,
            cfg.augment.patch_shares,
        )
    log.info(
        "training set: %s images, %d persons, %d people to paste",
        {k: len(v) for k, v in ts.sources.items()},
        ts.persons,
        len(ts.patches),
    )
    manifest = run_manifest(cfg)
    val = validator(cfg, manifest)
    model = build_model(cfg.stock_model, cfg.seed, cfg.context, cfg.init_from, cfg.fine)
    if cfg.augment.hard_focus > 0:
        # With the starting weights, also when resuming: the same spots as the run began with.
        start = export_onnx(model, (cfg.run_dir or cfg.out_dir) / "start.onnx")
        hard_negatives.mine(
            ts,
            start,
            manifest,
            cfg.augment.hard_min_score,
            threads=cfg.threads,
            reviewed=cfg.augment.reviewed,
        )
    for m in model.frozen_prefix():
        for p in m.parameters():
            p.requires_grad_(False)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    state = RunState(model, opt, np.random.default_rng(cfg.seed))
    if cfg.ema:
        state.average = WeightAverage(model, cfg.ema)
    ck_path = cfg.run_dir / CHECKPOINT if cfg.run_dir is not None else None
    best_path = cfg.run_dir / BEST if cfg.run_dir is not None else None
    if resume:
        if ck_path is None or not ck_path.is_file():
            raise StartupError(f"nothing to resume: no {CHECKPOINT} in {cfg.run_dir}")
        state.load(ck_path, cfg.recipe())
        log.info("resumed at step %d of %d", state.step, cfg.steps)
    grid = AnchorGrid.build(anchor_layers_for(cfg.fine), cfg.augment.crop)
    anchors = torch.from_numpy(grid.boxes.astype(np.float32))
    best_weights: dict[str, torch.Tensor] | None = None
    model.train()
    t0 = time.perf_counter() - state.seconds
    while state.step < cfg.steps:
        step = state.step
        batch = [make_sample(ts, state.rng, cfg.augment) for _ in range(cfg.batch)]
        images, labels, targets = samples_to_batch(batch, grid)
        for g in opt.param_groups:
            g["lr"] = lr_at(step, cfg)
        box, logits = model(images)
        parts = ssd_loss(box, logits, labels, targets, anchors=anchors, giou_weight=cfg.giou)
        opt.zero_grad(set_to_none=True)
        parts.total.backward()  # type: ignore[no-untyped-call]  # torch leaves backward() unannotated
        torch.nn.utils.clip_grad_norm_(params, 10.0)
        opt.step()
        if state.average is not None:
            state.average.update(model)
        state.losses.append(float(parts.total.detach()))
        state.step = step + 1
        state.seconds = time.perf_counter() - t0
        if cfg.log_every and (step % cfg.log_every == 0 or state.step == cfg.steps):
            recent = state.losses[-cfg.log_every :]
            log.info(
                "step %d/%d loss %.4f (cls %.4f box %.4f, %d positives) %.0f s",
                state.step,
                cfg.steps,
                sum(recent) / len(recent),
                float(parts.cls),
                float(parts.box),
                parts.positives,
                state.seconds,
            )
        if (
            val is not None
            and cfg.validate_every
            and (state.step % cfg.validate_every == 0 or state.step == cfg.steps)
        ):
            scratch = (cfg.run_dir or cfg.out_dir) / "validate.onnx"
            with state.exported_weights() as exported:
                scores = val.scores(export_onnx(exported, scratch))
                score = selection_score(scores)
                state.validation[state.step] = {"score": score, "sets": scores}
                # Ties go to the later step: it has seen more data.
                if score >= state.best_score:
                    state.best_score, state.best_step = score, state.step
                    best_weights = {k: v.detach().clone() for k, v in exported.state_dict().items()}
                    if best_path is not None:
                        torch.save(best_weights, best_path)
            model.train()
            log.info(
                "step %d validation %s score %.4f (best %.4f at %d)",
                state.step,
                json.dumps(scores),
                score,
                state.best_score,
                state.best_step,
            )
            state.seconds = time.perf_counter() - t0
        if ck_path is not None and (state.step % cfg.checkpoint_every == 0 or state.step == cfg.steps):
            state.save(ck_path, cfg.recipe())
    if best_weights is None and best_path is not None and best_path.is_file() and state.best_step:
        best_weights = torch.load(best_path)
    if best_weights is not None:
        model.load_state_dict(best_weights)
    else:
        state.best_step = state.step
        if state.average is not None:
            model.load_state_dict(state.average.shadow)
    model.eval()
    return model, state, ts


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
    plain = replace(cfg, colour=False, flip=False, jpeg_prob=0.0)
    return [make_sample(ts, rng, plain).image[None].astype(np.float32) for _ in range(n)]


FP32_LAYERS = ("stem",)
"""Layers the int8 model keeps in fp32: the first convolution, where int8 lost the most. On the
land2 weights, cascade at 0.62, aerial_dev AP50 (fp32 0.278): all int8 0.217; block 0 in fp32
0.211; the stem and block 0 0.266; the stem alone 0.281. The stem reads the normalised image
(3 channels), so its 5 % of the multiply-adds (0.20 of 4.29 G at 1280x720) gain little from int8:
interleaved at 2 threads, the cascade ran 501 ms a frame against 575 ms all int8 (a loaded machine:
within its noise). The heads in fp32 changed nothing (score error against fp32 on land frames)."""


def manifest_for(cfg: TrainConfig, res: TrainResult) -> dict[str, Any]:
    m: dict[str, Any] = {
        "name": "ssdlite-aerial-person",
        "file": res.onnx.name,
        "sha256": sha256_file(res.onnx),
        "source": {
            "base": f"{STOCK_ONNX} (stock SSDLite-MobileNetV2 person, MIT): backbone and first box predictor"
            + (
                ", by way of the model in training.init_from, which this run continued"
                if cfg.init_from
                else ""
            ),
            "training_data": "aerial_train: TinyPerson-derived frames (CC BY 4.0 as declared by the Roboflow "
            "uploader; TinyPerson itself states no licence) and AU-AIR sample frames (non-commercial); "
            "aerial_land: Manipal-UAV frames (GPL-3.0 repository, academic / research use only) and "
            "HERIDAL crops (CC BY 3.0; the repository CC BY-NC 4.0); person_cutouts: COCO train2017 "
            "(annotations CC BY 4.0, images under their Flickr licences, packaging GPL-3.0)",
            "licence": "weights derived from MIT-licensed weights, trained on CC BY, CC BY-NC, GPL-3.0 "
            "and research-only data: research / non-commercial use only",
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
            "layers": anchors_json(anchor_layers_for(cfg.fine)),
        },
        "training": {
            "command": "searchlight models train",
            "init_from": {"file": cfg.init_from.name, "sha256": sha256_file(cfg.init_from)}
            if cfg.init_from is not None
            else None,
            "context": cfg.context,
            "fine": cfg.fine,
            "steps": cfg.steps,
            "batch": cfg.batch,
            "crop": cfg.augment.crop,
            "crops_seen": res.crops,
            "lr": cfg.lr,
            "giou": cfg.giou,
            "ema": cfg.ema,
            "seed": cfg.seed,
            "threads": cfg.threads,
            "images": res.images,
            "persons": res.persons,
            "seconds": round(res.seconds, 1),
            "final_loss": round(float(np.mean(res.losses[-50:])), 4) if res.losses else None,
            "augment": {k: v for k, v in asdict(cfg.augment).items()},
            "selected_step": res.selected_step,
            "validation": {
                "rule": f"every {cfg.validate_every} steps the network alone, whole frame at native scale, "
                "on " + ", ".join(p.name for p in cfg.validation) + "; the step with the best mean AP50 is "
                "exported",
                "by_step": {str(k): v for k, v in res.validation.items()},
            }
            if res.validation
            else None,
        },
        "operating_point": {"threshold": 0.5, "scale": 1.0, "tiles": None, "proposals": dict(PROPOSAL_MODE)},
    }
    if res.int8 is not None:
        m["int8"] = int8_entry(res.int8, cfg.calibration_crops, cfg.augment.crop)
    return m


def int8_entry(int8: Path, crops: int, crop_px: int) -> dict[str, Any]:
    """The manifest's ``int8``: the file and how ``quantize`` made it."""
    return {
        "file": int8.name,
        "sha256": sha256_file(int8),
        "quantisation": "onnxruntime.quantization.quantize_static, QDQ, per-channel, weights int8 "
        f"(symmetric), activations uint8, MinMax calibration; kept fp32: {', '.join(FP32_LAYERS)}",
        "calibration": f"{crops} training crops ({crop_px} px, no colour jitter)",
    }


def write_manifest(path: Path, manifest: dict[str, Any]) -> None:
    path.write_text(json.dumps(manifest, indent=2) + "\n")


def train(cfg: TrainConfig, resume: bool = False) -> TrainResult:
    """Train (or finish a stopped run), export, quantise and write the manifest (operating point
    still the default)."""
    model, state, ts = train_model(cfg, resume=resume)
    onnx_path = export_onnx(model, cfg.out_dir / f"{NAME}.onnx")
    int8_path = None
    if cfg.calibration_crops:
        crops = calibration_crops(ts, cfg.calibration_crops, cfg.seed, cfg.augment)
        int8_path = quantize(onnx_path, cfg.out_dir / f"{NAME}_int8.onnx", crops, keep_fp32=FP32_LAYERS)
    res = TrainResult(
        onnx_path,
        int8_path,
        state.losses,
        state.seconds,
        ts.images,
        ts.persons,
        cfg.steps * cfg.batch,
        selected_step=state.best_step,
        validation=state.validation,
    )
    write_manifest(cfg.out_dir / f"{NAME}.json", manifest_for(cfg, res))
    return res
