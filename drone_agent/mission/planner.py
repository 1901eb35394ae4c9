"""Lawnmower (boustrophedon) coverage plans over a north/east rectangle. Metres of home."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class SearchArea:
    """An axis-aligned rectangle, north and east bounds in metres of home."""

    north_min_m: float
    north_max_m: float
    east_min_m: float
    east_max_m: float

    def __post_init__(self) -> None:
        if not (self.north_max_m > self.north_min_m and self.east_max_m > self.east_min_m):
            raise ValueError("search area bounds must be increasing")

    def polygon(self) -> list[tuple[float, float]]:
        return [
            (self.north_min_m, self.east_min_m),
            (self.north_min_m, self.east_max_m),
            (self.north_max_m, self.east_max_m),
            (self.north_max_m, self.east_min_m),
        ]


def lawnmower(
    area: SearchArea, spacing_m: float, lead_in_m: float = 0.0, lead_out_m: float = 0.0
) -> list[tuple[float, float]]:
    """Waypoints (north, east) of north–south lanes ``spacing_m`` apart, alternating direction.

    Lanes sit half a spacing inside the east and west edges (each sweep covers spacing/2 either
    side). ``lead_in_m`` starts each lane that far before the area and ``lead_out_m`` ends it that far
    beyond: a forward-looking camera sees ground ahead of the drone, so lanes are shifted back.
    """
    if spacing_m <= 0.0:
        raise ValueError("lane spacing must be positive")
    width = area.east_max_m - area.east_min_m
    lanes = max(1, math.ceil(width / spacing_m - 1e-9))
    step = width / lanes
    out: list[tuple[float, float]] = []
    for i in range(lanes):
        e = area.east_min_m + (i + 0.5) * step
        if i % 2 == 0:
            out += [(area.north_min_m - lead_in_m, e), (area.north_max_m + lead_out_m, e)]
        else:
            out += [(area.north_max_m + lead_in_m, e), (area.north_min_m - lead_out_m, e)]
    return out
