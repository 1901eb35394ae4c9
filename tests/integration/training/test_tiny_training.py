"""Tiny training runs on synthetic land crops: the loss falls, the export matches PyTorch, a stopped
run resumes exactly where it was, and validation keeps the best checkpoint."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

pytest.importorskip("torch")

import onnxruntime as ort
import torch

from drone_agent.training.data import AugmentConfig, Source, TrainingSet, load_training_set, make_sample
from drone_agent.training.loss import AnchorGrid, ssd_loss
from drone_agent.training.synthesis import PasteConfig, patches_from_boxes
from drone_agent.training.train import (
    AERIAL_ANCHORS,
    BEST,
    CHECKPOINT,
    FP32_LAYERS,
    TrainConfig,
    anchor_layers_for,
    build_model,
    export_onnx,
    samples_to_batch,
    train,
    train_model,
)
from drone_agent.vision.detectors.base import models_dir
from searchlight.errors import StartupError

STOCK = models_dir() / "ssdlite_mobilenet_v2_person.onnx"
CROP = 96

pytestmark = pytest.mark.skipif(not STOCK.is_file(), reason=f"stock SSD not found at {STOCK}")


def grass_frame(rng: np.random.Generator, people: int, hw: tuple[int, int] = (192, 256)) -> tuple[Any, Any]:
    """A grass-coloured frame with dark red, person-sized figures; their boxes."""
    h_img, w_img = hw
    img = np.clip(rng.normal((70, 120, 60), 12, (h_img, w_img, 3)), 0, 255).astype(np.uint8)
    boxes = []
    for _ in range(people):
        h = int(rng.integers(14, 30))
        w = max(5, h // 2)
        x, y = int(rng.integers(4, w_img - w - 4)), int(rng.integers(4, h_img - h - 4))
        img[y : y + h, x : x + w] = (200, 40, 40)
        img[y : y + h // 4, x + w // 4 : x + w - w // 4] = (220, 180, 150)
        boxes.append([x, y, x + w, y + h])
    return img, np.asarray(boxes, dtype=np.float64).reshape(-1, 4)


def synthetic_set(seed: int = 0) -> TrainingSet:
    """Two land frames with people, one without, one sea-like frame: every kind but HERIDAL."""
    rng = np.random.default_rng(seed)
    mp = [Source(*grass_frame(rng, 6), 1.0, "mp") for _ in range(2)]
    au = [Source(grass_frame(rng, 0)[0], np.zeros((0, 4)), 1.0, "au")]
    tp = [Source(*grass_frame(rng, 5), 1.0, "tp")]
    patches = [p for s in mp for p in patches_from_boxes(s.image, s.boxes, min_height=12)]
    return TrainingSet({"tp": tp, "mp": mp, "au": au, "hr": []}, patches)


def small_augment() -> AugmentConfig:
    return AugmentConfig(
        crop=CROP,
        tp_scale=(1.0, 1.2),
        mp_scale=(0.8, 1.2),
        au_scale=(0.8, 1.0),
        paste=PasteConfig(count=(1, 3), height=(12.0, 28.0)),
    )


def tiny_config(tmp_path: Path, **extra: Any) -> TrainConfig:
    """A few steps on two-crop batches of the synthetic set: seconds on a CPU."""
    base: dict[str, Any] = dict(
        data=tmp_path, out_dir=tmp_path / "model", stock_model=STOCK, batch=2, augment=small_augment(),
        log_every=0, calibration_crops=0, warmup=1,
    )  # fmt: skip
    return TrainConfig(**(base | extra))


@pytest.mark.parametrize("giou", [0.0, 2.0])
def test_a_few_steps_on_a_few_crops_lower_the_loss(giou: float) -> None:
    torch.set_num_threads(2)
    ts = synthetic_set()
    rng = np.random.default_rng(0)
    samples = [make_sample(ts, rng, small_augment()) for _ in range(4)]
    grid = AnchorGrid.build(AERIAL_ANCHORS, CROP)
    anchors = torch.from_numpy(grid.boxes.astype(np.float32))
    images, labels, targets = samples_to_batch(samples, grid)
    assert int((labels == 1).sum()) > 0
    model = build_model(STOCK, seed=0, context=True)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    losses = []
    for _ in range(8):
        box, logits = model(images)
        parts = ssd_loss(box, logits, labels, targets, anchors=anchors, giou_weight=giou)
        opt.zero_grad()
        parts.total.backward()  # type: ignore[no-untyped-call]  # torch leaves backward() unannotated
        opt.step()
        losses.append(float(parts.total.detach()))
    assert losses[-1] < 0.7 * losses[0], losses


@pytest.mark.parametrize(("context", "fine"), [(False, False), (True, False), (True, True)])
def test_export_matches_the_pytorch_model(tmp_path: Path, context: bool, fine: bool) -> None:
    model = build_model(STOCK, seed=0, context=context, fine=fine)
    for lateral in (model.lateral, model.lateral4):
        if lateral is not None:
            # Trained weights, not the zero start, so the top-down paths are exercised.
            torch.nn.init.normal_(lateral.weight, std=0.05)
    path = export_onnx(model, tmp_path / "m.onnx")
    x = np.random.default_rng(2).uniform(0, 255, (1, 80, 144, 3)).astype(np.float32)
    with torch.no_grad():
        tb, tc = model(torch.from_numpy(x))
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    enc, logits = sess.run(["box_encodings", "class_logits"], {"image": x})
    cells = (10 * 18 + 5 * 9) + (20 * 36 if fine else 0)
    assert enc.shape == (1, cells * 3, 4)
    assert len(AnchorGrid.build(anchor_layers_for(fine), 96).boxes) == (24 * 24 * fine + 12 * 12 + 6 * 6) * 3
    np.testing.assert_allclose(enc, tb.numpy(), atol=1e-3)
    np.testing.assert_allclose(logits, tc.numpy(), atol=1e-3)


def test_the_stride4_head_starts_from_a_two_head_model_unchanged(tmp_path: Path) -> None:
    """Continued with a third head (--stride4-head), a two-head model (land5 was one) still gives
    its own outputs for its own anchors, and the new head starts out saying "background"."""
    trained = build_model(STOCK, seed=0, context=True)
    assert trained.lateral is not None
    torch.nn.init.normal_(trained.lateral.weight, std=0.05)  # as after training, not the zero start
    two_head = export_onnx(trained, tmp_path / "two.onnx", example_hw=(64, 64))
    two = build_model(STOCK, seed=0, context=True, init_from=two_head).eval()
    three = build_model(STOCK, seed=0, context=True, init_from=two_head, fine=True).eval()
    x = torch.from_numpy(np.random.default_rng(4).uniform(0, 255, (1, 64, 96, 3)).astype(np.float32))
    with torch.no_grad():
        (b2, c2), (b3, c3) = two(x), three(x)
    fine = 16 * 24 * 3
    assert b3.shape[1] == fine + b2.shape[1]
    assert torch.equal(b3[:, fine:], b2) and torch.equal(c3[:, fine:], c2)
    assert float(torch.sigmoid(c3[:, :fine, 1]).max()) < 0.05
    frozen = {id(p) for m in three.frozen_prefix() for p in m.parameters()}
    assert not any(id(p) in frozen for p in three.blocks[3].parameters()), "stride-4 features must learn"


def test_train_exports_a_loadable_onnx_and_int8(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import drone_agent.training.train as tr

    ts = synthetic_set()
    monkeypatch.setattr(tr, "load_training_set", lambda *a, **k: ts)
    res = train(tiny_config(tmp_path, steps=2, calibration_crops=12))
    assert len(res.losses) == 2 and np.isfinite(res.losses).all()
    manifest = json.loads((tmp_path / "model" / "ssdlite_aerial.json").read_text())
    assert manifest["training"]["context"] is True and "non-commercial" in manifest["source"]["licence"]
    assert res.int8 is not None

    x = np.random.default_rng(1).uniform(0, 255, (2, 64, 112, 3)).astype(np.float32)
    sess = ort.InferenceSession(str(res.onnx), providers=["CPUExecutionProvider"])
    enc, logits = sess.run(["box_encodings", "class_logits"], {"image": x})
    assert enc.shape == (2, (8 * 14 + 4 * 7) * 3, 4) and logits.shape == (2, enc.shape[1], 2)
    q = ort.InferenceSession(str(res.int8), providers=["CPUExecutionProvider"])
    qenc, qlogits = q.run(["box_encodings", "class_logits"], {"image": x})
    assert qenc.shape == enc.shape and np.abs(qlogits - logits).mean() < 0.5
    # The first layers stay fp32: their Conv nodes read the float weights, every other one int8.
    import onnx

    graph = onnx.load(str(res.int8)).graph
    floats = {i.name for i in graph.initializer if i.data_type == onnx.TensorProto.FLOAT}
    conv_weights = [n.input[1] for n in graph.node if n.op_type == "Conv"]
    assert sorted(w for w in conv_weights if w in floats) == sorted(f"{k}.weight" for k in FP32_LAYERS)
    assert "int8" in manifest["int8"]["quantisation"] and "stem" in manifest["int8"]["quantisation"]


def test_a_seeded_run_repeats_exactly(tmp_path: Path) -> None:
    cfg = tiny_config(tmp_path, steps=2)
    a, sa, _ = train_model(cfg, synthetic_set())
    b, sb, _ = train_model(cfg, synthetic_set())
    assert sa.losses == sb.losses
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)


def test_the_weights_average_is_exported_and_leaves_the_training_as_it_was(tmp_path: Path) -> None:
    live, ls, _ = train_model(tiny_config(tmp_path, steps=4), synthetic_set())
    averaged, avs, _ = train_model(tiny_config(tmp_path, steps=4, ema=0.5), synthetic_set())
    assert ls.losses == avs.losses  # the optimiser saw the same weights
    assert avs.average is not None and avs.average.updates == 4
    for k, v in averaged.state_dict().items():
        assert torch.equal(v, avs.average.shadow[k])
    trained = [k for k, p in live.named_parameters() if p.requires_grad]
    assert any(not torch.equal(live.state_dict()[k], averaged.state_dict()[k]) for k in trained)


@pytest.mark.parametrize("ema", [0.0, 0.5])
def test_a_stopped_run_resumes_where_it_was(tmp_path: Path, ema: float) -> None:
    """Four steps in one go, or two, a stop, and two more from the checkpoint: the same run."""
    whole, ws, _ = train_model(
        tiny_config(tmp_path, steps=4, run_dir=tmp_path / "a", ema=ema), synthetic_set()
    )
    stopped = tiny_config(tmp_path, steps=4, run_dir=tmp_path / "b", checkpoint_every=2, ema=ema)
    import drone_agent.training.train as tr

    class StopError(Exception):
        pass

    real_save = tr.RunState.save

    def save_then_stop(self: tr.RunState, path: Path, recipe: dict[str, Any]) -> None:
        real_save(self, path, recipe)
        if self.step == 2:
            raise StopError

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tr.RunState, "save", save_then_stop)
        with pytest.raises(StopError):
            train_model(stopped, synthetic_set())
    assert torch.load(tmp_path / "b" / CHECKPOINT, weights_only=False)["step"] == 2
    resumed, rs, _ = train_model(stopped, synthetic_set(), resume=True)
    assert rs.step == 4 and rs.losses == ws.losses
    for pa, pb in zip(whole.parameters(), resumed.parameters(), strict=True):
        assert torch.equal(pa, pb)


def test_resume_refuses_another_recipe_and_a_missing_checkpoint(tmp_path: Path) -> None:
    train_model(tiny_config(tmp_path, steps=2, run_dir=tmp_path / "r", checkpoint_every=1), synthetic_set())
    with pytest.raises(StartupError, match="lr"):
        train_model(
            tiny_config(tmp_path, steps=2, run_dir=tmp_path / "r", lr=5e-4), synthetic_set(), resume=True
        )
    with pytest.raises(StartupError, match="giou"):
        train_model(
            tiny_config(tmp_path, steps=2, run_dir=tmp_path / "r", giou=2.0), synthetic_set(), resume=True
        )
    with pytest.raises(StartupError, match="nothing to resume"):
        train_model(tiny_config(tmp_path, steps=2, run_dir=tmp_path / "empty"), synthetic_set(), resume=True)


def test_a_checkpoint_from_before_a_recipe_key_resumes_with_its_old_value(tmp_path: Path) -> None:
    """Checkpoints written before ``giou`` and ``paste.group`` existed ran without either: they
    resume as 0."""
    cfg = tiny_config(tmp_path, steps=3, run_dir=tmp_path / "r", checkpoint_every=1)
    import drone_agent.training.train as tr

    class StopError(Exception):
        pass

    real_save = tr.RunState.save

    def save_old_then_stop(self: tr.RunState, path: Path, recipe: dict[str, Any]) -> None:
        old = {k: v for k, v in recipe.items() if k != "giou"}
        old["augment"] = {**old["augment"], "paste": {**old["augment"]["paste"]}}
        del old["augment"]["paste"]["group"]
        real_save(self, path, old)
        raise StopError

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tr.RunState, "save", save_old_then_stop)
        with pytest.raises(StopError):
            train_model(cfg, synthetic_set())
    assert "giou" not in torch.load(tmp_path / "r" / CHECKPOINT, weights_only=False)["recipe"]
    grouped = replace(cfg.augment, paste=replace(cfg.augment.paste, group=0.5))
    with pytest.raises(StartupError, match="augment"):
        train_model(replace(cfg, augment=grouped), synthetic_set(), resume=True)
    with pytest.raises(StartupError, match="giou"):
        train_model(replace(cfg, giou=1.0), synthetic_set(), resume=True)
    assert train_model(cfg, synthetic_set(), resume=True)[1].step == 3


def test_a_run_continues_from_init_from_and_resume_checks_the_file(tmp_path: Path) -> None:
    """--init-from: the run starts from the file's weights (the frozen stem keeps them), and a
    resumed run refuses another file under the same name."""
    start = build_model(STOCK, seed=0, context=True)
    with torch.no_grad():
        start.stem.weight.mul_(0.5)
    init = export_onnx(start, tmp_path / "init.onnx", example_hw=(64, 64))
    cfg = tiny_config(tmp_path, steps=2, run_dir=tmp_path / "run", checkpoint_every=1, init_from=init)
    model, _, _ = train_model(cfg, synthetic_set())
    assert torch.equal(model.stem.weight, start.stem.weight)
    assert not torch.equal(model.stem.weight, build_model(STOCK, seed=0, context=True).stem.weight)
    with torch.no_grad():
        start.stem.weight.mul_(0.5)
    export_onnx(start, init, example_hw=(64, 64))
    with pytest.raises(StartupError, match="init_from"):
        train_model(cfg, synthetic_set(), resume=True)


def test_no_steps_from_init_from_exports_that_model_unchanged(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--steps 0 --init-from M: M exported again, the same file, to be quantised and validated."""
    import drone_agent.training.train as tr
    from drone_agent.vision.detectors.base import sha256_file

    start = build_model(STOCK, seed=0, context=True)
    with torch.no_grad():
        torch.nn.init.normal_(start.head8.cls_pw.weight, std=0.05)
    init = export_onnx(start, tmp_path / "init" / "m.onnx")
    monkeypatch.setattr(tr, "load_training_set", lambda *a, **k: synthetic_set())
    res = train(tiny_config(tmp_path, steps=0, init_from=init))
    assert res.losses == [] and res.selected_step == 0
    assert sha256_file(res.onnx) == sha256_file(init)


