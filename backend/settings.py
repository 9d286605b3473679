"""The one settings class. Every field is read from an ``HARP_``-prefixed environment variable (or ``.env``)."""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

MIN_BOOTSTRAP_CHARS = 32
"""Shortest bootstrap admin token accepted: the generated ones are 48 characters of 256 random bits."""
MIN_BOOTSTRAP_DISTINCT = 12
"""Fewest different characters in it: 32 of one letter, or a short word repeated, is long but guessable."""


class Settings(BaseSettings):
    """Server settings; e.g. ``HARP_DATABASE_URL=postgresql+psycopg://...`` or ``HARP_PORT=8080``."""

    model_config = SettingsConfigDict(env_prefix="HARP_", env_file=".env", extra="ignore")

    data_dir: Path = Field(Path("data"), description="Folder for the SQLite file, map arrays and exports.")
    database_url: str | None = Field(None, description="SQLAlchemy URL; default: SQLite file data_dir/harp.db.")
    host: str = Field("127.0.0.1", description="Address `harp serve` binds to (loopback by default).")
    port: int = Field(8000, ge=1, le=65535, description="Port of the API and the browser page.")
    telemetry_rate_hz: float = Field(5.0, gt=0, le=100, description="Telemetry samples per module kept per second.")
    max_upload_mb: float = Field(512.0, gt=0, description="Largest point-cloud upload accepted (MiB).")
    max_json_kb: float = Field(1024.0, gt=0, description="Largest JSON request body accepted (KiB).")
    session_hours: float = Field(12.0, gt=0, le=24 * 30, description="How long a page login lasts (hours).")
    heavy_workers: int = Field(2, ge=1, le=64, description="Maps, plans and exports computed at once (per worker).")
    heavy_queue: int = Field(8, ge=0, le=1000, description="More of them waiting; beyond, 503 with Retry-After.")
    max_points: int = Field(50_000_000, gt=0, description="Most points accepted in one uploaded cloud.")
    max_cells: int = Field(50_000_000, gt=0, description="Largest terrain grid accepted (cells).")
    demo_map: bool = Field(True, description="Load the synthetic field-course map on first start.")
    docking_retries: int = Field(2, ge=0, le=10, description="Docking re-tries before asking an operator.")
    energy_margin: float = Field(
        0.25,
        ge=0,
        le=10,
        description="How far the team's energy may run ahead of its plan (0.25: 25 %) before the battery reserves "
        "are checked on the rest of the route; an operator is asked when a module would go below its reserve.",
    )
    workers: int = Field(
        1, ge=1, le=64, description="API worker processes of `harp serve`; more than one needs PostgreSQL."
    )
    owner_lease_s: float = Field(
        15.0, ge=2, le=3600, description="Seconds without a heartbeat after which a mission's server is presumed gone."
    )
    command_timeout_s: float = Field(
        10.0, gt=0, le=300, description="How long a worker waits for the worker owning a mission to take a command."
    )
    cors_origins: list[str] = Field(default_factory=list, description="Origins allowed by CORS; none by default.")
    header_timeout_s: float = Field(
        10.0,
        gt=0,
        le=300,
        description="How long a request's head may take to arrive; then 408 and the connection closes.",
    )
    body_timeout_s: float = Field(
        30.0, gt=0, le=600, description="How long a request's body may pause between two parts; then 408."
    )
    forwarded_allow_ips: str = Field(
        "",
        max_length=2000,
        description="Comma-separated addresses of reverse proxies whose X-Forwarded-For and X-Forwarded-Proto "
        "are believed (e.g. '127.0.0.1' for a proxy on this machine, '*' for any); none by default, so a "
        "client cannot pick the address the login limit counts, nor the scheme the cookie is made for.",
    )
    mavlink_allow: list[str] = Field(
        default_factory=lambda: ["udpin:127.0.0.1:*", "udpout:127.0.0.1:*", "udpin:localhost:*", "udpout:localhost:*"],
        description="Connection strings a mavlink mission may open (fnmatch patterns, e.g. 'udpin:0.0.0.0:*' or "
        "'serial:/dev/ttyACM*:*'); by default UDP on this machine only, so the API cannot make the server "
        "connect anywhere or open a device.",
    )
    basemap_url: str | None = Field(
        None,
        description="XYZ tile server laid under geo-referenced maps in the 3-D view, e.g. "
        "'https://tile.openstreetmap.org/{z}/{x}/{y}.png'; off by default (no tile is fetched).",
    )
    basemap_attribution: str = Field(
        "", max_length=200, description="Credit the tile server requires, shown with its imagery in the 3-D view."
    )
    bootstrap_token: SecretStr | None = Field(
        None,
        description="The first admin token (deployments, scripts), 32 characters or more (a guessable token is "
        "an open door); otherwise one is made and printed once.",
    )

    @field_validator("bootstrap_token")
    @classmethod
    def _long_enough(cls, token: SecretStr | None) -> SecretStr | None:
        if token is None:
            return None
        text = token.get_secret_value()
        if len(text) < MIN_BOOTSTRAP_CHARS:
            raise ValueError(f"HARP_BOOTSTRAP_TOKEN must be {MIN_BOOTSTRAP_CHARS} characters or more, not {len(text)}")
        if len(set(text)) < MIN_BOOTSTRAP_DISTINCT:
            raise ValueError(
                f"HARP_BOOTSTRAP_TOKEN has only {len(set(text))} different characters, fewer than "
                f"{MIN_BOOTSTRAP_DISTINCT}: a guessable token is an open door (use a random one, for example "
                "python3 -c 'import secrets; print(secrets.token_urlsafe(32))')"
            )
        return token

    @field_validator("basemap_url")
    @classmethod
    def _tile_template(cls, url: str | None) -> str | None:
        if not url:
            return None
        if not url.startswith(("http://", "https://")) or not all(k in url for k in ("{z}", "{x}", "{y}")):
            raise ValueError(f"HARP_BASEMAP_URL must be an http(s) URL with {{z}}, {{x}} and {{y}}, not {url!r}")
        try:
            url.format(z=0, x=0, y=0)
        except (KeyError, IndexError, ValueError):
            raise ValueError(f"HARP_BASEMAP_URL may hold only {{z}}, {{x}} and {{y}} placeholders: {url!r}") from None
        return url

    @cached_property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'harp.db').resolve()}"
