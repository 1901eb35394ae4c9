"""docker-compose.yml is checked here (no Docker engine runs in CI): every command it gives the
`searchlight` image must parse with the real CLI, and the Dockerfile must copy paths that exist."""

from __future__ import annotations

import re

import pytest
import yaml

from drone_agent.cli import build_parser
from tests.conftest import REPO_ROOT

COMPOSE = yaml.safe_load((REPO_ROOT / "docker-compose.yml").read_text())
BUILT = {name: svc for name, svc in COMPOSE["services"].items() if "build" in svc}


def test_compose_has_the_ground_station_an_agent_and_postgres() -> None:
    services = COMPOSE["services"]
    assert "postgres" in services
    assert any(svc["command"][0] == "gcs" for svc in BUILT.values())
    assert any(svc["command"][0] == "agent" for svc in BUILT.values())


@pytest.mark.parametrize("name", sorted(BUILT))
def test_each_command_parses_with_the_real_cli(name: str) -> None:
    argv = [str(a) for a in BUILT[name]["command"]]
    parser = build_parser(argv)
    parser.parse_args(argv)  # raises SystemExit on an unknown flag


def test_gcs_database_url_points_at_the_postgres_service() -> None:
    gcs = next(svc for svc in BUILT.values() if svc["command"][0] == "gcs")
    url = gcs["environment"]["SEARCHLIGHT_DATABASE_URL"]
    assert url.startswith("postgresql+psycopg://") and "@postgres:" in url


def test_dockerfile_copies_what_exists() -> None:
    dockerfile = (REPO_ROOT / "Dockerfile").read_text()
    for source in re.findall(r"^COPY (.+) \S+$", dockerfile, flags=re.MULTILINE):
        for path in source.split():
            assert (REPO_ROOT / path).exists(), path
