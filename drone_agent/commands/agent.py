"""``searchlight agent``: the software on the drone."""

from __future__ import annotations

import argparse
from pathlib import Path


def configure(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Run the drone agent: attitude filter and PID control loop, MAVLink telemetry to the ground "
        "station, and the frame/detection stream. On a laptop use --sim for the built-in quadcopter "
        "simulator. Settings come from flags, SEARCHLIGHT_* variables or the [agent] table of --config."
    )
    parser.add_argument("--sim", action="store_const", const=True, help="fly the built-in simulator")
    parser.add_argument(
        "--mavlink", help="pymavlink connection: udpout:HOST:PORT (default 127.0.0.1:14550) or udpin:"
    )
    parser.add_argument("--system-id", type=int, help="MAVLink system id (default 1)")
    parser.add_argument(
        "--gcs", help="ground station URL for frames and detections, e.g. http://127.0.0.1:8000"
    )
    parser.add_argument("--seed", type=int, help="simulator seed")
    parser.add_argument("--config", type=Path, help="TOML file with an [agent] table")


def run(args: argparse.Namespace) -> int:
    from drone_agent.agent import run_agent
    from drone_agent.config import AgentSettings

    flags = {k: getattr(args, k) for k in ("sim", "mavlink", "system_id", "gcs", "seed")}
    return run_agent(AgentSettings.load(args.config, flags))
