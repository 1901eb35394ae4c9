"""The search mission in real time, inside the agent (``searchlight agent --sim``).

    flight loop thread (250 Hz) --call_soon(sample)--> simulated GNSS + laser, true pose
        |                                                     |  (shared memory, for the camera only)
    mission-pilot thread (50 Hz): lawnmower → attitude        v
        setpoints; estimated pose history             vision process: sim camera renders from the
                                                      true pose → detector → JPEG (latest wins)
    mission-observe thread: each result → estimated pose at capture → geolocate → cluster
        → sightings (spool → uplink), updates, footprints, frames (uplink)

The flight loop never waits: the sensor sample runs as one short call between two ticks, and the
pilot and the observer only read what it left. The simulator's true pose leaves the loop for one
purpose, rendering the camera's picture (a camera sees the world as it is); everything that locates
a person uses the estimated pose: attitude and height from the flight loop, position from the
GNSS-like source.
"""

from __future__ import annotations

import bisect
import logging
import math
import secrets
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from drone_agent import protocol
from drone_agent.control.loop import FlightLoop, FlightMode
from drone_agent.geo.camera import Camera
from drone_agent.geo.cluster import Observation, SightingClusterer
from drone_agent.geo.cluster import Sighting as Cluster
from drone_agent.geo.coverage import detection_range_m, footprint
from drone_agent.geo.geolocate import (
    CHI2_95_2D_SQRT,
    CapturePose,
    LocalTangentPlane,
    box_ground_pixel,
    geolocate,
)
from drone_agent.mission.pilot import PositionGains, WaypointFollower
from drone_agent.mission.planner import lawnmower
from drone_agent.mission.run import MissionConfig, heading_errors, lane_spacing, world_for
from drone_agent.mission.sensors import (
    PositionFix,
    SimPositionSource,
    SimRangefinder,
    capture_pose,
    extrapolate,
)
from drone_agent.sim.world import SPRITES, PlacedPerson, WorldConfig
from drone_agent.vision.detectors.base import Detection, Frame

log = logging.getLogger(__name__)

PILOT_HZ = 50.0
POSE_HISTORY_S = 10.0
# The camera stamps a frame when rendering ends; the pose it shows was sampled about one render
# (≈ 20 ms at 640x360) before.
RENDER_LATENCY_S = 0.02
FRAMES_KEPT = 24  # recent frames, for the snapshot of a sighting raised on a later frame
SAMPLE_TIMEOUT_S = 0.2


# The camera's pose: true state, for rendering only ----------------------------------------------------
class TruthShare:
    """The simulator's true camera pose in shared memory: written by the agent, read by the camera
    renderer in the vision process. A sequence lock: odd while written, a reader retries."""

    FIELDS = 7  # seq, north, east, down (m), roll, pitch, yaw (rad)

    def __init__(self, name: str | None = None) -> None:
        if name is None:
            self.shm = shared_memory.SharedMemory(create=True, size=8 * self.FIELDS)
            self.owner = True
        else:
            self.shm = shared_memory.SharedMemory(name=name)
            self.owner = False
        self.values: Any = np.ndarray((self.FIELDS,), np.float64, self.shm.buf)
        if self.owner:
            self.values[:] = 0.0

    @property
    def name(self) -> str:
        return self.shm.name

    def write(
        self, north_m: float, east_m: float, down_m: float, roll: float, pitch: float, yaw: float
    ) -> None:
        v = self.values
        v[0] += 1.0
        v[1:] = (north_m, east_m, down_m, roll, pitch, yaw)
        v[0] += 1.0

    def read(self) -> tuple[float, float, float, float, float, float] | None:
        v = self.values
        for _ in range(50):
            s = float(v[0])
            if s == 0.0:
                return None
            if int(s) % 2:
                continue
            out = tuple(float(x) for x in v[1:])
            if float(v[0]) == s:
                return out[0], out[1], out[2], out[3], out[4], out[5]
        return None

    def close(self) -> None:
        self.values = np.zeros(self.FIELDS)
        self.shm.close()
        if self.owner:
            self.shm.unlink()


