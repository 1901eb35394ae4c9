"""``searchlight bench link --json``: the frame/sighting stream through a throttled, then cut, link.

A real simulated agent (``searchlight agent --sim``) streams to a stub ground station through a TCP
proxy that limits throughput and, for the outage, silently swallows all traffic (the worst case:
no reset, the agent must notice by itself). Reported: frames and bytes delivered vs produced at each
throughput, capture→receipt latency (p50/p99), the agent's resident memory, and how many sightings
recorded by the agent never reached the ground station (must be 0).

:class:`GcsStub` and :class:`Proxy` are also what the link tests use.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _LoopThread:
    """An asyncio loop in a daemon thread; ``call`` runs a coroutine on it and waits (with a timeout)."""

    def __init__(self, name: str) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, name=name, daemon=True)
        self.thread.start()

    def call(self, coro: Any, timeout_s: float = 10.0) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout_s)

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(timeout=5.0)


@dataclass
class Received:
    frames: list[tuple[int, float, float, int]] = field(default_factory=list)  # id, capture, receipt, bytes
    sightings: Counter[str] = field(default_factory=Counter)  # id -> times received
    snapshots: set[str] = field(default_factory=set)
    hellos: int = 0


class GcsStub:
    """A ground station's ``/ws/agent`` that stores sightings idempotently and acks them by id."""

    def __init__(self, port: int | None = None) -> None:
        self.port = port or _free_port()
        self.received = Received()
        self.lock = threading.Lock()
        self._runner = _LoopThread("gcs-stub")
        self._server: Any = None
        self._runner.call(self._start())

    async def _start(self) -> None:
        from websockets.asyncio.server import serve

        self._server = await serve(self._handle, "127.0.0.1", self.port, max_size=4 << 20)

    async def _handle(self, ws: Any) -> None:
        from drone_agent.protocol import Ack, FrameMeta, agent_text, unpack_binary

        with contextlib.suppress(Exception):
            async for raw in ws:
                now = time.time()
                if isinstance(raw, bytes):
                    header, _jpeg = unpack_binary(raw)
                    with self.lock:
                        if isinstance(header, FrameMeta):
                            self.received.frames.append((header.frame_id, header.capture_time, now, len(raw)))
                        else:
                            self.received.snapshots.add(header.sighting_id)
                    continue
                message = agent_text.validate_json(raw)
                with self.lock:
                    if message.type == "hello":
                        self.received.hellos += 1
                        continue
                    if message.type == "coverage":
                        continue
                    self.received.sightings[message.sighting_id] += 1
                await ws.send(Ack(sighting_ids=[message.sighting_id]).model_dump_json())

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def close(self) -> None:
        async def stop() -> None:
            self._server.close()
            await self._server.wait_closed()

        with contextlib.suppress(Exception):
            self._runner.call(stop(), 5.0)
        self._runner.close()


class Proxy:
    """TCP proxy to ``target_port`` with a throughput limit (bytes/s, agent→GCS) and a blackhole switch
    that swallows traffic both ways without closing anything."""

    def __init__(self, target_port: int, rate_bps: float | None = None) -> None:
        self.port = _free_port()
        self.target_port = target_port
        self.rate_bps = rate_bps
        self.blackhole = False
        self._runner = _LoopThread("link-proxy")
        self._server: Any = None
        self._runner.call(self._start())

    async def _start(self) -> None:
        self._server = await asyncio.start_server(self._accept, "127.0.0.1", self.port)

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.target_port)
        except OSError:
            writer.close()
            return
        await asyncio.gather(
            self._pipe(reader, up_writer, throttled=True), self._pipe(up_reader, writer, throttled=False)
        )

    async def _pipe(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, throttled: bool
    ) -> None:
        with contextlib.suppress(Exception):
            while data := await reader.read(16384 if throttled else 65536):
                if self.blackhole:
                    continue
                if throttled and self.rate_bps:
                    await asyncio.sleep(len(data) / self.rate_bps)
                writer.write(data)
                await writer.drain()
        with contextlib.suppress(Exception):
            writer.close()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def close(self) -> None:
        async def stop() -> None:
            self._server.close()

        with contextlib.suppress(Exception):
            self._runner.call(stop(), 5.0)
        self._runner.close()


def agent_rss_mb(pid: int) -> float:
    from drone_agent.link.uplink import rss_mb

    return rss_mb(pid)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--rates-kbps", default="4000,1000,250", help="link throughputs to test, kB/s, comma-separated"
    )
    parser.add_argument("--stage-s", type=float, default=8.0, help="seconds at each throughput")
    parser.add_argument("--outage-s", type=float, default=30.0, help="length of the link outage")
    parser.add_argument("--frame-hz", type=float, default=10.0, help="frames the agent produces per second")


