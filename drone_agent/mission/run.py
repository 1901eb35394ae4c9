"""The simulated search mission, in one process and in simulated time.

Physics and the real flight loop are stepped together at the loop rate; a position loop
(:mod:`drone_agent.mission.pilot`) flies a lawnmower plan on a noisy position source; a laser
rangefinder feeds the height estimate above the sonar's reach. Every ``detect_every_s`` the camera
renders a frame from the *true* pose, the real detector runs on it, and each box is geolocated with
the *estimated* pose (attitude from the flight loop's filter, height from its estimator, position
from the position source; its uncertainty allows for the gyro-only heading's drift) and clustered
into sightings; the frame's footprint goes into the coverage grid. The placed people are used only
by :func:`score`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from drone_agent.control.loop import FlightConfig, FlightLoop
from drone_agent.geo.camera import Camera, Intrinsics, Mount
from drone_agent.geo.cluster import ClusterConfig, Observation, Sighting, SightingClusterer
from drone_agent.geo.coverage import CoverageGrid, detection_range_m, footprint
from drone_agent.geo.geolocate import CHI2_95_2D_SQRT, CapturePose, ErrorModel, box_ground_pixel, geolocate
from drone_agent.mission.pilot import PositionGains, WaypointFollower
from drone_agent.mission.planner import SearchArea, lawnmower
from drone_agent.mission.sensors import (
    PositionFix,
    PositionNoise,
    SimPositionSource,
    SimRangefinder,
    capture_pose,
    extrapolate,
)
from drone_agent.sim.camera import RenderPose, SimCamera
from drone_agent.sim.hardware import SimHardware
from drone_agent.sim.sensors import SonarNoise
from drone_agent.sim.world import World, WorldConfig
from drone_agent.vision.detectors.base import Detection, Detector, Frame

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class MissionConfig:
    """Flight (m, m/s), camera (px, deg), detection cadence (s of simulated time) and thresholds."""

    area: SearchArea = field(default_factory=lambda: SearchArea(-25.0, 25.0, -20.0, 20.0))
    altitude_m: float = 20.0
    speed_mps: float = 3.0
    lane_spacing_m: float | None = None  # None: from the footprint and lane_overlap
    lane_overlap: float = 0.3  # share of the narrowest footprint width that neighbouring lanes both see
    width_px: int = 640
    height_px: int = 360
    hfov_deg: float = 26.0
    depression_deg: float = 55.0
    detect_every_s: float = 0.25  # the agent's camera rate (camera_fps 4): what the live search sees
    min_person_px: float = 30.0  # smallest person (frame px) the detector finds: the coverage range
    cluster: ClusterConfig = field(default_factory=ClusterConfig)
    errors: ErrorModel = field(default_factory=ErrorModel)
    gyro_walk_rps_rts: float = math.radians(0.005)  # the gyro's bias random walk: see heading_errors
    position_noise: PositionNoise = field(default_factory=PositionNoise)
    seed: int = 0
    rate_hz: float = 250.0
    max_time_s: float = 600.0

    def camera(self) -> Camera:
        k = Intrinsics.from_fov(self.width_px, self.height_px, math.radians(self.hfov_deg))
        return Camera(k, Mount.oblique(self.depression_deg))


@dataclass
class FrameRecord:
    """What one processed frame produced (for the agent's stream and for the tests)."""

    time_s: float
    pose: CapturePose
    detections: list[Detection]
    observations: list[Observation]
    raised: list[Sighting]


@dataclass
class MissionResult:
    sightings: list[Sighting]
    observations: list[Observation]
    coverage: CoverageGrid
    coverage_pct: float
    frames: int
    sim_time_s: float
    wall_s: float
    detect_s: float
    render_s: float
    completed: bool
    truth_track: list[tuple[float, float, float]]  # (t, north, east): scoring and plots only


def lane_spacing(cfg: MissionConfig, person_width_m: float = 0.5) -> float:
    """Distance between lanes (m): the footprint's width across track where it is narrowest (the
    frame's bottom edge, nearest the drone), less a person's width (only whole people are found),
    with ``lane_overlap`` of it seen from both neighbouring lanes. Every person then crosses the
    whole frame on some lane, and position and heading errors (a GNSS bias, a drifting yaw estimate
    turn the footprint by metres at this range) leave no strip unseen between lanes."""
    if not 0.0 <= cfg.lane_overlap < 1.0:
        raise ValueError(f"lane overlap must be within [0, 1), not {cfg.lane_overlap}")
    camera = cfg.camera()
    k = camera.intrinsics
    rays = camera.rays_body(np.array([0.0, k.width - 1.0]), np.array([k.height - 1.0] * 2))
    across = cfg.altitude_m * rays[:, 1] / rays[:, 2]
    return (1.0 - cfg.lane_overlap) * (float(across[1] - across[0]) - person_width_m)


def heading_errors(cfg: MissionConfig, since_calibration_s: float) -> ErrorModel:
    """The geolocation error model ``since_calibration_s`` after the gyro was calibrated. Without a
    compass the heading is the integrated gyro, whose bias wanders as a random walk: the heading
    error is that walk integrated, 1-σ = walk · t^1.5 / √3 (about 10° after four minutes here)."""
    t = max(0.0, since_calibration_s)
    drift = cfg.gyro_walk_rps_rts * t**1.5 / math.sqrt(3.0)
    return replace(cfg.errors, yaw_rad=math.hypot(cfg.errors.yaw_rad, drift))


def run_mission(
    world: World,
    detector: Detector,
    cfg: MissionConfig,
    on_frame: Callable[[FrameRecord, Frame], None] | None = None,
) -> MissionResult:
    """Fly the plan over ``world`` and return sightings, coverage and timings."""
    t_wall = time.perf_counter()
    camera = cfg.camera()
    hw = SimHardware(cfg.seed, sonar_noise=SonarNoise(outlier_p=0.0))
    loop = FlightLoop(FlightConfig(max_altitude_m=max(3.5, cfg.altitude_m + 5.0)), hw)
    rng = np.random.default_rng(cfg.seed + 100)
    gnss = SimPositionSource(np.random.default_rng(cfg.seed + 101), cfg.position_noise)
    laser = SimRangefinder(np.random.default_rng(cfg.seed + 102))
    sim_cam = SimCamera(camera, world, seed=int(rng.integers(1 << 31)))
    spacing = cfg.lane_spacing_m or lane_spacing(cfg)
    # The camera looks ahead by the centre ray's ground distance: start and end lanes that far back.
    ahead = cfg.altitude_m / math.tan(math.radians(cfg.depression_deg))
    plan = lawnmower(cfg.area, spacing, lead_in_m=ahead, lead_out_m=-ahead + 2.0)
    gains = PositionGains(speed_mps=cfg.speed_mps)
    follower: WaypointFollower | None = None
    area_poly = np.array(cfg.area.polygon())
    grid = CoverageGrid.around(area_poly, cell_m=1.0, margin_m=30.0)
    max_range = detection_range_m(camera.intrinsics, 1.7, cfg.min_person_px)
    clusterer = SightingClusterer(cfg.cluster)
    observations: list[Observation] = []
    track: list[tuple[float, float, float]] = []
    dt = 1.0 / cfg.rate_hz
    fix: PositionFix | None = None
    next_detect = 0.0
    next_pilot = 0.0
    frames = 0
    detect_s = render_s = 0.0
    armed_at: float | None = None
    completed = False
    n_ticks = round(cfg.max_time_s * cfg.rate_hz)
    for _ in range(n_ticks):
        hw.advance(dt)
        now = hw.time_s
        loop.tick(now)
        truth = hw.truth()
        f = gnss.poll(truth)
        if f is not None:
            fix = f
        h = laser.poll(truth)
        if h is not None:
            # The rangefinder measures along body z: tilt-compensate with the estimated attitude.
            c = math.cos(loop.filter.roll_rad) * math.cos(loop.filter.pitch_rad)
            loop.correct_height(h * max(0.5, c), now)
        if armed_at is None:
            if now >= 1.5:
                ok, why = loop.request_arm()
                if not ok:
                    raise RuntimeError(f"simulated vehicle would not arm: {why}")
                armed_at = now
                loop.set_setpoints(altitude_m=cfg.altitude_m)
            continue
        state = loop.snapshot()
        if fix is None or state.altitude_m is None:
            continue
        pos = extrapolate(fix, now)
        if now >= next_pilot:
            next_pilot = now + 0.02
            if follower is None and state.altitude_m > cfg.altitude_m - 1.0:
                follower = WaypointFollower(plan, gains)
            if follower is not None:
                cmd = follower.update(pos, (fix.vn_mps, fix.ve_mps), state.yaw_rad)
                loop.set_setpoints(
                    roll_rad=cmd.roll_rad, pitch_rad=cmd.pitch_rad, yaw_rate_rps=cmd.yaw_rate_rps
                )
                if follower.done:
                    completed = True
                    break
            else:
                loop.set_setpoints(roll_rad=0.0, pitch_rad=0.0, yaw_rate_rps=0.0)
        if follower is None or now < next_detect:
            continue
        next_detect = now + cfg.detect_every_s
        track.append((now, truth.position_ned_m[0], truth.position_ned_m[1]))
        t0 = time.perf_counter()
        frame = sim_cam.render(
            RenderPose(*truth.position_ned_m, truth.roll_rad, truth.pitch_rad, truth.yaw_rad)
        )
        t1 = time.perf_counter()
        dets = detector.detect(frame)
        t2 = time.perf_counter()
        render_s += t1 - t0
        detect_s += t2 - t1
        frames += 1
        pose = capture_pose(state, pos, fix)
        grid.add(footprint(camera, pose, max_range), keep=False)
        frame_obs: list[Observation] = []
        raised: list[Sighting] = []
        errors = heading_errors(cfg, now - armed_at)
        for d in dets:
            u, v = box_ground_pixel(d.x1, d.y1, d.x2, d.y2)
            est = geolocate(camera, pose, u, v, errors, max_range_m=max_range * 1.5)
            if est is None:
                continue
            obs = Observation(
                now, est.north_m, est.east_m, est.radius_m / CHI2_95_2D_SQRT, d.score, 0, frames, d.xyxy()
            )
            frame_obs.append(obs)
            r = clusterer.add(obs)
            if r is not None:
                raised.append(r)
                log.info(
                    "sighting %d raised at %.1f s: %.1f N %.1f E", r.sighting_id, now, r.north_m, r.east_m
                )
        observations += frame_obs
        if on_frame is not None:
            on_frame(FrameRecord(now, pose, dets, frame_obs, raised), frame)
    return MissionResult(
        sightings=clusterer.sightings,
        observations=observations,
        coverage=grid,
        coverage_pct=grid.percent_of(area_poly),
        frames=frames,
        sim_time_s=hw.time_s,
        wall_s=time.perf_counter() - t_wall,
        detect_s=detect_s,
        render_s=render_s,
        completed=completed,
        truth_track=track,
    )


def world_for(cfg: MissionConfig, people: int, seed: int, margin_m: float = 25.0) -> WorldConfig:
    """A field around the search area with ``margin_m`` of ground beyond it, people inside the area."""
    a = cfg.area
    size = (a.north_max_m - a.north_min_m + 2 * margin_m, a.east_max_m - a.east_min_m + 2 * margin_m)
    centre = (0.5 * (a.north_min_m + a.north_max_m), 0.5 * (a.east_min_m + a.east_max_m))
    return WorldConfig(
        size_ne_m=size,
        centre_ne_m=centre,
        people=people,
        margin_m=margin_m + 2.0,
        min_separation_m=8.0,
        seed=seed,
    )


def score(
    world: World, result: MissionResult, cfg: MissionConfig, found_within_m: float = 5.0
) -> dict[str, Any]:
    """The benchmark's figures: raised sightings against the placed people (the only use of truth)."""
    raised = [s for s in result.sightings if s.raised]
    people = world.people
    in_area = [
        p
        for p in people
        if cfg.area.north_min_m <= p.north_m <= cfg.area.north_max_m
        and cfg.area.east_min_m <= p.east_m <= cfg.area.east_max_m
    ]
    near: dict[int, list[tuple[float, Sighting]]] = {p.person_id: [] for p in in_area}
    false = 0
    for s in raised:
        # Matched against everyone placed: a person just outside the area seen by an oblique camera
        # is a true sighting, though recall counts only the people inside the area.
        dists = [(math.hypot(s.north_m - p.north_m, s.east_m - p.east_m), p) for p in people]
        if not dists or min(dists, key=lambda x: x[0])[0] > found_within_m:
            false += 1
            continue
        d, p = min(dists, key=lambda x: x[0])
        if p.person_id in near:
            near[p.person_id].append((d, s))
    found = {pid: v for pid, v in near.items() if v}
    errors = [min(v, key=lambda x: x[0])[0] for v in found.values()]
    delays = [min(v, key=lambda x: x[0])[1] for v in found.values()]
    alert = [float(s.raised_s - s.first_s) for s in delays if s.raised_s is not None]
    n = len(in_area)
    return {
        "recall": round(len(found) / n, 3) if n else None,
        "false_sightings": false,
        "sightings_per_person": round(sum(len(v) for v in found.values()) / len(found), 3) if found else None,
        "geo_error_m": {
            "median": round(float(np.median(errors)), 2) if errors else None,
            "p90": round(float(np.percentile(errors, 90)), 2) if errors else None,
        },
        "coverage_pct": round(result.coverage_pct, 1),
        "alert_delay_s": round(float(np.median(alert)), 2) if alert else None,
        "altitude_m": cfg.altitude_m,
        "persons": n,
        "found_by_sprite": {
            sprite: f"{sum(1 for p in in_area if p.sprite == sprite and p.person_id in found)}/"
            f"{sum(1 for p in in_area if p.sprite == sprite)}"
            for sprite in sorted({p.sprite for p in in_area})
        },
        "observations": len(result.observations),
        "frames": result.frames,
        "sim_time_s": round(result.sim_time_s, 1),
        "wall_s": round(result.wall_s, 1),
        "detect_ms_per_frame": round(1e3 * result.detect_s / max(1, result.frames), 1),
        "render_ms_per_frame": round(1e3 * result.render_s / max(1, result.frames), 1),
        "completed": result.completed,
    }
