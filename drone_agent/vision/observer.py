"""The observer: a frame's detections and the drone's pose at capture → sightings on the ground.

One place for what turns boxes into reports, whatever the camera: each box is geolocated with the
*estimated* pose (never a simulator's truth), clustered with earlier ones into sightings (a person
seen in several frames is one sighting), and the frame's footprint measured for the searched area.
Without a pose (a drone with no position source) detections cannot be placed: they are reported
as sightings without a position, one per person in view (:meth:`SearchObserver.unplaced`).
Sighting ids come from :func:`sighting_id` only. Pure: no threads, no I/O.
"""

from __future__ import annotations

import itertools
import logging
import math
import secrets
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from drone_agent.vision.detectors.base import Detection
from searchlight import defaults, protocol
from searchlight.geo.camera import Camera, Intrinsics, Mount
from searchlight.geo.cluster import ClusterConfig, Observation, SightingClusterer
from searchlight.geo.cluster import Sighting as Cluster
from searchlight.geo.coverage import detection_range_m, footprint
from searchlight.geo.geolocate import (
    CHI2_95_2D_SQRT,
    CapturePose,
    ErrorModel,
    LocalTangentPlane,
    box_ground_pixel,
    geolocate,
)

log = logging.getLogger(__name__)

FRAMES_KEPT = 24  # recent frames, for the snapshot of a sighting raised on a later frame
PERSON_HEIGHT_M = defaults.PERSON_HEIGHT_M
# Without a pose: a box overlapping one seen this recently (IoU) is the same person again.
UNPLACED_COOLDOWN_S = 10.0
UNPLACED_IOU = 0.3


@dataclass(frozen=True, slots=True)
class ObserverConfig:
    """The camera's optics and mount (deg), the smallest person the detector finds (px: it bounds
    the range a box is believed at), the pose's 1-σ errors, the gyro's bias random walk
    (rad/s/√s: see :func:`heading_errors`) and when a cluster becomes a sighting."""

    hfov_deg: float = defaults.CAMERA_HFOV_DEG
    depression_deg: float = defaults.CAMERA_DEPRESSION_DEG
    min_person_px: float = defaults.MIN_PERSON_PX
    errors: ErrorModel = field(default_factory=ErrorModel)
    gyro_walk_rps_rts: float = defaults.GYRO_WALK_RPS_RTS
    cluster: ClusterConfig = field(default_factory=ClusterConfig)

    def camera(self, width_px: int, height_px: int) -> Camera:
        k = Intrinsics.from_fov(width_px, height_px, math.radians(self.hfov_deg))
        return Camera(k, Mount.oblique(self.depression_deg))


def heading_errors(cfg: ObserverConfig, since_first_frame_s: float) -> ErrorModel:
    """The geolocation error model ``since_first_frame_s`` after the first frame (the gyro was
    calibrated before it). Without a compass the heading is the integrated gyro, whose bias
    wanders as a random walk: the heading error is that walk integrated, 1-σ = walk · t^1.5 / √3
    (about 10° after four minutes at the default walk)."""
    t = max(0.0, since_first_frame_s)
    drift = cfg.gyro_walk_rps_rts * t**1.5 / math.sqrt(3.0)
    return replace(cfg.errors, yaw_rad=math.hypot(cfg.errors.yaw_rad, drift))


def sighting_id(drone_id: int, boot: str, seq: int) -> str:
    """The one sighting id format: drone, this run's random boot tag, the run's sighting number, and
    a random tail that makes it unguessable, so nobody who saw earlier ids can store the next one
    first. Callers keep the id they were given (a cluster's updates name it)."""
    return f"{drone_id}-{boot}-s{seq:04d}-{secrets.token_hex(8)}"


@dataclass
class Observed:
    """What one processed frame produced, in the protocol's terms."""

    footprint: protocol.Footprint | None
    raised: list[tuple[protocol.Sighting, Observation]]
    updates: list[protocol.SightingUpdate]
    observations: list[Observation]


