"""ORM models (SQLAlchemy 2, typed). The schema is created and changed only by Alembic migrations.

Times: ``*_at`` columns are wall-clock UTC; ``t_s`` columns are mission time in seconds since the mission
started, on the fleet's clock (simulated time for the simulated team, so a mission run 20x faster than
real time still measures its autonomy ratio in mission seconds).
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """Timezone-aware UTC timestamps on every backend (SQLite stores them naive; this gives UTC back)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is not None and value.tzinfo is None:
            raise ValueError("naive datetime given; use timezone-aware UTC")
        return value.astimezone(UTC) if value is not None else None

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


class Base(DeclarativeBase):
    type_annotation_map: ClassVar[dict[Any, Any]] = {dict[str, Any]: JSON, list[Any]: JSON}


class MapRecord(Base):
    """A terrain map; its arrays live in ``maps/<content_hash>.npz`` under the data folder."""

    __tablename__ = "maps"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    source_filename: Mapped[str] = mapped_column(String(255))
    content_hash: Mapped[str] = mapped_column(String(64), index=True)
    cloud_hash: Mapped[str | None] = mapped_column(String(64), nullable=True)
    """Content hash of the (down-sampled) display cloud ``clouds/<hash>.npy``, if kept."""
    rows: Mapped[int] = mapped_column(Integer)
    cols: Mapped[int] = mapped_column(Integer)
    resolution_m: Mapped[float] = mapped_column(Float)
    origin_x: Mapped[float] = mapped_column(Float)
    origin_y: Mapped[float] = mapped_column(Float)
    geo_origin: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    summary: Mapped[dict[str, Any]] = mapped_column(JSON)
    meta: Mapped[dict[str, Any]] = mapped_column(JSON)
    fence: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    """The site's geofence as GeoJSON in the map frame (:meth:`planner.fence.Fence.to_geojson`), if set."""

    plans: Mapped[list[PlanRecord]] = relationship(back_populates="map", cascade="all, delete-orphan")


class PlanRecord(Base):
    """A plan on a map: inputs, the parameters used, the routes and their energies (``harp plan --json``)."""

    __tablename__ = "plans"

    id: Mapped[int] = mapped_column(primary_key=True)
    map_id: Mapped[int] = mapped_column(ForeignKey("maps.id", ondelete="CASCADE"), index=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    platform: Mapped[str] = mapped_column(String(32))
    goal: Mapped[list[Any]] = mapped_column(JSON)
    starts: Mapped[list[Any]] = mapped_column(JSON)
    """The starts the plan was made with; starts added later are in :attr:`route_rows` only."""
    params: Mapped[dict[str, Any]] = mapped_column(JSON)
    fence: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    """The map's fence when the plan was made (GeoJSON, map frame): a later change of it makes a new plan."""
    cost_to_go_hash: Mapped[str | None] = mapped_column(String(64), nullable=True)
    """Content hash of ``cost_to_go/<hash>.npz`` (ground and air layers of V), if kept."""

    map: Mapped[MapRecord] = relationship(back_populates="plans")
    missions: Mapped[list[MissionRecord]] = relationship(back_populates="plan", cascade="all, delete-orphan")
    route_rows: Mapped[list[PlanRoute]] = relationship(
        back_populates="plan", cascade="all, delete-orphan", order_by="PlanRoute.index", lazy="selectin"
    )

    @property
    def routes(self) -> list[dict[str, Any]]:
        """Route dicts, one per start, in the order the starts were given (:meth:`planner.route.Route.to_dict`)."""
        return [row.route for row in self.route_rows]

    @routes.setter
    def routes(self, routes: list[dict[str, Any]]) -> None:
        self.route_rows = [PlanRoute(index=k, start=list(r.get("start") or []), route=r) for k, r in enumerate(routes)]


class PlanRoute(Base):
    """One start's route of a plan; a start added later is one more row (the plan itself is not rewritten)."""

    __tablename__ = "plan_routes"
    __table_args__ = (Index("ix_plan_routes_plan_index", "plan_id", "index", unique=True),)

    id: Mapped[int] = mapped_column(primary_key=True)
    plan_id: Mapped[int] = mapped_column(ForeignKey("plans.id", ondelete="CASCADE"))
    index: Mapped[int] = mapped_column(Integer)
    start: Mapped[list[Any]] = mapped_column(JSON)
    route: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)

    plan: Mapped[PlanRecord] = relationship(back_populates="route_rows")


