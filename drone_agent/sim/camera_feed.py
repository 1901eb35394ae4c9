"""The simulator as a camera source: the simulated camera renders the world from the *true* pose.

The agent's process writes the vehicle's true camera pose into :class:`TruthShare` (shared memory)
on the flight loop's thread; :class:`SimCameraRenderer`, a
:data:`~drone_agent.vision.capture.Renderer` run in the simulated camera's own process
(:mod:`drone_agent.sim.camera_process`), reads it for each frame.
A camera sees the world as it is; nothing that locates a person reads this pose.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from drone_agent.sim.camera_process import ProcessRenderSource
from drone_agent.sim.truth_share import TruthShare
from drone_agent.sim.world import SPRITES, PlacedPerson, WorldConfig
from drone_agent.vision.detectors.base import Frame
from searchlight.geo.camera import Camera

# The camera stamps a frame when rendering ends; the pose it shows was sampled about one render
# (≈ 20 ms at 640x360) before.
RENDER_LATENCY_S = 0.02


@dataclass
class SimCameraRenderer:
    """A :data:`~drone_agent.vision.capture.Renderer` for the vision process: the simulated camera
    over the mission's world, from the true pose in :class:`TruthShare`. Picklable: the world is
    built on the first frame, in the process that renders."""

    truth_name: str
    world: WorldConfig
    extra_people: list[PlacedPerson]
    camera: Camera
    seed: int = 0
    _state: Any = field(default=None, init=False, repr=False)

    def _open(self) -> Any:
        from drone_agent.sim.camera import SimCamera
        from drone_agent.sim.photo_world import build_world

        world = build_world(self.world)
        world.people += self.extra_people
        self._state = (TruthShare(self.truth_name), SimCamera(self.camera, world, seed=self.seed))
        return self._state

    def __call__(self, i: int) -> Frame:
        from drone_agent.sim.camera import RenderPose

        share, cam = self._state or self._open()
        pose = share.read() or (0.0, 0.0, -0.15, 0.0, 0.0, 0.0)
        frame: Frame = cam.render(RenderPose(*pose))
        return frame


def placed_people(placed: Sequence[tuple[float, float]], sprite: str | None) -> list[PlacedPerson]:
    """People at ``placed`` (north, east m), wearing ``sprite`` (default: the photographs in turn)."""
    return [
        PlacedPerson(i, float(n), float(e), sprite or SPRITES[i % len(SPRITES)])
        for i, (n, e) in enumerate(placed)
    ]


def sim_camera_source(
    truth: TruthShare, world: WorldConfig, people: list[PlacedPerson], camera: Camera, fps: float, seed: int
) -> ProcessRenderSource:
    """The simulated camera as a live source at ``fps``, rendering in a process of its own."""
    return ProcessRenderSource(
        SimCameraRenderer(truth.name, world, people, camera, seed=seed),
        camera.intrinsics.width,
        camera.intrinsics.height,
        fps=fps,
    )
