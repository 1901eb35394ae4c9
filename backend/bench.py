"""``searchlight bench gcs``: one ground station process under simulated drones and browsers.

Per database (SQLite, PostgreSQL): N drones send MAVLink telemetry over UDP and sightings, snapshots
and frames over ``/ws/agent``; M browsers hold ``/ws/live`` open, some deliberately slow (they read
one message a second); a REST client polls the sighting list throughout. Reported: MAVLink
messages/s the station ingested, sightings/s stored and acknowledged, REST p50/p99, fan-out delay
(agent send → fast browser receipt of the stored sighting) p50/p99, the station's peak RSS, and
sightings lost (sent but not in the database at the end: must be 0).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--drones", type=int, default=10, help="simulated drones (default 10)")
    parser.add_argument(
        "--telemetry-hz", type=float, default=50.0, help="ATTITUDE rate per drone (default 50)"
    )
    parser.add_argument("--detections-hz", type=float, default=5.0, help="sightings per drone per second (5)")
    parser.add_argument("--frames-hz", type=float, default=5.0, help="frames per drone per second (5)")
    parser.add_argument("--clients", type=int, default=50, help="browser WebSockets (default 50)")
    parser.add_argument("--slow-clients", type=int, default=10, help="of which slow readers (default 10)")
    parser.add_argument("--duration", type=float, default=10.0, help="seconds of load per database (10)")
    parser.add_argument(
        "--databases", default="sqlite,postgresql", help="comma-separated: sqlite, postgresql (default both)"
    )
    parser.add_argument(
        "--postgres-url",
        default=os.environ.get(
            "SEARCHLIGHT_BENCH_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
        ),
        help="a PostgreSQL database to create the benchmark's own database from",
    )


def run(args: argparse.Namespace) -> int:
    import asyncio

    results: dict[str, Any] = {}
    for name in [d.strip() for d in args.databases.split(",") if d.strip()]:
        with tempfile.TemporaryDirectory(prefix="searchlight-bench-") as tmp:
            try:
                with _Database(name, Path(tmp), args.postgres_url) as url:
                    results[name] = asyncio.run(_bench(args, url, Path(tmp)))
            except BenchUnavailableError as e:
                log.warning("%s skipped: %s", name, e)
                results[name] = {"error": str(e)}
        log.info("%s: %s", name, results[name])
    print(json.dumps(results, indent=2))
    return 0 if all("error" not in r and r["sightings_lost"] == 0 for r in results.values()) else 1


class BenchUnavailableError(Exception):
    pass


class _Database:
    """A fresh database: a SQLite file, or a PostgreSQL database created and dropped around the run."""

    def __init__(self, name: str, tmp: Path, postgres_url: str) -> None:
        self.name, self.tmp, self.postgres_url = name, tmp, postgres_url
        self.created: str | None = None

    def __enter__(self) -> str:
        if self.name == "sqlite":
            return f"sqlite:///{(self.tmp / 'bench.sqlite3').as_posix()}"
        if self.name != "postgresql":
            raise BenchUnavailableError(f"unknown database {self.name!r}")
        from sqlalchemy import text
        from sqlalchemy.engine import make_url
        from sqlalchemy.exc import OperationalError

        from backend.db import make_engine

        admin = make_engine(self.postgres_url)
        self.created = f"searchlight_bench_{uuid.uuid4().hex[:10]}"
        try:
            with admin.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
                conn.execute(text(f'CREATE DATABASE "{self.created}"'))
        except OperationalError as e:
            self.created = None
            raise BenchUnavailableError(
                f"PostgreSQL unreachable: {str(e.orig).strip().splitlines()[0]}"
            ) from e
        finally:
            admin.dispose()
        return make_url(self.postgres_url).set(database=self.created).render_as_string(hide_password=False)

    def __exit__(self, *exc: object) -> None:
        if self.created is None:
            return
        from sqlalchemy import text

        from backend.db import make_engine

        admin = make_engine(self.postgres_url)
        with admin.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{self.created}" WITH (FORCE)'))
        admin.dispose()


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    index = min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))
    return round(ordered[index], 2)


async def _bench(args: argparse.Namespace, db_url: str, tmp: Path) -> dict[str, Any]:
    import asyncio
    import socket
    import subprocess
    import threading

    import httpx
    import psutil  # type: ignore[import-untyped]
    from websockets.asyncio.client import connect

    from drone_agent import protocol

    def free(kind: int) -> int:
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind(("127.0.0.1", 0))
            return int(s.getsockname()[1])

    port, mav_port = free(socket.SOCK_STREAM), free(socket.SOCK_DGRAM)
    url = f"http://127.0.0.1:{port}"
    ws_url = url.replace("http", "ws")
    log_file = (tmp / "gcs.log").open("wb")
    gcs = subprocess.Popen(
        [sys.executable, "-m", "drone_agent", "gcs", "--port", str(port), "--data-dir", str(tmp / "data"),
         "--db", db_url, "--mavlink", f"udpin:127.0.0.1:{mav_port}"],
        stdout=log_file, stderr=subprocess.STDOUT,
    )  # fmt: skip
    proc = psutil.Process(gcs.pid)
    peak_rss = 0
    try:
        async with httpx.AsyncClient(base_url=url, timeout=10) as http:
            deadline = time.monotonic() + 60
            while True:
                if gcs.poll() is not None or time.monotonic() > deadline:
                    raise BenchUnavailableError(
                        "the ground station did not start: " + (tmp / "gcs.log").read_text()[-2000:]
                    )
                try:
                    if (await http.get("/api/session")).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                await asyncio.sleep(0.1)

            stop = threading.Event()
            sender = threading.Thread(target=_send_mavlink, args=(args, mav_port, stop), daemon=True)
            send_times: dict[str, float] = {}
            acked: set[str] = set()
            sent: list[str] = []
            fanout_ms: list[float] = []
            rest_ms: list[float] = []
            running = True
            jpeg_frame = os.urandom(20_000)
            jpeg_snap = os.urandom(4_000)

            async def agent(drone_id: int) -> None:
                async with connect(f"{ws_url}/ws/agent", max_size=None) as ws:
                    await ws.send(protocol.Hello(drone_id=drone_id, agent_version="bench").model_dump_json())

                    async def read_acks() -> None:
                        async for raw in ws:
                            acked.update(protocol.Ack.model_validate_json(raw).sighting_ids)

                    reader = asyncio.create_task(read_acks())
                    period = 1.0 / args.detections_hz
                    frame_every = max(1, round(args.detections_hz / max(args.frames_hz, 1e-6)))
                    n = 0
                    next_at = time.monotonic()
                    while running:
                        n += 1
                        pose = protocol.Pose(
                            roll_rad=0.01, pitch_rad=0.0, yaw_rad=0.5, altitude_m=25.0,
                            lat_deg=47.0 + drone_id * 1e-3, lon_deg=8.0 + n * 1e-6, north_m=None, east_m=None,
                        )  # fmt: skip
                        det = protocol.Detection(x1=300, y1=200, x2=340, y2=280, score=0.8, detector="bench")
                        s = protocol.Sighting(
                            sighting_id=f"bench-{drone_id}-{n:08d}-{uuid.uuid4().hex[:6]}", drone_id=drone_id,
                            frame_id=n, capture_time=time.time(), detection=det, pose=pose, has_snapshot=True,
                        )  # fmt: skip
                        send_times[s.sighting_id] = time.monotonic()
                        sent.append(s.sighting_id)
                        await ws.send(s.model_dump_json())
                        snap = protocol.SightingSnapshot(sighting_id=s.sighting_id)
                        await ws.send(protocol.pack_binary(snap, jpeg_snap))
                        if n % frame_every == 0:
                            meta = protocol.FrameMeta(
                                drone_id=drone_id, frame_id=n, capture_time=time.time(),
                                width=640, height=480, pose=pose, detections=[det],
                            )  # fmt: skip
                            await ws.send(protocol.pack_binary(meta, jpeg_frame))
                        next_at += period
                        await asyncio.sleep(max(0.0, next_at - time.monotonic()))
                    # Wait for the last acks before closing.
                    until = time.monotonic() + 15
                    while (
                        time.monotonic() < until
                        and not {i for i in sent if i.startswith(f"bench-{drone_id}-")} <= acked
                    ):
                        await asyncio.sleep(0.05)
                    reader.cancel()

            async def browser(slow: bool) -> None:
                seen: set[str] = set()
                try:
                    async with connect(f"{ws_url}/ws/live", max_size=None, max_queue=4) as ws:
                        while running:
                            try:
                                raw = await asyncio.wait_for(ws.recv(), 1.0)
                            except TimeoutError:
                                continue
                            if slow:
                                await asyncio.sleep(1.0)
                                continue
                            if isinstance(raw, str) and raw.startswith('{"type":"sighting"'):
                                sid = json.loads(raw)["data"]["id"]
                                at = send_times.get(sid)
                                if at is not None and sid not in seen:
                                    seen.add(sid)
                                    fanout_ms.append((time.monotonic() - at) * 1000)
                except Exception as e:  # a slow client being cut off is expected
                    if not slow:
                        log.warning("fast browser disconnected: %r", e)

            async def rest() -> None:
                paths = [
                    "/api/sightings?limit=50",
                    "/api/drones",
                    "/api/sightings?min_score=0.5&limit=20&sort=-score",
                ]
                i = 0
                while running:
                    started = time.monotonic()
                    r = await http.get(paths[i % len(paths)])
                    r.raise_for_status()
                    rest_ms.append((time.monotonic() - started) * 1000)
                    i += 1
                    await asyncio.sleep(0.05)

            async def watch_rss() -> None:
                nonlocal peak_rss
                while True:
                    try:
                        peak_rss = max(peak_rss, proc.memory_info().rss)
                    except psutil.Error:
                        return
                    await asyncio.sleep(0.2)

            rss_task = asyncio.create_task(watch_rss())
            browsers = [asyncio.create_task(browser(i < args.slow_clients)) for i in range(args.clients)]
            await asyncio.sleep(0.5)
            before = sum(d["messages_received"] for d in (await http.get("/api/drones")).json())
            sender.start()
            started = time.monotonic()
            agents = [asyncio.create_task(agent(i + 1)) for i in range(args.drones)]
            rest_task = asyncio.create_task(rest())
            await asyncio.sleep(args.duration)
            running = False
            elapsed = time.monotonic() - started
            stop.set()
            after = sum(d["messages_received"] for d in (await http.get("/api/drones")).json())
            rest_task.cancel()
            await asyncio.gather(*agents, return_exceptions=True)
            acked_at = time.monotonic() - started
            await asyncio.gather(*browsers, return_exceptions=True)
            sender.join(2)
            stored = (await http.get("/api/sightings", params={"limit": 1})).json()["total"]
            rss_task.cancel()
            with contextlib.suppress(OSError):
                peak_rss = max(peak_rss, _vm_hwm(gcs.pid))
        if stored < len(sent):
            log.warning("ground station log:\n%s", (tmp / "gcs.log").read_text(errors="replace")[-4000:])
        return {
            "ingest_msgs_per_s": round((after - before) / elapsed, 1),
            "sightings_per_s": round(len(acked) / acked_at, 1),
            "rest_ms": {"p50": _percentile(rest_ms, 50), "p99": _percentile(rest_ms, 99)},
            "fanout_ms": {"p50": _percentile(fanout_ms, 50), "p99": _percentile(fanout_ms, 99)},
            "peak_rss_mb": round(peak_rss / 2**20, 1),
            "sightings_lost": max(0, len(sent) - stored),
            "sightings_unacknowledged": len(set(sent) - acked),
            "sightings_sent": len(sent),
            "rest_requests": len(rest_ms),
            "fanout_samples": len(fanout_ms),
        }
    finally:
        gcs.terminate()
        try:
            gcs.wait(15)
        except subprocess.TimeoutExpired:
            gcs.kill()
            gcs.wait()
        log_file.close()


def _vm_hwm(pid: int) -> int:
    """Peak resident set size (Linux), in bytes."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    return 0


