"""A weight soup: the mean of the weights of several models trained from the same start.

Runs continued from one model stay in one basin of the loss, where the mean of their weights
scores better than each of them and costs nothing at inference (Wortsman et al. 2022, "Model
soups"). ``searchlight models soup`` averages fp32 models that ``models train`` exported, then
quantises and records the result as a training run does. A soup may go into another soup: it
counts as the models it holds, so the result is the plain mean of every trained model in it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from drone_agent.training.data import AugmentConfig, TrainingSet
from drone_agent.training.model import AerialSsd
from drone_agent.training.quantization import quantize
from drone_agent.training.train import (
    FP32_LAYERS,
    NAME,
    build_model,
    calibration_crops,
    export_onnx,
    int8_entry,
    write_manifest,
)
from drone_agent.vision.detectors.base import sha256_file
from searchlight.errors import StartupError


def ingredient_manifest(model: Path) -> dict[str, Any]:
    """The manifest written beside a model (``NAME.onnx`` → ``NAME.json``)."""
    path = model.with_suffix(".json")
    if not path.is_file():
        raise StartupError(
            f"{model}: no manifest beside it ({path.name}); give models that `models train` wrote"
        )
    m: dict[str, Any] = json.loads(path.read_text())
    if m.get("sha256") != sha256_file(model):
        raise StartupError(f"{model}: its sha256 is not the one {path.name} records")
    return m


SOUP_COMMAND = "searchlight models soup"
SOUP_BASE = "the mean of the weights of the models in training.ingredients, each fine-tuned from "


def trained_models(path: Path, manifest: dict[str, Any]) -> list[dict[str, Any]]:
    """The trained models a model holds, as the soup manifest records them: itself, or a soup's
    ingredients."""
    if manifest["training"].get("command") == SOUP_COMMAND:
        held: list[dict[str, Any]] = manifest["training"]["ingredients"]
        return held
    return [{"file": path.name, "sha256": manifest["sha256"], "training": manifest["training"]}]


def network_of(manifests: list[dict[str, Any]]) -> tuple[bool, bool]:
    """(context, fine) shared by every ingredient; refuses a mix of networks."""
    kinds = {
        (bool(m["training"].get("context", True)), bool(m["training"].get("fine", False))) for m in manifests
    }
    if len(kinds) != 1:
        raise StartupError(f"the models are different networks (context, stride-4 head: {sorted(kinds)})")
    return kinds.pop()


def average(
    models: list[Path], stock_model: Path, context: bool, fine: bool, weights: list[int] | None = None
) -> AerialSsd:
    """The network holding the mean of the models' weights, model i counted ``weights[i]`` times."""
    states = []
    for path in models:
        net = build_model(stock_model, seed=0, context=context, fine=fine, init_from=path)
        states.append(net.state_dict())
    counts = weights or [1] * len(models)
    total = sum(counts)
    mean = {k: sum(n * s[k].float() for n, s in zip(counts, states, strict=True)) / total for k in states[0]}
    net.load_state_dict(mean)
    net.eval()
    return net


def soup(
    models: list[Path],
    out_dir: Path,
    stock_model: Path,
    calibration: tuple[TrainingSet, int, int, AugmentConfig] | None = None,
) -> Path:
    """Average ``models`` into ``out_dir/NAME.onnx``, quantise it (``calibration``: the training
    set, crops, seed and recipe of the crops) and write its manifest; returns the manifest's path.
    The operating point is still the first model's until it is chosen again."""
    if len(models) < 2:
        raise StartupError("a soup needs two models or more")
    if len({sha256_file(m) for m in models}) != len(models):
        raise StartupError("the same model is given twice")
    manifests = [ingredient_manifest(m) for m in models]
    context, fine = network_of(manifests)
    held = [trained_models(p, im) for p, im in zip(models, manifests, strict=True)]
    leaves = [t for h in held for t in h]
    if len({t["sha256"] for t in leaves}) != len(leaves):
        raise StartupError("a model is given twice: once alone or in another soup, and again in a soup")
    net = average(models, stock_model, context, fine, [len(h) for h in held])
    onnx_path = export_onnx(net, out_dir / f"{NAME}.onnx")
    m = {k: v for k, v in manifests[0].items() if k not in ("validation", "int8")}
    m["file"], m["sha256"] = onnx_path.name, sha256_file(onnx_path)
    m["source"] = {
        **manifests[0]["source"],
        "base": SOUP_BASE + manifests[0]["source"]["base"].removeprefix(SOUP_BASE),
    }
    m["training"] = {"command": SOUP_COMMAND, "context": context, "fine": fine, "ingredients": leaves}
    if calibration is not None:
        ts, n, seed, recipe = calibration
        int8 = quantize(
            onnx_path,
            out_dir / f"{NAME}_int8.onnx",
            calibration_crops(ts, n, seed, recipe),
            keep_fp32=FP32_LAYERS,
        )
        m["int8"] = int8_entry(int8, n, recipe.crop)
    manifest = out_dir / f"{NAME}.json"
    write_manifest(manifest, m)
    return manifest
