"""``searchlight agent``: the software on the drone."""

from __future__ import annotations

import argparse
from pathlib import Path

FLAGS = (
    "sim", "mavlink", "system_id", "gcs", "seed", "data_dir", "params_file", "signing_key_file", "tlog",
    "sim_autopilot", "frame_hz", "sim_mission", "mission_altitude_m", "mission_speed_mps", "detector",
    "camera_fps",
)  # fmt: skip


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
    parser.add_argument(
        "--data-dir", type=Path, help="parameters and the sighting spool live here (default data/agent)"
    )
    parser.add_argument("--params-file", type=Path, help="parameter file (default DATA_DIR/params.json)")
    parser.add_argument(
        "--signing-key-file",
        type=Path,
        help="MAVLink 2 signing key: 32 raw bytes or 64 hex characters; unsigned PARAM_SET and commands "
        "are then refused (make one: python -c 'import secrets; print(secrets.token_hex(32))' > key)",
    )
    parser.add_argument("--tlog", type=Path, help="record the MAVLink link to this .tlog")
    parser.add_argument(
        "--sim-autopilot",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="in the simulator, arm and fly a demo pattern on its own (default on; off waits for commands)",
    )
    parser.add_argument("--frame-hz", type=float, help="frames streamed to the GCS per second (default 5)")
    parser.add_argument(
        "--sim-mission",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="in the simulator, fly a search over a field with people: camera, detector, sightings with "
        "positions and searched area to the GCS (default on; off: the synthetic camera)",
    )
    parser.add_argument(
        "--mission-altitude", dest="mission_altitude_m", type=float, help="search height, m (default 20)"
    )
    parser.add_argument(
        "--mission-speed", dest="mission_speed_mps", type=float, help="search speed, m/s (default 3)"
    )
    parser.add_argument("--detector", help="person detector by name (default: the best registered)")
    parser.add_argument("--camera-fps", type=float, help="simulated camera frames per second (default 4)")
    parser.add_argument("--config", type=Path, help="TOML file with an [agent] table")


def run(args: argparse.Namespace) -> int:
    from drone_agent.agent import run_agent
    from drone_agent.config import AgentSettings

    flags = {k: getattr(args, k) for k in FLAGS}
    return run_agent(AgentSettings.load(args.config, flags))
