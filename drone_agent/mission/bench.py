"""`searchlight bench mission --json`: fly one simulated search and score its sightings.

Prints one JSON object on stdout (recall of the placed people, false sightings, sightings per found
person, geolocation error, coverage, alert delay); logs go to stderr.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--detector", default=None, help="detector name (default: the best registered)")
    parser.add_argument(
        "--threshold", type=float, default=None, help="detector score (default: its operating point)"
    )
    parser.add_argument(
        "--tile", type=int, default=None, help="tile side in px, 0: no tiling (default: its operating point)"
    )
    parser.add_argument("--altitude", type=float, default=20.0, help="flight height above ground, m")
    parser.add_argument("--speed", type=float, default=3.0, help="cruise speed, m/s")
    parser.add_argument("--people", type=int, default=6, help="people placed in the search area")
    parser.add_argument("--area", type=float, nargs=2, default=(60.0, 40.0), metavar=("NORTH_M", "EAST_M"))
    parser.add_argument(
        "--detect-every", type=float, default=0.25, help="seconds between frames (the agent's 4 fps)"
    )
    parser.add_argument(
        "--lane-overlap", type=float, default=0.3, help="share of the footprint neighbouring lanes both see"
    )
    parser.add_argument("--min-observations", type=int, default=2)
    parser.add_argument("--high-score", type=float, default=0.9)
    parser.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(message)s")
    from drone_agent.geo.cluster import ClusterConfig
    from drone_agent.mission.detection import create_detector, default_detector
    from drone_agent.mission.planner import SearchArea
    from drone_agent.mission.run import MissionConfig, run_mission, score, world_for
    from drone_agent.sim.world import make_world
    from drone_agent.vision.detectors import operating_point

    n, e = args.area
    cfg = MissionConfig(
        area=SearchArea(-n / 2, n / 2, -e / 2, e / 2),
        altitude_m=args.altitude,
        speed_mps=args.speed,
        detect_every_s=args.detect_every,
        lane_overlap=args.lane_overlap,
        cluster=ClusterConfig(min_observations=args.min_observations, high_score=args.high_score),
        seed=args.seed,
    )
    world = make_world(world_for(cfg, args.people, args.seed))
    det, choice = create_detector(
        default_detector(args.detector, args.threshold, args.tile), args.detector is not None
    )
    result = run_mission(world, det, cfg)
    out = score(world, result, cfg)
    out["detector"] = det.name
    s = choice.settings()
    built_in = (operating_point(choice.name) or {}).get("proposals")  # a mode the model brings
    out["detector_settings"] = {
        "threshold": s.threshold,
        "tiles": s.tiles,
        "scale": s.scale,
        "proposals": built_in,
    }
    print(json.dumps(out))
    return 0
