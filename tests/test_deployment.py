"""docker-compose.yml and Dockerfile, checked without a Docker engine: what they name must exist and agree."""

from __future__ import annotations

import re
from pathlib import Path

import typer
import yaml
from sqlalchemy.engine import make_url

from backend.cli import app
from backend.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
DOCKERFILE = (ROOT / "Dockerfile").read_text()


def test_app_service_builds_from_this_repository():
    harp = COMPOSE["services"]["harp"]
    context = ROOT / harp["build"]["context"]
    assert (context / harp["build"]["dockerfile"]).is_file()
    for source in re.findall(r"^COPY (\S+)", DOCKERFILE, flags=re.M):
        assert (context / source).exists(), source
    assert "libusb-1.0-0" in DOCKERFILE  # open3d cannot import without it
    registered = set(typer.main.get_command(app).commands)  # type: ignore[attr-defined]
    commands = set(re.findall(r'"harp", "([a-z-]+)"', DOCKERFILE)) | set(re.findall(r"harp ([a-z-]+)", DOCKERFILE))
    assert "serve" in commands and commands <= registered


def test_environment_is_what_the_settings_read():
    harp = COMPOSE["services"]["harp"]
    env = harp["environment"]
    known = {f"HARP_{name.upper()}" for name in Settings.model_fields}
    assert set(env) <= known, set(env) - known
    settings = Settings(**{k.removeprefix("HARP_").lower(): v for k, v in env.items()})
    url = make_url(settings.resolved_database_url)
    db = COMPOSE["services"][url.host]  # the database URL names the compose service
    assert url.username == db["environment"]["POSTGRES_USER"] and url.database == db["environment"]["POSTGRES_DB"]
    assert url.password == db["environment"]["POSTGRES_PASSWORD"]
    assert harp["depends_on"][url.host]["condition"] == "service_healthy"
    assert settings.host == "0.0.0.0"  # reachable from outside the container
    assert settings.workers > 1 and url.get_backend_name() == "postgresql"  # several workers share PostgreSQL


def test_ports_volumes_and_health_checks_agree():
    harp = COMPOSE["services"]["harp"]
    settings = Settings(**{k.removeprefix("HARP_").lower(): v for k, v in harp["environment"].items()})
    published = [p.split(":") for p in harp["ports"]]
    assert [int(container) for _, container in published] == [settings.port]
    mounts = {v.split(":")[1]: v.split(":")[0] for v in harp["volumes"]}
    assert str(settings.data_dir) in mounts and mounts[str(settings.data_dir)] in COMPOSE["volumes"]
    for volume in COMPOSE["services"]["db"]["volumes"]:
        assert volume.split(":")[0] in COMPOSE["volumes"]
    assert f"127.0.0.1:{settings.port}/api/v1/health" in " ".join(harp["healthcheck"]["test"])
    assert "/api/v1/health" in DOCKERFILE and "pg_isready" in " ".join(COMPOSE["services"]["db"]["healthcheck"]["test"])
