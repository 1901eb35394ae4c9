"""MAVSDK-Python 4.x, a client nobody here wrote, flies the simulated agent's link: discovery,
telemetry, parameters (refusals included) and arm/disarm. MAVSDK runs in its own process
(``mavsdk_check``) so a stuck call is killed from outside instead of hanging the suite."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO_ROOT, ProcessGroup, free_udp_port

pytest.importorskip("mavsdk")
pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]


def test_mavsdk_discovers_reads_sets_and_arms(processes: ProcessGroup, tmp_path: Path) -> None:
    port = free_udp_port()
    agent = processes.start(
        "agent", "agent", "--sim", "--no-sim-autopilot", "--mavlink", f"udpout:127.0.0.1:{port}",
        "--data-dir", str(tmp_path / "agent"),
    )  # fmt: skip
    done = subprocess.run(
        [sys.executable, "-m", "tests.integration.link.mavsdk_check", f"udpin://0.0.0.0:{port}"],
        capture_output=True, text=True, timeout=90, cwd=REPO_ROOT,
    )  # fmt: skip
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    assert lines, f"MAVSDK check printed nothing:\n{done.stderr[-3000:]}\nagent:\n{agent.log()[-2000:]}"
    r = json.loads(lines[-1])
    context = f"{json.dumps(r, indent=1)}\nagent:\n{agent.log()[-2000:]}"

    assert r["discovered"], context
    assert r["attitude_updates"] > 20, context
    assert r["distance_m"] is not None and 0.0 <= r["distance_m"] <= 4.1, context
    lat, lon, _rel_alt = r["position"]
    assert abs(lat - 47.3977) < 1e-3 and abs(lon - 8.5456) < 1e-3, context

    assert r["get_float"]["ok"] and r["set_float"]["ok"], context
    assert r["get_after_set"]["value"] == pytest.approx(0.15), context
    assert r["get_int"] == {"ok": True, "value": 80}, context  # bytewise int32, read as MAVSDK reads it
    assert r["set_int"]["ok"] and r["get_int_after_set"]["value"] == 70, context
    for refused in ("set_nan", "set_inf", "set_out_of_range"):
        assert not r[refused]["ok"] and "VALUE_OUT_OF_RANGE" in r[refused]["error"], context
    assert r["get_after_refusals"]["value"] == pytest.approx(0.15), context
    assert {"RLL_RATE_P", "UPL_JPEG_Q", "LOOP_RATE", "SR_ATT_HZ"} <= set(r["all_params"]), context

    assert r["armed_initially"] is False, context
    assert r["arm"]["ok"] and r["armed_after_arm"] is True, context
    assert r["disarm"]["ok"] and r["armed_after_disarm"] is False, context