def run(args: argparse.Namespace) -> int:
    result = measure(
        [float(r) * 1000 for r in args.rates_kbps.split(",")], args.stage_s, args.outage_s, args.frame_hz
    )
    print(json.dumps(result, indent=1))
    if result["sightings_recorded"] == 0:
        log.error("no sightings were recorded: the benchmark proved nothing about losing them")
        return 1
    return 0 if result["sightings_lost"] == 0 else 1


def _stage(received: Received, lock: threading.Lock, start: float, end: float) -> dict[str, Any]:
    with lock:
        frames = [f for f in received.frames if start <= f[1] < end]
    if not frames:
        return {"frames_delivered": 0}
    ids = [f[0] for f in frames]
    produced = max(ids) - min(ids) + 1
    latency = np.array([(f[2] - f[1]) * 1000 for f in frames])
    span = end - start
    return {
        "frames_produced_per_s": round(produced / span, 2),
        "frames_delivered_per_s": round(len(frames) / span, 2),
        "frames_delivered_ratio": round(len(frames) / produced, 3),
        "bytes_delivered_per_s": round(sum(f[3] for f in frames) / span),
        "latency_ms": {
            "p50": round(float(np.percentile(latency, 50)), 1),
            "p99": round(float(np.percentile(latency, 99)), 1),
        },
    }


def measure(rates_bps: list[float], stage_s: float, outage_s: float, frame_hz: float) -> dict[str, Any]:
    gcs = GcsStub()
    proxy = Proxy(gcs.port)
    work = Path(tempfile.mkdtemp(prefix="searchlight-bench-link-"))
    agent_log = (work / "agent.log").open("wb")  # closed when the benchmark ends
    agent = subprocess.Popen(
        [
            sys.executable, "-m", "drone_agent", "agent", "--sim", "--no-sim-autopilot",
            "--mavlink", f"udpout:127.0.0.1:{_free_port()}", "--gcs", proxy.url,
            "--data-dir", str(work), "--frame-hz", str(frame_hz),
        ],
        stdout=subprocess.DEVNULL, stderr=agent_log,
        # The synthetic camera, not the search mission: it shows a person every 2 s, so sightings
        # flow steadily whatever the detector makes of the simulated field; the link is measured.
        env={**os.environ, "SEARCHLIGHT_SIM_MISSION": "false"},
    )  # fmt: skip
    rss: list[float] = []
    try:
        deadline = time.monotonic() + 30.0
        while not gcs.received.frames and time.monotonic() < deadline:
            time.sleep(0.1)
        if not gcs.received.frames:
            raise RuntimeError("agent never streamed: " + (work / "agent.log").read_text()[-2000:])
        stages = {}
        for rate in [None, *rates_bps]:
            proxy.rate_bps = rate
            time.sleep(1.0)  # let queues settle to the new rate
            start = time.time()
            time.sleep(stage_s)
            rss.append(agent_rss_mb(agent.pid))
            stages["unlimited" if rate is None else f"{rate / 1000:g}kB/s"] = _stage(
                gcs.received, gcs.lock, start, time.time()
            )
        proxy.rate_bps = None
        proxy.blackhole = True
        outage_start = time.time()
        time.sleep(outage_s)
        rss.append(agent_rss_mb(agent.pid))
        proxy.blackhole = False
        spool = work / "spool"
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and (
            not spool.exists() or any(spool.glob("*.json")) or time.time() - outage_start < outage_s + 3
        ):
            time.sleep(0.2)
        drain_s = time.time() - outage_start - outage_s
        agent.terminate()
        agent.wait(15)
        stats = json.loads((work / "uplink-stats.json").read_text())
        with gcs.lock:
            delivered = set(gcs.received.sightings)
            duplicates = sum(n - 1 for n in gcs.received.sightings.values())
        unlimited = stages["unlimited"]
        return {
            "latency_ms": unlimited.get("latency_ms"),
            "frames_delivered_ratio": unlimited.get("frames_delivered_ratio"),
            "agent_rss_mb": round(max(rss), 1),
            "sightings_lost": stats["recorded"] - len(delivered),
            "sightings_recorded": stats["recorded"],
            "sightings_delivered": len(delivered),
            "sightings_received_twice": duplicates,
            "outage_s": outage_s,
            "backlog_drained_s": round(drain_s, 1),
            "stages": stages,
            "agent_counters": stats,
        }
    finally:
        if agent.poll() is None:
            agent.kill()
            agent.wait(5)
        agent_log.close()
        proxy.close()
        gcs.close()
        if os.environ.get("SEARCHLIGHT_KEEP_BENCH") is None:
            import shutil

            shutil.rmtree(work, ignore_errors=True)