def build_world_config(
    cfg: MissionConfig, people: int, seed: int, placed: Sequence[tuple[float, float]], sprite: str | None
) -> tuple[WorldConfig, list[PlacedPerson]]:
    """The mission's default world, and the people in it: ``placed`` (north, east in m) replaces the
    random ones when given."""
    world_cfg = world_for(cfg, 0 if placed else people, seed)
    extra = [
        PlacedPerson(i, float(n), float(e), sprite or SPRITES[i % len(SPRITES)])
        for i, (n, e) in enumerate(placed)
    ]
    return world_cfg, extra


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
        from drone_agent.sim.world import make_world

        world = make_world(self.world)
        world.people += self.extra_people
        self._state = (TruthShare(self.truth_name), SimCamera(self.camera, world, seed=self.seed))
        return self._state

    def __call__(self, i: int) -> Frame:
        from drone_agent.sim.camera import RenderPose

        share, cam = self._state or self._open()
        pose = share.read() or (0.0, 0.0, -0.15, 0.0, 0.0, 0.0)
        frame: Frame = cam.render(RenderPose(*pose))
        return frame


# The pilot: sensors, lawnmower, estimated pose -----------------------------------------------------------
@dataclass(frozen=True, slots=True)
class _Sample:
    wall_s: float
    sim_s: float
    fix: PositionFix | None


