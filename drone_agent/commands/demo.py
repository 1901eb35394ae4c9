"""``searchlight demo``: the ground station and one simulated drone on this machine.

The ground station runs in this process; the simulated agent runs as a child process that dies with
it. Ctrl-C (or SIGTERM) stops both; nothing is left running.
"""

from __future__ import annotations

import argparse
import logging
import sys

from drone_agent.errors import StartupError

log = logging.getLogger(__name__)


def configure(parser: argparse.ArgumentParser) -> None:
    from backend.cli import add_server_flags

    parser.description = (
        "Start the ground station on http://127.0.0.1:8000 (--port to change it; SQLite under ./data) and "
        "one simulated drone that flies and streams to it. Open the printed URL; Ctrl-C stops everything."
    )
    add_server_flags(parser)
    parser.add_argument(
        "--mavlink-port", type=int, default=14550, help="UDP port for MAVLink (default 14550)"
    )
    parser.add_argument("--seed", type=int, default=1, help="simulator seed")


def run(args: argparse.Namespace) -> int:
    from backend.cli import serve, settings_from_args
    from drone_agent.procutil import spawn_child, stop_child

    args.mavlink = f"udpin:127.0.0.1:{args.mavlink_port}"
    settings = settings_from_args(args)
    # Fail before anything starts: database, MAVLink port, HTTP port.
    child = None
    url = f"http://{settings.host}:{settings.port}/"

    def start_agent() -> None:
        nonlocal child
        child = spawn_child(
            [
                sys.executable, "-m", "drone_agent", "agent", "--sim",
                "--seed", str(args.seed),
                "--mavlink", f"udpout:127.0.0.1:{args.mavlink_port}",
                "--gcs", url.rstrip("/"),
            ]
        )  # fmt: skip
        print(f"Searchlight demo: open {url}  (Ctrl-C stops the ground station and the drone)", flush=True)

    try:
        return serve(settings, on_ready=start_agent)
    except StartupError:
        raise
    finally:
        if child is not None:
            code = stop_child(child)
            log.info("simulated agent stopped (exit %s)", code)
