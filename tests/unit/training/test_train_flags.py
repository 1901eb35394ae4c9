"""`models train` flags: a bad recipe, starting model or learning rate stops with one clear error
before any work (no run folder is made)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from drone_agent.commands import models
from searchlight.errors import StartupError


@pytest.fixture
def folders(tmp_path: Path) -> list[str]:
    """Training, land, validation and cut-out folders that pass the presence checks."""
    for name in ("train", "land", "dev"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "labels.json").write_text('{"images": []}')
    (tmp_path / "cut").mkdir()
    (tmp_path / "cut" / "cutouts.json").write_text("[]")
    return [
        *("--data", str(tmp_path / "train"), "--land", str(tmp_path / "land")),
        *("--val", str(tmp_path / "dev"), "--cutouts", str(tmp_path / "cut")),
        *("--run-dir", str(tmp_path / "run")),
    ]


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    models.configure(parser)
    return parser.parse_args(["train", *argv])


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--recipe", "sea"], "--recipe 'sea': not one of land1, small-land"),
        (["--init-from", "nowhere.onnx"], "--init-from nowhere.onnx: no such file"),
        (["--lr", "nan"], "--lr nan: must be a positive number"),
        (["--lr=-1e-3"], "--lr -0.001: must be a positive number"),
        (["--validate-every", "0"], "--validate-every 0: must be a positive number"),
        (["--steps=-1"], "--steps -1: must be 0 or more"),
        (["--ema", "1.0"], "--ema 1.0: a decay between 0 and 1"),
        (["--ema", "nan"], "--ema nan: a decay between 0 and 1"),
        (["--giou", "inf"], "--giou inf: must be a positive number"),
        (["--giou=-2"], "--giou -2.0: must be a positive number"),
    ],
)
def test_bad_flags_stop_before_any_work(
    folders: list[str], tmp_path: Path, extra: list[str], words: str
) -> None:
    pytest.importorskip("torch")
    from drone_agent.training import cli

    with pytest.raises(StartupError) as e:
        cli.run(parse([*folders, *extra]))
    assert words in str(e.value)
    assert not (tmp_path / "run").exists()


def test_the_defaults_are_the_shipped_recipe() -> None:
    args = parse([])
    assert (args.recipe, args.init_from, args.lr, args.warmup, args.validate_every) == (
        "land1",
        None,
        None,
        None,
        None,
    )


def test_a_soup_of_missing_models_stops_before_any_work(folders: list[str], tmp_path: Path) -> None:
    pytest.importorskip("torch")
    from drone_agent.training import cli

    parser = argparse.ArgumentParser()
    models.configure(parser)
    data = [f for f in folders if f not in ("--run-dir", str(tmp_path / "run"))]
    args = parser.parse_args(["soup", "a.onnx", "b.onnx", "--out", str(tmp_path / "soup"), *data])
    with pytest.raises(StartupError, match=r"a\.onnx: no such file"):
        cli.soup(args)
    assert not (tmp_path / "soup").exists()
