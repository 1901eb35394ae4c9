"""``searchlight gcs``: the ground station (web app, MAVLink listener, database)."""

from __future__ import annotations

import argparse
import gc
import getpass
import logging
import sys
from collections.abc import Callable
from pathlib import Path

from backend.settings import GcsSettings
from drone_agent.errors import StartupError
from drone_agent.netutil import bind_tcp

log = logging.getLogger(__name__)


def add_server_flags(parser: argparse.ArgumentParser) -> None:
    """Flags shared by ``gcs`` and ``demo``; unset flags leave the environment and file in charge."""
    parser.add_argument("--host", help="address to serve the web app on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="HTTP port (default 8000)")
    parser.add_argument("--db", dest="database_url", help="database URL (default: SQLite under --data-dir)")
    parser.add_argument(
        "--data-dir", type=Path, help="folder for the database and flight logs (default ./data)"
    )
    parser.add_argument("--config", type=Path, help="TOML file with a [gcs] table")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Run the ground station: the browser app on http://HOST:PORT, MAVLink from the drones on UDP, "
        "and the database of drones and sightings. Settings come from flags, SEARCHLIGHT_* variables "
        "or the [gcs] table of --config, in that priority."
    )
    add_server_flags(parser)
    parser.add_argument("--mavlink", help="where MAVLink arrives (default udpin:0.0.0.0:14550)")
    # Optional: plain `searchlight gcs` serves; `searchlight gcs user add NAME` manages accounts.
    sub = parser.add_subparsers(dest="gcs_command", metavar="{user}")
    user = sub.add_parser("user", help="operator accounts")
    user_sub = user.add_subparsers(dest="user_command", metavar="{add}", required=True)
    add = user_sub.add_parser(
        "add",
        help="add an operator (password from stdin when it is not a terminal)",
        description="Add an operator account. The password is read from stdin when it is not a terminal, "
        "otherwise prompted for twice.",
    )
    add.add_argument("name", help="login name")
    add.add_argument("--role", required=True, choices=["viewer", "operator", "engineer"])
    add.add_argument("--db", dest="database_url", help="database URL (default: SQLite under --data-dir)")
    add.add_argument("--data-dir", type=Path, help="folder of the default SQLite database")


def settings_from_args(args: argparse.Namespace) -> GcsSettings:
    flags = {k: getattr(args, k, None) for k in ("host", "port", "database_url", "data_dir", "mavlink")}
    return GcsSettings.load(args.config, flags)


def serve(settings: GcsSettings, on_ready: Callable[[], None] | None = None) -> int:
    """Open everything that can fail, then serve until SIGINT/SIGTERM.

    ``on_ready`` runs once every port is bound and the database migrated, before serving starts.
    """
    import uvicorn

    from backend.app import create_app
    from backend.station import GroundStation

    # REST handlers run in threads beside an event loop busy with many WebSockets: each database
    # round trip gives up the GIL, and getting it back waited up to the 5 ms default interval.
    sys.setswitchinterval(0.001)
    station = GroundStation(settings)
    station.open()
    sock = bind_tcp(settings.host, settings.port)
    app = create_app(station)
    # What startup built lives as long as the process: frozen out of the collector's sight, a full
    # collection under load paused everything for ~15 ms instead of ~140 ms.
    gc.collect()
    gc.freeze()
    # No per-message deflate: it compressed every message once per browser (the same message
    # again for each), JPEG frames included, which do not compress; it took half the event loop's
    # time under load.
    config = uvicorn.Config(
        app, log_level="info", lifespan="on", ws_ping_interval=10, ws_ping_timeout=10,
        ws_per_message_deflate=False,
    )  # fmt: skip
    server = uvicorn.Server(config)
    log.info("ground station on http://%s:%d", settings.host, settings.port)
    if on_ready is not None:
        on_ready()
    server.run(sockets=[sock])
    return 0


def _read_password() -> str:
    if not sys.stdin.isatty():
        return sys.stdin.readline().rstrip("\r\n")
    first = getpass.getpass("password: ")
    if getpass.getpass("again: ") != first:
        raise StartupError("the passwords differ")
    return first


def add_user(args: argparse.Namespace) -> int:
    from backend import db
    from backend.auth import service
    from backend.errors import ApiError

    settings = settings_from_args(args)
    engine = db.make_engine(settings.resolved_database_url())
    try:
        db.migrate(engine)
        password = _read_password()
        with db.transaction(db.make_sessionmaker(engine)) as session:
            service.add_operator(session, args.name, password, args.role)
    except ApiError as e:
        raise StartupError(e.message) from e
    finally:
        engine.dispose()
    print(f"operator {args.name!r} added with role {args.role}")
    return 0


def run(args: argparse.Namespace) -> int:
    if getattr(args, "gcs_command", None) == "user":
        return add_user(args)
    return serve(settings_from_args(args))
