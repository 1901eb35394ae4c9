"""The simulated camera against geolocation: what it draws at a place is where geolocation puts it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drone_agent.geo.camera import Camera, Intrinsics, Mount
from drone_agent.geo.geolocate import CapturePose, box_ground_pixel, ground_point
from drone_agent.sim.camera import RenderPose, SimCamera
from drone_agent.sim.world import PlacedPerson, World, WorldConfig, load_sprite, make_world

CAM = Camera(Intrinsics.from_fov(320, 240, math.radians(60.0)), Mount.oblique(60.0))


def flat_world() -> World:
    tex = np.full((800, 800, 3), 80, np.uint8)  # 40 m x 40 m at 5 cm, centred on home
    world = World(tex, 0.05, north_max_m=20.0 - 0.025, east_min_m=-20.0 + 0.025)
    col, row = world.ne_to_px(3.0, -2.0)
    c, r = round(float(col)), round(float(row))
    tex[r - 4 : r + 5, c - 4 : c + 5] = 255  # a 45 cm white square at north 3 m, east -2 m
    return world


def test_a_painted_mark_geolocates_back_to_its_place() -> None:
    world = flat_world()
    sim = SimCamera(CAM, world, noise_std=0.0)
    roll, pitch, yaw, h = 0.05, -0.08, math.radians(-20.0), 8.0
    frame = sim.render(RenderPose(-1.0, -1.0, -h, roll, pitch, yaw))
    ys, xs = np.nonzero(frame[..., 0] > 200)
    assert xs.size > 4
    p = ground_point(CAM, CapturePose(roll, pitch, yaw, h, -1.0, -1.0), float(xs.mean()), float(ys.mean()))
    assert p is not None
    assert p[0] == pytest.approx(3.0, abs=0.1) and p[1] == pytest.approx(-2.0, abs=0.1)


def test_sky_above_the_horizon_and_ground_below() -> None:
    sim = SimCamera(Camera(CAM.intrinsics, Mount.oblique(10.0)), flat_world(), noise_std=0.0)
    frame = sim.render(RenderPose(0.0, 0.0, -5.0, 0.0, 0.0, 0.0))
    assert tuple(frame[0, 160]) == (235, 206, 170)
    assert tuple(frame[-1, 160]) == (80, 80, 80)


def test_a_person_stands_where_placed() -> None:
    world = flat_world()
    world.people.append(PlacedPerson(0, 6.0, 1.0, "grace_hopper"))
    sim = SimCamera(CAM, world, noise_std=0.0)
    pose = RenderPose(0.0, 0.0, -10.0, 0.0, 0.0, 0.0)
    frame = sim.render(pose)
    empty = SimCamera(CAM, flat_world(), noise_std=0.0).render(pose)
    ys, xs = np.nonzero(np.abs(frame.astype(int) - empty.astype(int)).sum(axis=2) > 30)
    assert xs.size > 20
    u, v = box_ground_pixel(float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
    p = ground_point(CAM, CapturePose(0.0, 0.0, 0.0, 10.0), u, v)
    assert p is not None
    assert p[0] == pytest.approx(6.0, abs=0.3) and p[1] == pytest.approx(1.0, abs=0.3)
    # Its height on screen is that of a 1.7 m person at this range (foreshortened by the view angle).
    rng = math.hypot(6.0, 10.0)
    expected_px = 1.7 * math.cos(math.atan2(10.0, 6.0)) * CAM.intrinsics.fy / rng
    assert ys.max() - ys.min() == pytest.approx(expected_px, rel=0.25)


def test_world_places_people_apart_and_inside() -> None:
    cfg = WorldConfig(size_ne_m=(40.0, 60.0), m_per_px=0.1, people=4, min_separation_m=8.0, seed=3)
    world = make_world(cfg)
    assert len(world.people) == 4
    assert world.texture.shape[:2] == (400, 600)
    for i, a in enumerate(world.people):
        assert abs(a.north_m) <= 20.0 - cfg.margin_m and abs(a.east_m) <= 30.0 - cfg.margin_m
        for b in world.people[i + 1 :]:
            assert math.hypot(a.north_m - b.north_m, a.east_m - b.east_m) >= 8.0
    assert {d.kind for d in world.distractors} == {"rock", "shadow"}
    s = load_sprite("astronaut")
    assert s.bgr.shape[:2] == s.alpha.shape and float(s.alpha.max()) == 1.0
