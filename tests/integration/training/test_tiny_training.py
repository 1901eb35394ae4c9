"""A tiny training run on synthetic aerial crops: the loss falls, the export loads and matches PyTorch."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("torch")

import onnxruntime as ort
import torch

from drone_agent.training.data import (
    AugmentConfig,
    Source,
    TrainingSet,
    load_training_set,
    make_sample,
    person_patches,
)
from drone_agent.training.loss import AnchorGrid, ssd_loss
from drone_agent.training.train import (
    AERIAL_ANCHORS,
    TrainConfig,
    build_model,
    samples_to_batch,
    train,
)
from drone_agent.vision.detectors.base import models_dir

STOCK = models_dir() / "ssdlite_mobilenet_v2_person.onnx"
CROP = 96


def synthetic_set(n: int = 3, seed: int = 0) -> TrainingSet:
    """Grass-coloured frames with dark, person-sized figures, and one empty frame."""
    rng = np.random.default_rng(seed)
    sources = []
    for i in range(n):
        img = np.clip(rng.normal((70, 120, 60), 12, (192, 256, 3)), 0, 255).astype(np.uint8)
        boxes = []
        if i < n - 1:
            for _ in range(6):
                h = int(rng.integers(12, 30))
                w = max(4, h // 2)
                x, y = int(rng.integers(2, 256 - w - 2)), int(rng.integers(2, 192 - h - 2))
                img[y : y + h, x : x + w] = (200, 40, 40)
                img[y : y + h // 4, x + w // 4 : x + w - w // 4] = (220, 180, 150)
                boxes.append([x, y, x + w, y + h])
        sources.append(
            Source(img, np.asarray(boxes, dtype=np.float64).reshape(-1, 4), 1.0, "tp" if boxes else "au")
        )
    tp = [s for s in sources if s.kind == "tp"]
    au = [s for s in sources if s.kind == "au"]
    return TrainingSet(tp, au, person_patches(tp))


def small_augment() -> AugmentConfig:
    return AugmentConfig(crop=CROP, tp_scale=(1.0, 1.2), au_scale=(0.8, 1.0), paste_height=(12.0, 28.0))


@pytest.mark.skipif(not STOCK.is_file(), reason="stock SSD not found")
def test_a_few_steps_on_a_few_crops_lower_the_loss() -> None:
    torch.set_num_threads(2)
    ts = synthetic_set()
    rng = np.random.default_rng(0)
    samples = [make_sample(ts, rng, small_augment()) for _ in range(4)]
    images, labels, targets = samples_to_batch(samples, AnchorGrid.build(AERIAL_ANCHORS, CROP))
    assert int((labels == 1).sum()) > 0
    model = build_model(STOCK, seed=0)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    losses = []
    for _ in range(8):
        parts = ssd_loss(*model(images), labels, targets)
        opt.zero_grad()
        parts.total.backward()
        opt.step()
        losses.append(float(parts.total.detach()))
    assert losses[-1] < 0.7 * losses[0], losses


@pytest.mark.skipif(not STOCK.is_file(), reason="stock SSD not found")
def test_train_exports_a_loadable_onnx_and_int8(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ts = synthetic_set()
    import drone_agent.training.train as tr

    monkeypatch.setattr(tr, "load_training_set", lambda *a, **k: (ts, None))
    cfg = TrainConfig(
        data=tmp_path,
        out_dir=tmp_path,
        stock_model=STOCK,
        steps=2,
        batch=2,
        calibration_crops=4,
        augment=small_augment(),
        log_every=0,
    )
    res = train(cfg)
    assert len(res.losses) == 2 and np.isfinite(res.losses).all()
    assert (tmp_path / "ssdlite_aerial.json").is_file() and res.int8 is not None

    x = np.random.default_rng(1).uniform(0, 255, (2, 64, 112, 3)).astype(np.float32)
    sess = ort.InferenceSession(str(res.onnx), providers=["CPUExecutionProvider"])
    enc, logits = sess.run(["box_encodings", "class_logits"], {"image": x})
    assert enc.shape == (2, (8 * 14 + 4 * 7) * 3, 4) and logits.shape == (2, enc.shape[1], 2)
    q = ort.InferenceSession(str(res.int8), providers=["CPUExecutionProvider"])
    qenc, qlogits = q.run(["box_encodings", "class_logits"], {"image": x})
    assert qenc.shape == enc.shape and np.abs(qlogits - logits).mean() < 0.5


@pytest.mark.skipif(not STOCK.is_file(), reason="stock SSD not found")
def test_export_matches_the_pytorch_model(tmp_path: Path) -> None:
    from drone_agent.training.train import export_onnx

    model = build_model(STOCK, seed=0)
    path = export_onnx(model, tmp_path / "m.onnx")
    x = np.random.default_rng(2).uniform(0, 255, (1, 80, 144, 3)).astype(np.float32)
    with torch.no_grad():
        tb, tc = model(torch.from_numpy(x))
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    enc, logits = sess.run(["box_encodings", "class_logits"], {"image": x})
    np.testing.assert_allclose(enc, tb.numpy(), atol=1e-3)
    np.testing.assert_allclose(logits, tc.numpy(), atol=1e-3)


def _tiny_config(tmp_path: Path, **extra: Any) -> TrainConfig:
    """A few steps on two-crop batches of the synthetic set: seconds on a CPU."""
    return TrainConfig(
        data=tmp_path, out_dir=tmp_path, stock_model=STOCK, batch=2, augment=small_augment(), log_every=0,
        **extra,
    )  # fmt: skip


@pytest.mark.skipif(not STOCK.is_file(), reason="stock SSD not found")
def test_a_seeded_run_repeats_exactly(tmp_path: Path) -> None:
    from drone_agent.training.train import train_model

    cfg = _tiny_config(tmp_path, steps=2)
    a = train_model(cfg, synthetic_set())
    b = train_model(cfg, synthetic_set())
    assert a[1] == b[1]
    for pa, pb in zip(a[0].parameters(), b[0].parameters(), strict=True):
        assert torch.equal(pa, pb)


@pytest.mark.skipif(not STOCK.is_file(), reason="stock SSD not found")
def test_the_best_held_out_checkpoint_is_the_one_kept(tmp_path: Path) -> None:
    from drone_agent.training.train import Holdout, train_model

    cfg = _tiny_config(tmp_path, steps=3, eval_augment=small_augment(), eval_every=1, eval_crops=4)
    held = synthetic_set(seed=1)
    model, _, _, _, scores = train_model(cfg, synthetic_set(), held)
    assert sorted(scores) == [1, 2, 3] and all(0.0 <= v <= 1.0 for v in scores.values())
    assert Holdout.build(held, cfg).ap50(model) == max(scores.values())


def test_held_out_images_are_not_trained_on(tmp_path: Path) -> None:
    import json

    import cv2

    images = []
    for i in range(10):
        name = f"{'tp' if i < 8 else 'au'}_{i}.jpg"
        cv2.imwrite(str(tmp_path / name), np.full((64, 64, 3), 20 * i, np.uint8))
        images.append(
            {"file": name, "width": 64, "height": 64, "persons": [[10, 10, 20, 40]] if i < 8 else []}
        )
    (tmp_path / "labels.json").write_text(json.dumps({"images": images}))
    ts, held = load_training_set(tmp_path, holdout_every=5, textures=False)
    assert held is not None and len(held.tp) == 1 and len(held.au) == 1 and ts.images == 8
    seen = {int(s.image[0, 0, 0]) for s in ts.tp + ts.au}
    assert seen.isdisjoint(int(s.image[0, 0, 0]) for s in held.tp + held.au)


def test_texture_backgrounds_are_rgb_and_have_nobody_in_them() -> None:
    from drone_agent.training.data import texture_sources

    tex = texture_sources()
    assert len(tex) >= 10 and all(t.image.shape[0] >= 640 and t.image.shape[2] == 3 for t in tex)
    assert all(len(t.boxes) == 0 for t in tex)
