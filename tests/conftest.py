"""Shared fixtures: the real LiDAR samples in ../shared (skipped with a reason where absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_LIDAR = ROOT.parent / "shared" / "data" / "lidar"


@pytest.fixture(scope="session")
def shared_lidar() -> Path:
    if not SHARED_LIDAR.is_dir():
        pytest.skip(f"real LiDAR samples not found at {SHARED_LIDAR} (a clone on its own has no ../shared)")
    return SHARED_LIDAR


pytest_plugins = ["tests.api_fixtures"]