class MissionRecord(Base):
    """One execution by a fleet backend: of one route of a plan by the team (kind ``team``), or of the scout's
    survey over an area of a map (kind ``survey``: no plan; its scan becomes the map ``result_map_id``)."""

    __tablename__ = "missions"

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(16), default="team", server_default="team")
    plan_id: Mapped[int | None] = mapped_column(ForeignKey("plans.id", ondelete="CASCADE"), index=True, nullable=True)
    map_id: Mapped[int | None] = mapped_column(
        ForeignKey("maps.id", ondelete="CASCADE", name="fk_missions_map_id_maps"), index=True, nullable=True
    )
    """The map the mission flies over (a team mission's: its plan's)."""
    survey: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    """A survey's request, pattern, cost and command (``FlySurvey.to_dict``)."""
    result_map_id: Mapped[int | None] = mapped_column(
        ForeignKey("maps.id", ondelete="SET NULL", name="fk_missions_result_map_id_maps"), nullable=True
    )
    """The map a survey's scan became."""
    route_index: Mapped[int] = mapped_column(Integer, default=0)
    fleet: Mapped[str] = mapped_column(String(32))
    fleet_options: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    state: Mapped[str] = mapped_column(String(20), index=True)
    """created, running, paused, completed, failed, aborted, interrupted."""
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    ended_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    mission_time_s: Mapped[float] = mapped_column(Float, default=0.0)
    """Mission time reached so far (s), updated as the mission runs."""
    current_segment: Mapped[int | None] = mapped_column(Integer, nullable=True)
    last_completed_segment: Mapped[int] = mapped_column(Integer, default=-1)
    owner: Mapped[str | None] = mapped_column(String(100), nullable=True)
    """The server process that executes the mission, if any (``host:pid:nonce``)."""
    owner_seen_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    """The owner's last heartbeat: a lease that other processes may take over once it is stale."""
    phase: Mapped[str | None] = mapped_column(String(32), nullable=True)
    """What the team is doing now (ground, undock, formation_flight, dock), for processes that do not own it."""
    awaiting_operator: Mapped[bool] = mapped_column(Boolean, default=False)
    """The executor has paused and asks an operator to intervene."""
    failure: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    recorded_batches: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    """Transactions the mission's recorder has committed (each counts itself): after a lost connection, the
    count tells whether the last one went in before its answer was lost."""

    plan: Mapped[PlanRecord | None] = relationship(back_populates="missions")