class MissionPilot:
    """Runs the simulated position and height sensors on the loop's thread and flies the plan.

    ``fly=False`` (``--no-sim-autopilot``): sensors and the estimated pose only; whoever arms the
    vehicle flies it.
    """

    def __init__(
        self,
        flight: FlightLoop,
        hardware: Any,
        cfg: MissionConfig,
        truth: TruthShare,
        *,
        fly: bool = True,
        seed: int = 0,
    ) -> None:
        self.flight = flight
        self.hw = hardware
        self.cfg = cfg
        self.truth = truth
        self.fly = fly
        self.gnss = SimPositionSource(np.random.default_rng(seed + 101), cfg.position_noise)
        self.laser = SimRangefinder(np.random.default_rng(seed + 102))
        spacing = cfg.lane_spacing_m or lane_spacing(cfg)
        ahead = cfg.altitude_m / math.tan(math.radians(cfg.depression_deg))
        self.plan = lawnmower(cfg.area, spacing, lead_in_m=ahead, lead_out_m=-ahead + 2.0)
        self.follower: WaypointFollower | None = None
        self.completed = False
        self._fix: PositionFix | None = None
        self._arming: Any = None
        self._armed_once = False
        self._poses: deque[tuple[float, CapturePose]] = deque(maxlen=round(POSE_HISTORY_S * PILOT_HZ))
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mission-pilot", daemon=True)

    # On the flight loop's thread, between two ticks: keep it short.
    def _sample(self) -> _Sample:
        t = self.hw.truth()
        n, e, d = t.position_ned_m
        self.truth.write(n, e, d, t.roll_rad, t.pitch_rad, t.yaw_rad)
        fix = self.gnss.poll(t)
        h = self.laser.poll(t)
        if h is not None:
            # The rangefinder measures along body z: tilt-compensate with the estimated attitude.
            f = self.flight.filter
            c = math.cos(f.roll_rad) * math.cos(f.pitch_rad)
            self.flight.correct_height(h * max(0.5, c), self.flight.time_s)
        return _Sample(time.time(), t.time_s, fix)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        period = 1.0 / PILOT_HZ
        while not self._stop.wait(period):
            try:
                sample = self.flight.call_soon(self._sample).result(timeout=SAMPLE_TIMEOUT_S)
            except Exception:  # the loop is not ticking (stopping) or the sample failed
                continue
            self.step(sample)

    def step(self, sample: _Sample) -> None:
        if sample.fix is not None:
            self._fix = sample.fix
        state = self.flight.snapshot()
        fix = self._fix
        if fix is not None and state.altitude_m is not None:
            pose = capture_pose(state, extrapolate(fix, sample.sim_s), fix)
            with self._lock:
                self._poses.append((sample.wall_s, pose))
        if self.fly:
            self._fly(state, fix, sample.sim_s)

    def _fly(self, state: Any, fix: PositionFix | None, sim_s: float) -> None:
        if self._arming is not None and self._arming.done():
            ok = self._arming.result()[0]
            self._arming = None
            self._armed_once = ok  # refused (not ready yet): try again
            if ok:
                self.flight.set_setpoints(altitude_m=self.cfg.altitude_m)
                log.info("mission: armed, climbing to %.0f m", self.cfg.altitude_m)
        if not state.armed:
            ready = state.mode != FlightMode.CALIBRATING and state.health.gyro_calibrated
            # Once: a vehicle disarmed mid-mission stays down.
            if self._arming is None and ready and self.follower is None and not self._armed_once:
                self._armed_once = True
                self._arming = self.flight.call_soon(self.flight.request_arm)
            return
        if fix is None or state.altitude_m is None:
            self.flight.set_setpoints(roll_rad=0.0, pitch_rad=0.0, yaw_rate_rps=0.0)
            return
        if self.follower is None:
            if state.altitude_m < self.cfg.altitude_m - 1.0:
                self.flight.set_setpoints(roll_rad=0.0, pitch_rad=0.0, yaw_rate_rps=0.0)
                return
            self.follower = WaypointFollower(self.plan, PositionGains(speed_mps=self.cfg.speed_mps))
            log.info("mission: at %.1f m, flying %d lanes", state.altitude_m, len(self.plan) // 2)
        pos = extrapolate(fix, sim_s)
        cmd = self.follower.update(pos, (fix.vn_mps, fix.ve_mps), state.yaw_rad)
        self.flight.set_setpoints(
            roll_rad=cmd.roll_rad, pitch_rad=cmd.pitch_rad, yaw_rate_rps=cmd.yaw_rate_rps
        )
        if self.follower.done and not self.completed:
            self.completed = True
            log.info("mission: plan complete, holding over the last waypoint")

    def pose_at(self, wall_s: float, max_gap_s: float = 0.1) -> CapturePose | None:
        """The estimated pose nearest ``wall_s`` (Unix time), if one was sampled within ``max_gap_s``."""
        with self._lock:
            poses = list(self._poses)
        if not poses:
            return None
        times = [t for t, _ in poses]
        i = bisect.bisect_left(times, wall_s)
        near = [j for j in (i - 1, i) if 0 <= j < len(poses)]
        j = min(near, key=lambda k: abs(times[k] - wall_s))
        return poses[j][1] if abs(times[j] - wall_s) <= max_gap_s else None


# The observer: detections → positions → sightings, footprints ---------------------------------------------
@dataclass
class Observed:
    """What one processed frame produced, in the protocol's terms."""

    footprint: protocol.Footprint | None
    raised: list[tuple[protocol.Sighting, Observation]]
    updates: list[protocol.SightingUpdate]


class SearchObserver:
    """Geolocates a frame's detections with the estimated pose, clusters them into sightings and
    measures the frame's footprint. Pure: no threads, no I/O."""

    def __init__(
        self, cfg: MissionConfig, drone_id: int, ltp: LocalTangentPlane | None, boot: str | None = None
    ) -> None:
        self.cfg = cfg
        self.camera = cfg.camera()
        self.drone_id = drone_id
        self.ltp = ltp
        self.boot = boot or secrets.token_hex(3)
        self.clusterer = SightingClusterer(cfg.cluster)
        self.max_range_m = detection_range_m(self.camera.intrinsics, 1.7, cfg.min_person_px)
        # The gyro was calibrated before the first frame: time since then is at least this.
        self._first_capture: float | None = None

    def sighting_id(self, cluster: Cluster) -> str:
        return f"{self.drone_id}-{self.boot}-s{cluster.sighting_id:04d}"

    def position(self, north_m: float, east_m: float, radius_m: float) -> protocol.GroundPosition:
        lat = lon = None
        if self.ltp is not None:
            lat, lon, _ = self.ltp.to_geodetic(north_m, east_m)
        return protocol.GroundPosition(
            north_m=round(north_m, 3),
            east_m=round(east_m, 3),
            radius_m=round(radius_m, 3),
            relative=self.ltp is None,
            lat_deg=lat,
            lon_deg=lon,
        )

    def protocol_pose(self, pose: CapturePose) -> protocol.Pose:
        lat = lon = None
        if self.ltp is not None:
            lat, lon, _ = self.ltp.to_geodetic(pose.north_m, pose.east_m)
        return protocol.Pose(
            roll_rad=pose.roll_rad,
            pitch_rad=pose.pitch_rad,
            yaw_rad=pose.yaw_rad,
            altitude_m=pose.height_m,
            lat_deg=lat,
            lon_deg=lon,
            north_m=pose.north_m,
            east_m=pose.east_m,
        )

    def process(
        self, capture_time: float, frame_id: int, detections: Sequence[Detection], pose: CapturePose
    ) -> Observed:
        out = Observed(None, [], [])
        poly = footprint(self.camera, pose, self.max_range_m)
        if len(poly) >= 3:
            deg = None
            if self.ltp is not None:
                deg = [self.ltp.to_geodetic(float(n), float(e))[:2] for n, e in poly]
                deg = [(round(a, 8), round(b, 8)) for a, b in deg]
            out.footprint = protocol.Footprint(
                frame_id=frame_id,
                capture_time=capture_time,
                polygon_ne_m=[(round(float(n), 2), round(float(e), 2)) for n, e in poly],
                polygon_deg=deg,
            )
        if self._first_capture is None:
            self._first_capture = capture_time
        errors = heading_errors(self.cfg, capture_time - self._first_capture)
        for d in detections:
            u, v = box_ground_pixel(d.x1, d.y1, d.x2, d.y2)
            est = geolocate(self.camera, pose, u, v, errors, max_range_m=self.max_range_m * 1.5)
            if est is None:
                continue
            obs = Observation(
                capture_time,
                est.north_m,
                est.east_m,
                est.radius_m / CHI2_95_2D_SQRT,
                d.score,
                self.drone_id,
                frame_id,
                d.xyxy(),
            )
            joined = self.clusterer.associate(obs)
            raised = self.clusterer.add(obs)
            if raised is not None:
                out.raised.append((self._sighting(raised, d.detector), raised.best))
                log.info(
                    "sighting %s raised: %.1f N %.1f E ±%.1f m (%d frames)",
                    self.sighting_id(raised),
                    raised.north_m,
                    raised.east_m,
                    raised.radius95_m,
                    raised.count,
                )
            elif joined is not None and joined.raised:
                out.updates.append(
                    protocol.SightingUpdate(
                        sighting_id=self.sighting_id(joined),
                        drone_id=self.drone_id,
                        last_seen=joined.last_s,
                        observations=joined.count,
                        position=self.position(joined.north_m, joined.east_m, joined.radius95_m),
                        best_score=joined.best.score,
                    )
                )
        return out

    def _sighting(self, s: Cluster, detector: str) -> protocol.Sighting:
        best = s.best
        x1, y1, x2, y2 = best.box or (0.0, 0.0, 1.0, 1.0)
        return protocol.Sighting(
            sighting_id=self.sighting_id(s),
            drone_id=self.drone_id,
            frame_id=best.frame_id,
            capture_time=best.time_s,
            detection=protocol.Detection(
                x1=x1, y1=y1, x2=x2, y2=y2, score=min(1.0, max(0.0, best.score)), detector=detector
            ),
            pose=None,
            position=self.position(s.north_m, s.east_m, s.radius95_m),
            observations=s.count,
        )


class FrameCache:
    """The last few encoded frames by id, for snapshot crops of a sighting's best observation."""

    def __init__(self, size: int = FRAMES_KEPT) -> None:
        self.size = size
        self._frames: OrderedDict[int, bytes] = OrderedDict()

    def put(self, frame_id: int, jpeg: bytes) -> None:
        self._frames[frame_id] = jpeg
        while len(self._frames) > self.size:
            self._frames.popitem(last=False)

    def crop(
        self, frame_id: int, box: tuple[float, float, float, float], margin: float = 0.25
    ) -> bytes | None:
        """The box (grown by ``margin`` of its size each side) as a JPEG, or None if the frame is gone."""
        from drone_agent.link.uplink import decode_jpeg, encode_jpeg

        jpeg = self._frames.get(frame_id)
        if jpeg is None:
            return None
        image = decode_jpeg(jpeg)
        h, w = image.shape[:2]
        x1, y1, x2, y2 = box
        mx, my = margin * (x2 - x1), margin * (y2 - y1)
        a, b = max(0, int(x1 - mx)), max(0, int(y1 - my))
        c, d = min(w, math.ceil(x2 + mx)), min(h, math.ceil(y2 + my))
        if c <= a or d <= b:
            return None
        return encode_jpeg(np.ascontiguousarray(image[b:d, a:c]), 85)[0]


# The stages together ---------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class LiveMissionSettings:
    """The mission (plan, camera, thresholds), the simulated world (``people`` at random, or at
    ``placed`` positions wearing ``sprite``), the camera's frame rate (Hz) and the detector."""

    mission: MissionConfig
    people: int = 6
    placed: tuple[tuple[float, float], ...] = ()
    sprite: str | None = None
    world_seed: int = 1
    camera_fps: float = 4.0
    detector: Any = None  # a DetectorChoice; None: the default
    detector_explicit: bool = False  # chosen by the operator: no fallback when it cannot load
    fly: bool = True


class LiveMission:
    """Pilot, camera + detector (the vision process) and observer, started in that order and stopped
    in reverse. Results go to ``uplink`` (None: counted only)."""

    def __init__(
        self,
        settings: LiveMissionSettings,
        flight: FlightLoop,
        hardware: Any,
        uplink: Any,
        drone_id: int,
        ltp: LocalTangentPlane | None,
    ) -> None:
        from drone_agent.mission.detection import default_detector

        self.settings = settings
        self.uplink = uplink
        self.detector = settings.detector or default_detector()
        cfg = settings.mission
        self.truth = TruthShare()
        self.pilot = MissionPilot(flight, hardware, cfg, self.truth, fly=settings.fly, seed=cfg.seed)
        self.observer = SearchObserver(cfg, drone_id, ltp)
        self.frames = FrameCache()
        self.pipeline: Any = None
        self.counts = {"results": 0, "located_frames": 0, "observations": 0, "raised": 0, "updates": 0}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._observe, name="mission-observe", daemon=True)
        if uplink is not None and ltp is not None:
            uplink.home = protocol.Home(lat_deg=ltp.lat0_deg, lon_deg=ltp.lon0_deg, alt_m=ltp.alt0_m)

    def _source(self) -> Any:
        from drone_agent.vision.capture import RenderSource

        s = self.settings
        world_cfg, extra = build_world_config(s.mission, s.people, s.world_seed, s.placed, s.sprite)
        renderer = SimCameraRenderer(self.truth.name, world_cfg, extra, s.mission.camera(), seed=s.world_seed)
        return RenderSource(renderer, fps=s.camera_fps)

    def start(self) -> None:
        from drone_agent.errors import StartupError
        from drone_agent.mission.detection import FALLBACK, DetectorChoice
        from drone_agent.vision.pipeline import VisionPipeline

        self.pilot.start()
        try:
            self.pipeline = VisionPipeline(self._source(), self.detector.pipeline_config())
            self.pipeline.start()
        except StartupError as e:
            if self.settings.detector_explicit or self.detector.name == FALLBACK:
                self.pilot.stop()
                raise
            log.warning("detector %s unavailable (%s); using %s", self.detector.name, e, FALLBACK)
            self.detector = DetectorChoice(FALLBACK, self.detector.threshold, self.detector.tile_px)
            self.pipeline = VisionPipeline(self._source(), self.detector.pipeline_config())
            self.pipeline.start()
        log.info("mission: camera %.0f fps into %s (vision pid %s)", self.settings.camera_fps,
                 self.detector.name, self.pipeline.pid)  # fmt: skip
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        if self.pipeline is not None:
            self.pipeline.stop()
        self.pilot.stop()
        self.truth.close()
        log.info("mission: %s", self.counts)

    def _observe(self) -> None:
        seq = 0
        while not self._stop.is_set():
            r = self.pipeline.wait_result(newer_than=seq, timeout_s=0.5)
            if r is None:
                continue
            seq = r.seq
            self.counts["results"] += 1
            try:
                self.handle(r.capture_time, r.jpeg, (r.width, r.height), r.detections)
            except Exception:  # one bad frame must not end the search
                log.exception("mission: frame %d not processed", r.frame_id)

    def handle(
        self, capture_time: float, jpeg: bytes, size: tuple[int, int], detections: Sequence[Detection]
    ) -> None:
        pose = self.pilot.pose_at(capture_time - RENDER_LATENCY_S)
        wire = tuple(
            protocol.Detection(
                x1=d.x1, y1=d.y1, x2=d.x2, y2=d.y2, score=min(1.0, max(0.0, d.score)), detector=d.detector
            )
            for d in detections
        )
        ppose = self.observer.protocol_pose(pose) if pose is not None else None
        up = self.uplink
        frame_id = (
            up.offer_jpeg(jpeg, size, wire, ppose, capture_time) if up is not None else self.counts["results"]
        )
        if pose is None:
            return  # no position fix or height yet: nothing can be placed on the ground
        self.counts["located_frames"] += 1
        self.frames.put(frame_id, jpeg)
        result = self.observer.process(capture_time, frame_id, detections, pose)
        self.counts["observations"] += len(detections)
        if up is None:
            self.counts["raised"] += len(result.raised)
            return
        if result.footprint is not None:
            up.add_footprint(result.footprint)
        for sighting, best in result.raised:
            snapshot = self.frames.crop(best.frame_id, best.box) if best.box else None
            up.record_sighting(
                sighting.model_copy(update={"pose": ppose if best.frame_id == frame_id else None}), snapshot
            )
            self.counts["raised"] += 1
        for update in result.updates:
            up.update_sighting(update)
            self.counts["updates"] += 1
