"""App fixtures for API tests: a real app on a real database file, started and stopped per test."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.settings import Settings

ADMIN_TOKEN = "harp_test-admin-token-0123456789abcdef"
"""The bootstrap admin token of every test app (HARP_BOOTSTRAP_TOKEN)."""


@pytest.fixture
def api_factory(tmp_path, database_url) -> Iterator[Any]:
    """``make(**settings)`` starts an app on a migrated database (each test runs on SQLite and PostgreSQL)."""
    clients: list[TestClient] = []

    def make(**overrides: Any) -> tuple[TestClient, Any]:
        options = {
            "data_dir": tmp_path / f"data{len(clients)}",
            "database_url": database_url,
            "demo_map": False,
            "bootstrap_token": ADMIN_TOKEN,
        }
        settings = Settings(**{**options, **overrides})
        client = TestClient(create_app(settings), headers={"Authorization": f"Bearer {ADMIN_TOKEN}"})
        client.__enter__()
        clients.append(client)
        return client, client.app.state.ctx

    yield make
    for client in clients:
        client.__exit__(None, None, None)


@pytest.fixture
def api(api_factory) -> tuple[TestClient, Any]:
    return api_factory()
