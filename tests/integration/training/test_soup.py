"""`models soup`: the mean of the ingredients' weights, exported with its provenance; mixed or
repeated ingredients are refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("torch")

import torch

from drone_agent.training.model import AerialSsd
from drone_agent.training.soup import soup
from drone_agent.training.train import build_model, export_onnx, write_manifest
from drone_agent.vision.detectors.base import models_dir, sha256_file
from searchlight.errors import StartupError

STOCK = models_dir() / "ssdlite_mobilenet_v2_person.onnx"

pytestmark = pytest.mark.skipif(not STOCK.is_file(), reason=f"stock SSD not found at {STOCK}")


def ingredient(folder: Path, shift: float, fine: bool = False) -> tuple[Path, AerialSsd]:
    """A model as `models train` leaves it: the ONNX file and its manifest beside it."""
    net = build_model(STOCK, seed=0, context=True, fine=fine)
    with torch.no_grad():
        net.head8.cls_pw.weight.add_(shift)
    path = export_onnx(net, folder / "ssdlite_aerial.onnx", example_hw=(64, 64))
    shipped = json.loads((models_dir() / "ssdlite_aerial.json").read_text())
    manifest = {
        **{
            k: shipped[k]
            for k in ("name", "source", "classes", "person_class", "input", "outputs", "anchors")
        },
        "file": path.name,
        "sha256": sha256_file(path),
        "training": {"command": "searchlight models train", "context": True, "fine": fine, "seed": 0},
        "operating_point": shipped["operating_point"],
    }
    write_manifest(folder / "ssdlite_aerial.json", manifest)
    return path, net


def test_a_soup_holds_the_mean_of_its_ingredients(tmp_path: Path) -> None:
    a, net_a = ingredient(tmp_path / "a", 0.1)
    b, net_b = ingredient(tmp_path / "b", 0.3)
    manifest_path = soup([a, b], tmp_path / "soup", STOCK)
    m = json.loads(manifest_path.read_text())
    out = tmp_path / "soup" / m["file"]
    assert m["sha256"] == sha256_file(out)
    assert [i["sha256"] for i in m["training"]["ingredients"]] == [sha256_file(a), sha256_file(b)]
    assert m["training"]["command"] == "searchlight models soup" and "int8" not in m
    mixed = build_model(STOCK, seed=0, context=True, init_from=out).state_dict()
    for k, v in mixed.items():
        assert torch.allclose(v, (net_a.state_dict()[k] + net_b.state_dict()[k]) / 2, atol=1e-6), k


def test_a_soup_in_a_soup_counts_as_the_models_it_holds(tmp_path: Path) -> None:
    """soup(soup(a, b), c) is the plain mean of a, b and c, and records the three of them."""
    nets = {}
    paths = {}
    for name, shift in (("a", 0.1), ("b", 0.3), ("c", 0.8)):
        paths[name], nets[name] = ingredient(tmp_path / name, shift)
    inner = tmp_path / "ab" / "ssdlite_aerial.onnx"
    soup([paths["a"], paths["b"]], inner.parent, STOCK)
    m = json.loads(soup([inner, paths["c"]], tmp_path / "abc", STOCK).read_text())
    assert [i["sha256"] for i in m["training"]["ingredients"]] == [sha256_file(paths[n]) for n in "abc"]
    assert m["source"]["base"].count("the mean of the weights") == 1
    mixed = build_model(STOCK, seed=0, context=True, init_from=tmp_path / "abc" / m["file"]).state_dict()
    for k, v in mixed.items():
        want = sum(nets[n].state_dict()[k] for n in "abc") / 3
        assert torch.allclose(v, want, atol=1e-6), k
    with pytest.raises(StartupError, match="given twice"):
        soup([inner, paths["a"]], tmp_path / "again", STOCK)


def test_a_soup_refuses_what_cannot_be_averaged(tmp_path: Path) -> None:
    a, _ = ingredient(tmp_path / "a", 0.1)
    b, _ = ingredient(tmp_path / "b", 0.3)
    fine, _ = ingredient(tmp_path / "fine", 0.2, fine=True)
    with pytest.raises(StartupError, match="two models"):
        soup([a], tmp_path / "out", STOCK)
    with pytest.raises(StartupError, match="twice"):
        soup([a, a], tmp_path / "out", STOCK)
    with pytest.raises(StartupError, match="different networks"):
        soup([a, fine], tmp_path / "out", STOCK)
    b.write_bytes(b.read_bytes() + b"\0")
    with pytest.raises(StartupError, match="sha256"):
        soup([a, b], tmp_path / "out", STOCK)
    assert not (tmp_path / "out").exists()
