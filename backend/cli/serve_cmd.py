"""``harp serve``: the API, the operator page and the 3-D view on one port."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from backend.cli.common import app, fail


@app.command("serve")
def serve_command(
    host: Annotated[str | None, typer.Option(help="Address to bind (default HARP_HOST or 127.0.0.1).")] = None,
    port: Annotated[int | None, typer.Option(help="Port (default HARP_PORT or 8000).")] = None,
    data_dir: Annotated[Path | None, typer.Option(help="Data folder (default HARP_DATA_DIR or ./data).")] = None,
) -> None:
    """Run the mission-control server: REST API under /api/v1, SQLite under the data folder by default, the
    simulated fleet, and a demo map on first start."""
    import uvicorn
    from pydantic import ValidationError

    from backend.app import create_app
    from backend.settings import Settings

    overrides = {k: v for k, v in {"host": host, "port": port, "data_dir": data_dir}.items() if v is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        fail("; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()))
    typer.echo(
        f"HARP mission control on http://{settings.host}:{settings.port}/ (data in {settings.data_dir})", err=True
    )
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info")