def labelled_folder(folder: Path, seed: int, frames: int = 2) -> Path:
    folder.mkdir(parents=True)
    rng = np.random.default_rng(seed)
    images = []
    for i in range(frames):
        img, boxes = grass_frame(rng, 4 if i else 0, (96, 128))
        cv2.imwrite(str(folder / f"f{i}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        images.append({"file": f"f{i}.png", "width": 128, "height": 96, "persons": boxes.tolist()})
    (folder / "labels.json").write_text(json.dumps({"images": images}))
    return folder


def test_validation_keeps_the_best_checkpoint(tmp_path: Path) -> None:
    val = (labelled_folder(tmp_path / "v1", 1), labelled_folder(tmp_path / "v2", 2))
    cfg = tiny_config(tmp_path, steps=3, run_dir=tmp_path / "run", validation=val, validate_every=1)
    model, state, _ = train_model(cfg, synthetic_set())
    assert sorted(state.validation) == [1, 2, 3]
    best = max(state.validation, key=lambda k: (state.validation[k]["score"], k))
    assert state.best_step == best
    assert set(state.validation[best]["sets"]) == {"v1", "v2"}
    kept = torch.load(tmp_path / "run" / BEST)
    for name, p in model.state_dict().items():
        assert torch.equal(p, kept[name])


@pytest.mark.parametrize("fine", [False, True])
def test_validation_scores_with_the_trained_networks_anchors(tmp_path: Path, fine: bool) -> None:
    """Whatever network the shipped manifest describes (two heads or three), the validator reads
    the checkpoints with the anchors of the network being trained."""
    from drone_agent.training.train import run_manifest, validator
    from drone_agent.vision.detectors.aerial_ssd import aerial_anchors, anchor_layers

    cfg = tiny_config(
        tmp_path, run_dir=tmp_path / "run", validation=(labelled_folder(tmp_path / "v", 1),), fine=fine
    )
    val = validator(cfg, run_manifest(cfg))
    assert val is not None
    layers = anchor_layers(json.loads(val.manifest.read_text())["anchors"])
    model = build_model(STOCK, seed=0, context=True, fine=fine).eval()
    with torch.no_grad():
        box, _ = model(torch.zeros((1, 64, 96, 3)))
    assert len(aerial_anchors(layers, (64, 96))) == box.shape[1]


def test_held_out_scene_groups_are_never_loaded(tmp_path: Path) -> None:
    names = [
        "mp_20_RD_P1_frame_000290.jpg",  # held out
        "mp_40_RD_P2_frame_000000.jpg",
        "hr_train_BLA_0004_10_1.jpg",  # held out
        "hr_train_BLA_0001_10_1.jpg",
        "au_frame_20190905112522_x_0000249.jpg",  # held out
        "au_frame_20190829091111_x_0000249.jpg",
        "tp_0001.jpg",
    ]
    images = []
    for i, name in enumerate(names):
        cv2.imwrite(str(tmp_path / name), np.full((64, 64, 3), 20 * i, np.uint8))
        images.append({"file": name, "width": 64, "height": 64, "persons": [[10, 10, 20, 40]]})
    (tmp_path / "labels.json").write_text(json.dumps({"images": images}))
    ts = load_training_set(tmp_path)
    loaded = {int(s.image[0, 0, 0]) // 20 for v in ts.sources.values() for s in v}
    assert loaded == {1, 3, 5, 6}
    assert {k: len(v) for k, v in ts.sources.items()} == {"tp": 1, "mp": 1, "au": 1, "hr": 1}


def test_calibration_crops_are_plain_training_crops_with_pasted_people() -> None:
    """Calibration cuts crops by the recipe (pasting included) without jitter, flips or JPEG."""
    from drone_agent.training.train import calibration_crops

    only_pasted_land = AugmentConfig(crop=CROP, shares=(0.0, 1.0, 0.0, 0.0), paste_prob=1.0)
    crops = calibration_crops(synthetic_set(), 6, seed=0, cfg=only_pasted_land)
    assert len(crops) == 6 and all(c.shape == (1, CROP, CROP, 3) for c in crops)


def test_a_hard_negative_recipe_mines_with_the_starting_weights(tmp_path: Path) -> None:
    """hard_focus: before the first step the starting model (here the shipped one) is run over the
    land frames, and where it fires away from the labels becomes a hard negative."""
    ts = synthetic_set()
    for s in ts.sources["mp"]:
        s.boxes = s.boxes[:1]  # the other figures are now unlabelled: what the model finds there is false
    shipped = models_dir() / "ssdlite_aerial.onnx"
    cfg = tiny_config(
        tmp_path,
        steps=1,
        run_dir=tmp_path / "run",
        init_from=shipped,
        fine=json.loads((models_dir() / "ssdlite_aerial.json").read_text())["training"]["fine"],
        augment=replace(small_augment(), hard_focus=1.0, hard_min_score=0.05),
    )
    train_model(cfg, ts)
    assert (tmp_path / "run" / "start.onnx").is_file()
    spots = np.concatenate([s.hard for s in ts.sources["mp"]])
    assert len(spots) > 0