class SegmentExecution(Base):
    """One fleet command of a mission (drive, undock, fly, dock...) and how it ended."""

    __tablename__ = "segment_executions"
    __table_args__ = (Index("ix_segments_mission_index", "mission_id", "index"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    index: Mapped[int] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(String(32))
    mode: Mapped[str | None] = mapped_column(String(16), nullable=True)
    state: Mapped[str] = mapped_column(String(20))
    """running, succeeded, failed, aborted."""
    attempt: Mapped[int] = mapped_column(Integer, default=1)
    started_t_s: Mapped[float] = mapped_column(Float)
    ended_t_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    length_m: Mapped[float] = mapped_column(Float, default=0.0)
    planned_energy_wh: Mapped[float] = mapped_column(Float, default=0.0)
    energy_wh: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    failure: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)


class EventRecord(Base):
    """Everything that happened, in order: segment and command events, faults, operator actions."""

    __tablename__ = "events"
    __table_args__ = (Index("ix_events_mission_t", "mission_id", "t_s"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    t_s: Mapped[float] = mapped_column(Float)
    wall_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    kind: Mapped[str] = mapped_column(String(48))
    module: Mapped[str | None] = mapped_column(String(16), nullable=True)
    data: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)


class TelemetrySample(Base):
    """One module's state at one instant (kept at the configured telemetry rate)."""

    __tablename__ = "telemetry"
    __table_args__ = (Index("ix_telemetry_mission_t", "mission_id", "t_s"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    t_s: Mapped[float] = mapped_column(Float)
    module: Mapped[str] = mapped_column(String(16))
    x_m: Mapped[float] = mapped_column(Float)
    y_m: Mapped[float] = mapped_column(Float)
    z_m: Mapped[float] = mapped_column(Float)
    yaw_deg: Mapped[float] = mapped_column(Float)
    vx_mps: Mapped[float] = mapped_column(Float, default=0.0)
    vy_mps: Mapped[float] = mapped_column(Float, default=0.0)
    vz_mps: Mapped[float] = mapped_column(Float, default=0.0)
    mode: Mapped[str] = mapped_column(String(16))
    battery_fraction: Mapped[float] = mapped_column(Float)
    energy_used_wh: Mapped[float] = mapped_column(Float)
    link_ok: Mapped[bool] = mapped_column(Boolean, default=True)
    locks: Mapped[list[Any] | None] = mapped_column(JSON, nullable=True)
    lat_deg: Mapped[float | None] = mapped_column(Float, nullable=True)
    lon_deg: Mapped[float | None] = mapped_column(Float, nullable=True)
    alt_m: Mapped[float | None] = mapped_column(Float, nullable=True)


class Intervention(Base):
    """A span of human control: of the whole team (``module`` null) or of one module."""

    __tablename__ = "interventions"

    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"), index=True)
    started_t_s: Mapped[float] = mapped_column(Float)
    ended_t_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    module: Mapped[str | None] = mapped_column(String(16), nullable=True)
    reason: Mapped[str] = mapped_column(Text)
    operator: Mapped[str] = mapped_column(String(100))
    requested_by_system: Mapped[bool] = mapped_column(Boolean, default=False)
    """True when the executor asked for help (docking retries exhausted, link lost...)."""


class DockingAttemptRecord(Base):
    """One vertical docking attempt: touchdown error and which locks engaged."""

    __tablename__ = "docking_attempts"

    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"), index=True)
    segment_index: Mapped[int] = mapped_column(Integer)
    """The mission command that docked (``segment_executions.index``); -1 when none was running."""
    attempt: Mapped[int] = mapped_column(Integer)
    t_s: Mapped[float] = mapped_column(Float)
    touchdown_error_m: Mapped[float] = mapped_column(Float)
    locks_engaged: Mapped[list[Any]] = mapped_column(JSON)
    success: Mapped[bool] = mapped_column(Boolean)


class MissionMetrics(Base):
    """Metrics of a mission computed from its stored events (refreshed when the mission ends)."""

    __tablename__ = "mission_metrics"

    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"), primary_key=True)
    computed_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    metrics: Mapped[dict[str, Any]] = mapped_column(JSON)


class MissionCommand(Base):
    """An operator command for a mission executed by another server process, which polls for it.

    ``state``: pending (waiting for the owner), running (taken by it), done, failed (``result`` holds the
    error's status and message) or expired (the requester stopped waiting before the owner took it)."""

    __tablename__ = "mission_commands"
    __table_args__ = (Index("ix_mission_commands_state_mission", "state", "mission_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    action: Mapped[str] = mapped_column(String(24))
    params: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    state: Mapped[str] = mapped_column(String(10), default="pending")
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    requested_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    handled_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    handled_by: Mapped[str | None] = mapped_column(String(100), nullable=True)


class CommandReceipt(Base):
    """An operator command sent with an ``Idempotency-Key``: the first answer, given again to every repeat.

    ``state`` is running (the first request is still executing it) or done. ``fingerprint`` is the SHA-256 of
    the command, its caller and its body: the same key with another request is refused, not replayed."""

    __tablename__ = "command_receipts"
    __table_args__ = (UniqueConstraint("mission_id", "key", name="uq_command_receipts_mission_key"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    key: Mapped[str] = mapped_column(String(64))
    fingerprint: Mapped[str] = mapped_column(String(64))
    caller: Mapped[str] = mapped_column(String(100))
    state: Mapped[str] = mapped_column(String(8), default="running")
    status_code: Mapped[int | None] = mapped_column(Integer, nullable=True)
    response: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)


class AlertRecord(Base):
    """One alert of a mission: a root cause, with what followed from it (``backend.missions.alerts``).

    ``consequences``: ``[{"t_s", "text"}]`` in order. Cleared (``cleared_t_s``) when its incident ended;
    acknowledged (``acked_by``, ``acked_at``) by one operator, for every console."""

    __tablename__ = "alerts"
    __table_args__ = (Index("ix_alerts_mission_cleared", "mission_id", "cleared_t_s"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    key: Mapped[str] = mapped_column(String(100))
    level: Mapped[str] = mapped_column(String(8))
    """critical or warning."""
    module: Mapped[str | None] = mapped_column(String(16), nullable=True)
    text: Mapped[str] = mapped_column(Text)
    consequences: Mapped[list[Any]] = mapped_column(JSON, default=list)
    raised_t_s: Mapped[float] = mapped_column(Float)
    raised_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    cleared_t_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    acked_by: Mapped[str | None] = mapped_column(String(100), nullable=True)
    acked_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)


class ViewerSelection(Base):
    """What the 3-D view shows, one row shared by every server process (each runs its own viser view and
    follows this row): the last process to change the view or receive a pick bumps ``version``."""

    __tablename__ = "viewer_selection"

    id: Mapped[int] = mapped_column(primary_key=True)
    version: Mapped[int] = mapped_column(Integer, default=0)
    updated_by: Mapped[str] = mapped_column(String(100))
    map_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    plan_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    mission_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    follow_missions: Mapped[bool] = mapped_column(Boolean, default=True)
    layers: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    pick_target: Mapped[str | None] = mapped_column(String(16), nullable=True)
    last_pick: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    pick_seq: Mapped[int] = mapped_column(Integer, default=0)


class ApiToken(Base):
    """An API token: only its SHA-256 is kept (the token itself is shown once, when it is made)."""

    __tablename__ = "api_tokens"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100))
    role: Mapped[str] = mapped_column(String(16))
    """viewer, analyst, operator or admin."""
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    prefix: Mapped[str] = mapped_column(String(12))
    """The token's first characters, to tell tokens apart in lists (never enough to use one)."""
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    revoked_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    expires_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    """Page sessions (made at login) expire; API tokens do not (None)."""
    session_of: Mapped[int | None] = mapped_column(nullable=True)
    """For a page session, the API token it was opened with: revoking that token ends its sessions."""
