"""The weights' moving average: the formula, its ramp, and a model left as it was after use."""

from __future__ import annotations

import pytest

pytest.importorskip("torch")

import torch
from torch import nn

from drone_agent.training.weight_average import WeightAverage


def test_the_average_follows_the_formula_with_its_ramp() -> None:
    model = nn.Linear(3, 1)
    start = model.weight.detach().clone()
    avg = WeightAverage(model, decay=0.9)
    expected = start.clone()
    for step in range(30):
        with torch.no_grad():
            model.weight.add_(1.0)
        d = min(0.9, (1 + step) / (10 + step))
        assert avg.rate() == pytest.approx(d)
        avg.update(model)
        expected = d * expected + (1 - d) * model.weight.detach()
    assert torch.allclose(avg.shadow["weight"], expected)
    # The average trails the live weights (which moved by 30) but has left the start behind.
    lag = float((model.weight - avg.shadow["weight"]).mean())
    assert 1.0 < lag < 25.0


def test_applied_swaps_the_average_in_and_back_out() -> None:
    model = nn.Linear(3, 1)
    avg = WeightAverage(model, decay=0.5)
    with torch.no_grad():
        model.weight.fill_(4.0)
    live = model.weight.detach().clone()
    with avg.applied(model) as m:
        assert torch.equal(m.weight, avg.shadow["weight"])
        assert not torch.equal(m.weight, live)
    assert torch.equal(model.weight, live)


def test_state_round_trips_and_the_decay_is_checked() -> None:
    model = nn.Linear(2, 2)
    avg = WeightAverage(model, decay=0.99)
    avg.update(model)
    other = WeightAverage(nn.Linear(2, 2), decay=0.99)
    other.load_state_dict(avg.state_dict())
    assert other.updates == 1 and all(torch.equal(other.shadow[k], v) for k, v in avg.shadow.items())
    for bad in (0.0, 1.0, float("nan")):
        with pytest.raises(ValueError, match="decay"):
            WeightAverage(model, decay=bad)
