"""People that the training frames show but their labels miss, found by review.

AU-AIR labels few of its pedestrians, and the Manipal frames miss some people. Mined as hard
negatives, such a person teaches the network that a person is background; a hold-out "empty" frame
that shows one counts its detection as a false alarm. ``unlabelled_people.json`` lists those found
by eye among the spots that models scored 0.3 or more away from the labelled people (its ``about``
says which). Recipes with ``AugmentConfig.reviewed`` use it; the others ignore it, so their runs
reproduce.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import numpy.typing as npt

UNLABELLED_FILE = Path(__file__).with_name("unlabelled_people.json")


@cache
def unlabelled_people() -> dict[str, npt.NDArray[np.float64]]:
    """File name -> N x 4 (x1, y1, x2, y2) pixel boxes of the people its labels miss."""
    found: dict[str, list[list[float]]] = {}
    for row in json.loads(UNLABELLED_FILE.read_text())["people"]:
        found.setdefault(row["file"], []).append([float(v) for v in row["box"]])
    return {f: np.asarray(b, dtype=np.float64).reshape(-1, 4) for f, b in found.items()}


def unlabelled_in(file_name: str) -> npt.NDArray[np.float64]:
    return unlabelled_people().get(file_name, np.zeros((0, 4)))
