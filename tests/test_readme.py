"""The README describes the whole product: every `harp` command with each of its options, every REST path,
and the deployment files."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import pytest
import typer

from backend.cli import app as cli

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
COMMANDS = typer.main.get_command(cli).commands  # type: ignore[attr-defined]


def _section(command: str) -> str:
    """The README's text under the heading that names ``harp COMMAND``, to the next heading."""
    for match in re.finditer(r"^###[^\n]*$", README, re.M):
        if re.search(rf"`harp {re.escape(command)}(?![\w-])", match.group()):
            end = README.find("\n#", match.end())
            return README[match.start() : end if end != -1 else len(README)]
    return ""


def _readme_paths() -> set[str]:
    """Paths of the README's API table, ``{param}`` written as ``{}`` and ``a\\|b`` alternatives expanded."""
    paths = set()
    for token in re.findall(r"(?:GET|POST|PUT|PATCH|DELETE|WS) (/[^\s`?\[(]+)", README):
        parts = [p.split("\\|") for p in re.sub(r"\{[^}]*\}", "{}", token).split("/")]
        paths |= {"/".join(choice) for choice in itertools.product(*parts)}
    return paths


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_and_each_of_its_options_is_described(command):
    section = _section(command)
    assert section, f"the README has no section for `harp {command}`"
    options = [o for p in COMMANDS[command].params for o in p.opts if o.startswith("--") and o != "--help"]
    missing = [o for o in options if not re.search(rf"{re.escape(o)}\b", section)]
    assert not missing, f"the README's `harp {command}` section does not describe {missing}"


def test_every_api_path_is_in_the_readme(api):
    client, _ = api
    documented = _readme_paths()
    served = {
        re.sub(r"\{[^}]*\}", "{}", p.removeprefix("/api/v1")) for p in client.get("/openapi.json").json()["paths"]
    }
    assert served - documented == set(), "paths the README leaves out"
    assert {"/missions/{}/stream", "/viewer/events", "/viser"} <= documented  # WebSockets: not in OpenAPI


def test_the_deployment_files_are_described():
    for name in ("Dockerfile", "docker-compose.yml"):
        assert (ROOT / name).is_file() and f"`{name}`" in README