def _send_mavlink(args: argparse.Namespace, port: int, stop: Any) -> None:
    """All drones' telemetry from one thread: ATTITUDE at --telemetry-hz, position 10 Hz, heartbeat 1 Hz."""
    import socket

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import common as mavlink

    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(args.drones)]
    mavs = [mavlink.MAVLink(None, srcSystem=i + 1, srcComponent=1) for i in range(args.drones)]
    period = 1.0 / args.telemetry_hz
    tick = 0
    next_at = time.monotonic()
    while not stop.is_set():
        boot_ms = int(tick * period * 1000) % 2**32
        for i, (sock, mav) in enumerate(zip(socks, mavs, strict=True)):
            packets = [mav.attitude_encode(boot_ms, 0.01, 0.02, 0.3, 0, 0, 0).pack(mav)]
            if tick % max(1, round(args.telemetry_hz / 10)) == 0:
                packets.append(
                    mav.global_position_int_encode(
                        boot_ms, int((47 + i * 1e-3) * 1e7), int(8e7), 500_000, 25_000, 0, 0, 0, 9000
                    ).pack(mav)
                )
            if tick % max(1, round(args.telemetry_hz)) == 0:
                packets.append(
                    mav.heartbeat_encode(
                        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC,
                        mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0, mavlink.MAV_STATE_ACTIVE,
                    ).pack(mav)
                )  # fmt: skip
            for packet in packets:
                sock.sendto(packet, ("127.0.0.1", port))
        tick += 1
        next_at += period
        time.sleep(max(0.0, next_at - time.monotonic()))
    for sock in socks:
        sock.close()
