"""`searchlight bench agent --json`: the whole agent in the simulator, measured from outside.

Starts a ground station and ``searchlight agent --sim`` (its search mission, the default detector,
the uplink to that station and MAVLink to it) for ``--seconds``, and reports:

- ``loop``: the flight loop's rate and tick-start period p50/p99/max (ms) and overruns over the
  whole run, from the flight process's own statistics (the agent's ``agent-stats.json``), and the worst of
  the once-a-second health it sent over MAVLink (``LOOP_HZ``/``LOOP_MAXMS``);
- ``rss_mb``: each process's peak and steady resident memory (steady: the median of the second
  half), and ``total_peak`` (the sum over the agent's processes sampled together). The simulated
  camera renders in a process of its own (``sim_camera``), standing in for the Pi's camera: it is
  reported, and counted in ``total_peak_with_simulator``, not in ``total_peak``;
- ``pss_mb.total_peak``: the same processes' proportional set size: a page two of them share (the
  Python runtime, numpy, OpenCV's libraries) counts half in each, so this is what they take of the
  machine's memory together, where the RSS sum counts shared pages once per process;
- ``cpu_pct``: each process's CPU over the run (100 = one core);
- ``detector_fps``: detected frames per second over the run's last 20 s, as the camera stage
  measured them (the rate the search speed follows);
- ``uplink_latency_ms``: capture → a browser's WebSocket at the station (p50/p99);
- ``machine``: a probe that only sleeps 1 ms at a time, at the loop's priority, in the same run:
  its worst oversleep is what the machine itself (scheduler, hypervisor) costs any loop here.

``--load N`` adds N busy processes for the run. Logs go to stderr; one JSON object to stdout.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from searchlight.netutil import free_port

log = logging.getLogger(__name__)

SAMPLE_S = 0.5
SIMULATOR = "sim_camera"
"""The simulated camera's process: the simulator's, not the drone's (a Pi has a camera instead),
so it is reported on its own and left out of ``total_peak``."""
START_TIMEOUT_S = 90.0


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=60.0, help="how long the agent runs (s)")
    parser.add_argument("--load", type=int, default=0, help="busy processes beside it (CPU hogs)")
    parser.add_argument("--detector", default=None, help="detector name (default: the agent's)")
    parser.add_argument("--keep", type=Path, default=None, help="keep the run's data and logs in this folder")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(message)s")
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=True)
        figures = measure(args.keep, args.seconds, args.load, args.detector)
    else:
        with tempfile.TemporaryDirectory(prefix="bench-agent-") as work:
            figures = measure(Path(work), args.seconds, args.load, args.detector)
    print(json.dumps(figures))
    return 0


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "searchlight", *args]


def _wait_http(url: str, proc: subprocess.Popen[bytes], timeout_s: float = START_TIMEOUT_S) -> None:
    import httpx

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the station exited with {proc.returncode}")
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(url, timeout=2.0).status_code == 200:
                return
        time.sleep(0.3)
    raise RuntimeError(f"the station did not answer {url} within {timeout_s:.0f} s")


@contextlib.contextmanager
def _process(cmd: list[str], log_path: Path) -> Iterator[subprocess.Popen[bytes]]:
    with log_path.open("wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            yield proc
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(30)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait(10)


@contextlib.contextmanager
def _busy(n: int) -> Iterator[None]:
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


def probe(seconds: float) -> None:
    """Sleep 1 ms at a time for ``seconds`` at the flight loop's priority; print the worst
    oversleep (ms) as JSON. What the machine (scheduler, hypervisor) costs any loop here."""
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    end = time.monotonic() + seconds
    worst, n = 0.0, 0
    while time.monotonic() < end:
        t = time.monotonic()
        time.sleep(0.001)
        worst = max(worst, time.monotonic() - t - 0.001)
        n += 1
    print(json.dumps({"oversleep_max_ms": round(worst * 1e3, 2), "sleeps": n}))


class _Probe(threading.Thread):
    """:func:`probe` in a process of its own, beside the agent."""

    def __init__(self, seconds: float) -> None:
        super().__init__(name="machine-probe", daemon=True)
        code = f"from searchlight.bench.agent import probe; probe({seconds!r})"
        self.proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
        self.result: dict[str, Any] = {}

    def run(self) -> None:
        out, _ = self.proc.communicate()
        with contextlib.suppress(ValueError):
            self.result = json.loads(out)


class _Latency(threading.Thread):
    """A browser's view: the station's live socket, capture → arrival of each frame (ms)."""

    def __init__(self, url: str) -> None:
        super().__init__(name="latency", daemon=True)
        self.url = url
        self.samples_ms: list[float] = []
        self.stop = threading.Event()

    def run(self) -> None:
        from websockets.sync.client import connect

        from searchlight import protocol

        while not self.stop.is_set():
            try:
                with connect(self.url, open_timeout=10, max_size=None) as ws:
                    while not self.stop.is_set():
                        with contextlib.suppress(TimeoutError):
                            raw = ws.recv(timeout=1.0)
                            if isinstance(raw, bytes):
                                header = protocol.unpack_binary(raw)[0]
                                if isinstance(header, protocol.FrameMeta):
                                    self.samples_ms.append((time.time() - header.capture_time) * 1e3)
            except Exception:  # the station not up yet, or going: try again
                self.stop.wait(1.0)


ROLES = {"sl-flight": "flight", "sl-vision": "vision", "sl-simcam": SIMULATOR}


def _tree(pid: int) -> dict[int, tuple[str, Any]]:
    """The agent's processes by pid, with their role: agent, flight, vision, or their name."""
    import psutil  # type: ignore[import-untyped]

    out: dict[int, tuple[str, Any]] = {}
    root = psutil.Process(pid)
    for p in [root, *root.children(recursive=True)]:
        with contextlib.suppress(psutil.Error):
            name = p.name()  # the agent names its processes (drone_agent.process_roles)
            role = "agent" if p.pid == pid else ROLES.get(name)
            out[p.pid] = (role or name, p)
    return out


