"""A bad setting is one clear line on stderr and a non-zero exit, never a traceback."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import free_port, free_udp_port

pytestmark = pytest.mark.e2e


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "drone_agent", *args], capture_output=True, text=True, timeout=60, cwd=cwd
    )


def _assert_one_clear_line(result: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("searchlight: error:")]
    assert len(errors) == 1, result.stderr
    for needle in needles:
        assert needle in errors[0]


def test_port_in_use(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        mavlink = f"udpin:127.0.0.1:{free_udp_port()}"
        data = str(tmp_path)
        result = _run("gcs", "--port", str(port), "--data-dir", data, "--mavlink", mavlink, cwd=tmp_path)
    _assert_one_clear_line(result, f"127.0.0.1:{port}", "in use")


def test_mavlink_port_in_use(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        mavlink = f"udpin:127.0.0.1:{port}"
        http = str(free_port())
        result = _run("gcs", "--port", http, "--data-dir", str(tmp_path), "--mavlink", mavlink, cwd=tmp_path)
    _assert_one_clear_line(result, "MAVLink", str(port))


def test_unreadable_config(tmp_path: Path) -> None:
    result = _run("gcs", "--config", str(tmp_path / "missing.toml"), cwd=tmp_path)
    _assert_one_clear_line(result, "missing.toml")


def test_config_that_is_not_toml(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("port = = 8000\n")
    result = _run("gcs", "--config", str(bad), cwd=tmp_path)
    _assert_one_clear_line(result, "bad.toml", "TOML")


def test_config_value_out_of_range(tmp_path: Path) -> None:
    cfg = tmp_path / "gcs.toml"
    cfg.write_text("[gcs]\nport = 70000\n")
    result = _run("gcs", "--config", str(cfg), cwd=tmp_path)
    _assert_one_clear_line(result, "port")


@pytest.mark.parametrize(
    ("url", "needle"),
    [
        ("not a url", "bad database URL"),
        ("nosuchdb://x/y", "bad database URL"),
        ("postgresql://nobody@127.0.0.1:1/none", "cannot connect to database"),
    ],
)
def test_bad_database_url(tmp_path: Path, url: str, needle: str) -> None:
    result = _run("gcs", "--db", url, "--mavlink", f"udpin:127.0.0.1:{free_udp_port()}", cwd=tmp_path)
    _assert_one_clear_line(result, needle)


def test_agent_rejects_unknown_mavlink_transport(tmp_path: Path) -> None:
    result = _run("agent", "--sim", "--mavlink", "carrier-pigeon:1", cwd=tmp_path)
    _assert_one_clear_line(result, "mavlink")


def test_every_command_explains_itself(tmp_path: Path) -> None:
    for command in ("demo", "agent", "gcs", "bench"):
        result = _run(command, "--help", cwd=tmp_path)
        assert result.returncode == 0, result.stderr
        assert "usage: searchlight" in result.stdout
