"""The README's configuration reference names every setting the programs accept."""

from __future__ import annotations

import pytest

from backend.settings import GcsSettings
from drone_agent.config import AgentSettings
from tests.conftest import REPO_ROOT

README = (REPO_ROOT / "README.md").read_text()


@pytest.mark.parametrize("name", sorted(set(GcsSettings.model_fields) | set(AgentSettings.model_fields)))
def test_every_setting_is_documented(name: str) -> None:
    assert f"| `{name}` | `SEARCHLIGHT_{name.upper()}` |" in README


def test_readme_shows_the_two_commands() -> None:
    assert "make demo" in README and "make test" in README
