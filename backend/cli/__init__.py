"""The ``harp`` command. Each sub-command lives in a module of its own and registers itself here."""

from __future__ import annotations

from backend.cli import demo_cmd as _demo_cmd  # noqa: F401  (registers `harp demo`)
from backend.cli import export_cmd as _export_cmd  # noqa: F401  (registers `harp export`, `harp survey`)
from backend.cli import link_relay_cmd as _link_relay_cmd  # noqa: F401  (registers `harp link-relay`)
from backend.cli import map_cmd as _map_cmd  # noqa: F401  (registers `harp map`, `harp demo-cloud`)
from backend.cli import plan_cmd as _plan_cmd  # noqa: F401  (registers `harp plan`, `harp compare`)
from backend.cli import serve_cmd as _serve_cmd  # noqa: F401  (registers `harp serve`)
from backend.cli import sim_vehicles_cmd as _sim_vehicles_cmd  # noqa: F401  (registers `harp sim-vehicles`)
from backend.cli.common import app

__all__ = ["app"]