def _percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    import numpy as np

    return round(float(np.percentile(values, q)), 2)


def measure(work: Path, seconds: float, load: int, detector: str | None) -> dict[str, Any]:
    import psutil

    port, mav_port = free_port(), free_port(socket.SOCK_DGRAM)
    url = f"http://127.0.0.1:{port}"
    gcs_cmd = _cli(
        "gcs", "--port", str(port), "--data-dir", str(work / "gcs"),
        "--mavlink", f"udpin:127.0.0.1:{mav_port}",
    )  # fmt: skip
    agent_cmd = _cli(
        "agent", "--sim", "--data-dir", str(work / "agent"), "--gcs", url,
        "--mavlink", f"udpout:127.0.0.1:{mav_port}",
    )  # fmt: skip
    if detector:
        agent_cmd += ["--detector", detector]
    rss: dict[str, list[float]] = {}
    totals: list[float] = []
    totals_sim: list[float] = []
    pss_totals: list[float] = []
    cpu: dict[int, float] = {}
    with _process(gcs_cmd, work / "gcs.log") as gcs:
        _wait_http(f"{url}/api/drones", gcs)
        latency = _Latency(url.replace("http", "ws") + "/ws/live")
        latency.start()
        with _busy(load), _process(agent_cmd, work / "agent.log") as agent:
            probe = _Probe(seconds)
            probe.start()
            log.info("bench agent: %s s, %d busy processes, agent pid %d", seconds, load, agent.pid)
            procs: dict[int, tuple[str, Any]] = {}
            by_pid: dict[int, list[float]] = {}
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                if agent.poll() is not None:
                    raise RuntimeError(f"the agent exited with {agent.returncode}: see {work / 'agent.log'}")
                with contextlib.suppress(psutil.Error):
                    procs |= _tree(agent.pid)  # a process names itself once it runs: the last name wins
                total = sim = pss = 0.0
                for pid, (r, p) in procs.items():
                    with contextlib.suppress(psutil.Error):
                        mem = p.memory_full_info()
                        mb = mem.rss / 2**20
                        by_pid.setdefault(pid, []).append(mb)
                        if r == SIMULATOR:
                            sim += mb
                        else:
                            total += mb
                            pss += getattr(mem, "pss", mem.rss) / 2**20
                        cpu[pid] = sum(p.cpu_times()[:2])
                totals.append(total)
                totals_sim.append(total + sim)
                pss_totals.append(pss)
                time.sleep(SAMPLE_S)
            now = time.time()
            role = {pid: r for pid, (r, _) in procs.items()}
            for pid, values in by_pid.items():
                rss[role[pid]] = values
            cpu_pct: dict[str, float] = {}
            for pid, (r, p) in procs.items():
                with contextlib.suppress(psutil.Error):
                    cpu_pct[r] = round(100 * cpu.get(pid, 0.0) / max(1e-9, now - p.create_time()), 1)
            health = _health(url)
        latency.stop.set()
        probe.join(10)
    stats = json.loads((work / "agent" / "agent-stats.json").read_text())
    flight = stats["loop"]
    text = (work / "agent.log").read_text(errors="replace")
    return {
        "seconds": seconds,
        "load": load,
        "loop": {
            "rate_hz": round(flight["rate_hz"], 2),
            "period_p50_ms": round(flight["period_p50_ms"], 3),
            "period_p99_ms": round(flight["period_p99_ms"], 3),
            "period_max_ms": round(flight["period_max_ms"], 2),
            "overruns": flight["overruns"],
            "realtime": "real-time" in text,
            "health_seen": health,
        },
        "rss_mb": {
            **{
                role: {"peak": round(max(v), 1), "steady": round(_steady(v), 1)}
                for role, v in sorted(rss.items())
            },
            "total_peak": round(max(totals, default=0.0), 1),
            "total_peak_with_simulator": round(max(totals_sim, default=0.0), 1),
            "vision_steady": round(_steady(rss.get("vision", [0.0])), 1),
        },
        "pss_mb": {"total_peak": round(max(pss_totals, default=0.0), 1)},
        "cpu_pct": cpu_pct,
        "detector_fps": None if stats["detector_fps"] is None else round(stats["detector_fps"], 2),
        "uplink_latency_ms": {
            "p50": _percentile(latency.samples_ms, 50),
            "p99": _percentile(latency.samples_ms, 99),
            "frames": len(latency.samples_ms),
        },
        "machine": probe.result,
    }


def _steady(values: list[float]) -> float:
    """The median of the second half: the process after its start-up."""
    half = sorted(values[len(values) // 2 :]) or [0.0]
    return half[len(half) // 2]


def _health(url: str) -> dict[str, Any] | None:
    """What the station shows of the loop's health (its drone state), if it has it."""
    import httpx

    with contextlib.suppress(httpx.HTTPError, ValueError, KeyError, IndexError):
        drones = httpx.get(f"{url}/api/drones", timeout=5.0).json()
        items = drones["items"] if isinstance(drones, dict) else drones
        return items[0].get("loop") if items else None
    return None
