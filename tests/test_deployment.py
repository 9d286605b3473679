"""docker-compose.yml and Dockerfile, checked without a Docker engine: what they name must exist."""

from __future__ import annotations

import re
from pathlib import Path

import typer
import yaml

from backend.cli import app

ROOT = Path(__file__).resolve().parents[1]


def test_compose_builds_from_this_repository():
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    harp = compose["services"]["harp"]
    context = ROOT / harp["build"]["context"]
    dockerfile = context / harp["build"]["dockerfile"]
    assert dockerfile.is_file()
    for volume in harp["volumes"]:
        name = volume.split(":")[0]
        assert name in compose["volumes"]
    text = dockerfile.read_text()
    for source in re.findall(r"^COPY (\S+)", text, flags=re.M):
        assert (context / source).exists(), source
    assert "libusb-1.0-0" in text  # open3d cannot import without it
    registered = set(typer.main.get_command(app).commands)  # type: ignore[attr-defined]
    used = set(re.findall(r"harp ([a-z-]+)", text))
    assert used and used <= registered
