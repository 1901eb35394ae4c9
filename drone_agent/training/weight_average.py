"""An exponential moving average of the weights a run trains (the "EMA" model).

Small batches of a few crops each make every step's weights noisy: whole-frame validation of one
run's checkpoints swung by 0.1 AP50 from one to the next. The average over the last few hundred
steps is what gets validated and exported; the optimiser keeps stepping the live weights.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch
from torch import nn


class WeightAverage:
    """``avg = d * avg + (1 - d) * w`` after each step, with ``d`` ramping up to ``decay`` so that
    the first steps' weights (still the starting ones) do not dominate a short run."""

    def __init__(self, model: nn.Module, decay: float) -> None:
        if not 0.0 < decay < 1.0:
            raise ValueError(f"decay {decay}: must be between 0 and 1")
        self.decay = decay
        self.updates = 0
        self.shadow = {k: v.detach().clone() for k, v in model.state_dict().items()}

    def rate(self) -> float:
        """The decay the next update uses."""
        return min(self.decay, (1 + self.updates) / (10 + self.updates))

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        d = self.rate()
        for k, v in model.state_dict().items():
            if v.dtype.is_floating_point:
                self.shadow[k].mul_(d).add_(v.detach(), alpha=1.0 - d)
            else:
                self.shadow[k].copy_(v)
        self.updates += 1

    @contextmanager
    def applied(self, model: nn.Module) -> Iterator[nn.Module]:
        """The model holds the averaged weights inside the block and its own ones after it."""
        live = {k: v.detach().clone() for k, v in model.state_dict().items()}
        model.load_state_dict(self.shadow)
        try:
            yield model
        finally:
            model.load_state_dict(live)

    def state_dict(self) -> dict[str, object]:
        return {"decay": self.decay, "updates": self.updates, "shadow": self.shadow}

    def load_state_dict(self, state: dict[str, object]) -> None:
        shadow = state["shadow"]
        updates = state["updates"]
        assert isinstance(shadow, dict) and isinstance(updates, int)
        self.shadow = {k: v.clone() for k, v in shadow.items()}
        self.updates = updates