class SearchObserver:
    """Geolocates a frame's detections with the estimated pose, clusters them into sightings and
    measures the frame's footprint. Positions are north/east (m) of ``ltp``'s origin; without one
    they are relative to wherever the pose's origin is."""

    def __init__(
        self,
        cfg: ObserverConfig,
        drone_id: int,
        ltp: LocalTangentPlane | None,
        boot: str | None = None,
    ) -> None:
        self.cfg = cfg
        self.drone_id = drone_id
        self.ltp = ltp
        self.boot = boot or secrets.token_hex(3)
        self.clusterer = SightingClusterer(cfg.cluster)
        self._seq = itertools.count(1)  # one numbering for placed and unplaced sightings
        self._ids: dict[int, str] = {}  # cluster → its sighting id
        self._recent: list[tuple[float, Detection]] = []
        self._cameras: dict[tuple[int, int], tuple[Camera, float]] = {}
        self._first_capture: float | None = None

    def camera(self, size: tuple[int, int]) -> tuple[Camera, float]:
        """The camera model for frames of ``size`` (width, height px) and its detection range (m)."""
        if size not in self._cameras:
            cam = self.cfg.camera(*size)
            self._cameras[size] = (
                cam,
                detection_range_m(cam.intrinsics, PERSON_HEIGHT_M, self.cfg.min_person_px),
            )
        return self._cameras[size]

    def sighting_id(self, cluster: Cluster) -> str:
        if cluster.sighting_id not in self._ids:
            self._ids[cluster.sighting_id] = sighting_id(self.drone_id, self.boot, next(self._seq))
        return self._ids[cluster.sighting_id]

    def carried(self) -> list[tuple[str, Cluster]]:
        """The raised sightings with their ids, the most recently seen first: what a later run of
        this agent takes back (:meth:`carry_over`) to go on updating them."""
        raised = sorted(self.clusterer.raised(), key=lambda c: c.last_s, reverse=True)
        return [(self.sighting_id(c), c) for c in raised]

    def carry_over(self, carried: Sequence[tuple[str, Cluster]], now_s: float) -> int:
        """Take back an earlier run's raised sightings under their ids, so that the same person
        seen again updates the sighting already reported instead of raising another; those too
        old to take observations (the clusterer's ``max_gap_s``) are left out. Returns how many."""
        kept = 0
        for sid, cluster in carried:
            if not cluster.raised or now_s - cluster.last_s > self.cfg.cluster.max_gap_s:
                continue
            self._ids[self.clusterer.adopt(cluster).sighting_id] = sid
            kept += 1
        return kept

    def unplaced(
        self, capture_time: float, frame_id: int, detections: Sequence[Detection]
    ) -> list[protocol.Sighting]:
        """Sightings from a frame whose pose is unknown (no position source): nothing can be put
        on the ground or clustered there, so a box is a new sighting unless it overlaps one seen
        in the last :data:`UNPLACED_COOLDOWN_S` (each sighting refreshes it)."""
        self._recent = [(t, d) for t, d in self._recent if capture_time - t < UNPLACED_COOLDOWN_S]
        out = []
        for d in detections:
            if all(_iou(d, seen) < UNPLACED_IOU for _, seen in self._recent):
                out.append(
                    protocol.Sighting(
                        sighting_id=sighting_id(self.drone_id, self.boot, next(self._seq)),
                        drone_id=self.drone_id,
                        frame_id=frame_id,
                        capture_time=capture_time,
                        detection=wire_detection(d),
                        pose=None,
                    )
                )
            self._recent.append((capture_time, d))
        return out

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
        self,
        capture_time: float,
        frame_id: int,
        size: tuple[int, int],
        detections: Sequence[Detection],
        pose: CapturePose,
    ) -> Observed:
        """One frame (``size`` = width, height px) taken at ``capture_time`` (s) from ``pose``."""
        camera, max_range_m = self.camera(size)
        out = Observed(None, [], [], [])
        poly = footprint(camera, pose, max_range_m)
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
            est = geolocate(camera, pose, u, v, errors, max_range_m=max_range_m * 1.5)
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
            out.observations.append(obs)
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
            detection=wire_detection(Detection(x1, y1, x2, y2, best.score, detector=detector)),
            pose=None,
            position=self.position(s.north_m, s.east_m, s.radius95_m),
            observations=s.count,
        )


def wire_detection(d: Detection) -> protocol.Detection:
    """A detection as the protocol carries it (score clamped to 0..1)."""
    return protocol.Detection(
        x1=d.x1, y1=d.y1, x2=d.x2, y2=d.y2, score=min(1.0, max(0.0, d.score)), detector=d.detector
    )


def _iou(a: Detection, b: Detection) -> float:
    ix = max(0.0, min(a.x2, b.x2) - max(a.x1, b.x1))
    iy = max(0.0, min(a.y2, b.y2) - max(a.y1, b.y1))
    inter = ix * iy
    union = a.width * a.height + b.width * b.height - inter
    return inter / union if union > 0 else 0.0


class FrameCache:
    """The last few encoded frames by id, for snapshot crops of a sighting's best observation."""

    def __init__(self, size: int = FRAMES_KEPT) -> None:
        self.size = size
        self._frames: OrderedDict[int, bytes] = OrderedDict()

    def put(self, frame_id: int, jpeg: bytes) -> None:
        self._frames[frame_id] = jpeg
        while len(self._frames) > self.size:
            self._frames.popitem(last=False)

    def get(self, frame_id: int) -> bytes | None:
        return self._frames.get(frame_id)

    def crop(
        self, frame_id: int, box: tuple[float, float, float, float], margin: float = 0.25
    ) -> bytes | None:
        """The box (grown by ``margin`` of its size each side) as a JPEG, or None if the frame is gone."""
        from drone_agent.jpeg import decode_jpeg, encode_jpeg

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
