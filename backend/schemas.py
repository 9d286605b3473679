"""Pydantic models of every API body (kept apart from the ORM models). Field names follow `harp ... --json`."""

from __future__ import annotations

import re
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Discriminator, Field, Tag, model_validator

from backend.missions.state import MissionState

LayerName = Literal[
    "elevation",
    "roughness",
    "slope",
    "count",
    "observed",
    "inferred",
    "obstacle",
    "unsafe_landing",
    "surface",
    "ground_distance",
    "cost_to_go_ground",
    "cost_to_go_air",
]


def _iso_8601(value: Any) -> Any:
    """A time as ISO 8601 text: a bare number (pydantic would read it as seconds since 1970) is refused."""
    if isinstance(value, int | float) or (isinstance(value, str) and _NUMBER.fullmatch(value.strip())):
        raise ValueError("give a time in ISO 8601, such as 2026-12-24T15:00:00Z, not a number")
    return value


_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
IsoTime = Annotated[datetime, BeforeValidator(_iso_8601)]
"""A query's time, ISO 8601 only."""

DbId = Annotated[int, Field(ge=1, le=2**31 - 1, examples=[1])]
"""A row id as clients send it (PostgreSQL ``integer``)."""
XYPair = Annotated[list[float], Field(min_length=2, max_length=2, examples=[[16.5, 6.0]], description="[x, y] (m)")]


class Model(BaseModel):
    model_config = ConfigDict(allow_inf_nan=False, extra="forbid")


class ErrorBody(Model):
    error: str = Field(examples=["map 7 not found"])
    detail: Any | None = None


class ElevationRange(Model):
    min: float | None
    max: float | None


class GeoOriginBody(Model):
    lat_deg: float = Field(ge=-90, le=90, examples=[36.0014])
    lon_deg: float = Field(ge=-180, le=180, examples=[-78.9382])
    alt_m: float = Field(0.0, examples=[120.0])


class ReturnsPerCell(Model):
    median: float = Field(examples=[4.0])
    p5: float = Field(examples=[1.0], description="5th percentile")


class TallObject(Model):
    x: float = Field(description="x of its top (m, map frame)")
    y: float = Field(description="y of its top (m, map frame)")
    top_m: float = Field(description="height of its top (m, map frame)")
    height_m: float = Field(description="how far it stands above the ground (m)")


class MapQuality(Model):
    """How far a map can be trusted; shares are of the scanned area (cells that hold any return)."""

    returns_per_cell: ReturnsPerCell = Field(description="ground returns per cell over the scanned area")
    coverage: float = Field(examples=[0.97], description="share with known ground, measured or inferred")
    measured_fraction: float = Field(examples=[0.95])
    inferred_fraction: float = Field(
        examples=[0.02], description="ground without returns, filled from planar rims or interpolated: drivable"
    )
    interpolated_fraction: float = Field(
        0.0, examples=[0.0], description="of it, interpolated between sparse ground returns (a TIN): no landing there"
    )
    drivable_fraction: float = Field(examples=[0.9])
    landing_fraction: float = Field(examples=[0.6])
    scanned_cells: int = Field(examples=[14400])
    ground_source: Literal["classes", "filter", "none"] = Field(
        description="how ground was found: the file's class 2, the SMRF filter, or every return"
    )
    ground_points: int = Field(examples=[180000])
    resolution_auto: bool = Field(description="the resolution was chosen from the ground returns' density")
    suggested_resolution_m: float = Field(examples=[0.1], description="the resolution 'auto' would pick")
    tallest_objects: list[TallObject] = Field(
        default_factory=list, description="the tallest things standing on the ground (1 m or more), tallest first"
    )
    warnings: list[str] = Field(examples=[["0.6 ground returns per cell at 0.1 m: use --resolution 0.25 or coarser"]])


class VerticalDatum(Model):
    kind: Literal["gravity-related", "ellipsoidal", "unknown"] = Field(
        description="gravity-related (a levelling datum such as NAVD88: near mean sea level, as PX4's AMSL "
        "altitudes are), ellipsoidal (GPS heights: tens of metres from AMSL), unknown (a 2-D CRS says nothing)"
    )
    name: str | None = Field(examples=["NAVD88 height (ftUS)"])
    to_ellipsoid: str | None = Field(
        None, description="the PROJ grid tying these heights to the ellipsoid, when it is not installed here"
    )


class AmslTieRead(Model):
    offset_m: float | None = Field(
        examples=[-32.73],
        description="subtracted from a map height (taken as above the ellipsoid) gives AMSL, PX4's altitudes: "
        "EGM96's geoid height N for ellipsoidal heights, 0 for gravity-related ones; null when unknown here",
    )
    basis: str = Field(examples=["heights above the WGS 84 ellipsoid, less EGM96's N at the origin"])
    geoid_height_m: float | None = Field(None, description="EGM96's N at the geo origin (null: grid not installed)")
    origin_alt_amsl_m: float | None = Field(None, description="the geo origin's altitude above mean sea level")
    origin_alt_ellipsoid_m: float | None = Field(None, description="the geo origin's altitude above the ellipsoid")
    geoid_model: str = "EGM96"


class MapHeights(Model):
    source_crs: str | None = Field(None, examples=["EPSG:2264+6360"])
    source_unit: str | None = Field(
        None, examples=["US survey foot"], description="as the file gave them; the map holds metres"
    )
    vertical_datum: VerticalDatum | None = Field(None, description="none for a cloud without a CRS")
    amsl: AmslTieRead | None = Field(
        None, description="how the heights stand to mean sea level; none without a geo origin"
    )


class MapRead(Model):
    id: int = Field(examples=[1])
    name: str = Field(examples=["field course"])
    created_at: datetime
    source_filename: str = Field(examples=["field_course.ply"])
    shape: list[int] = Field(examples=[[80, 180]], description="[rows, cols]")
    resolution: float = Field(examples=[0.1], description="cell side (m)")
    origin: list[float] = Field(examples=[[0.0, 0.0]], description="x, y of cell [0, 0]'s lower-left corner (m)")
    points_in: int | None = Field(examples=[217597])
    points_used: int | None = Field(examples=[217597])
    observed_fraction: float = Field(examples=[0.996], description="share of the grid with known ground")
    inferred_fraction: float = Field(0.0, examples=[0.01], description="share of the grid inferred, not measured")
    obstacle_fraction: float = Field(examples=[0.178])
    unsafe_landing_fraction: float = Field(examples=[0.182])
    elevation: ElevationRange
    geo_origin: GeoOriginBody | None = None
    heights: MapHeights = Field(default_factory=MapHeights, description="what the map's heights are")
    params: dict[str, Any] = Field(description="terrain parameters the map was built with")
    quality: MapQuality | None = Field(None, description="map-quality report (none for maps built before it)")
    survey_mission_id: int | None = Field(None, description="the survey mission whose scan this map is")


class MapList(Model):
    maps: list[MapRead]


class LayerRead(Model):
    map_id: int
    name: LayerName
    shape: list[int] = Field(examples=[[80, 180]])
    resolution: float
    origin: list[float]
    values: list[list[float | None]] = Field(description="rows of values, row i along y; null where undefined")


class Health(Model):
    """Up or down for anyone; the details only for a caller with a token."""

    status: Literal["ok", "down"] = "ok"
    database: str | None = Field(None, examples=["sqlite"])
    version: str | None = Field(None, examples=["0.1.0"])
    worker_pid: int | None = Field(
        None, examples=[4242], description="the server process that answered (one of --workers)"
    )
    started_at: datetime | None = Field(
        None, description="when that process started: a page that sees it change knows the server restarted"
    )


class FaultSpec(BaseModel):
    """An injected fault of the simulated team (see fleet.sim.faults)."""

    model_config = ConfigDict(allow_inf_nan=False, extra="allow")
    kind: str = Field(
        examples=["link_loss"],
        description="lock_failure, docking_miss, link_loss, low_battery, unresponsive, new_object (a box appears "
        "in the world after the map was made: box [x0, y0, x1, y1] m, height_m)",
    )


class FleetOptions(BaseModel):
    """Options of the fleet backend; for the simulated team: speed (x real time), seed and faults."""

    model_config = ConfigDict(allow_inf_nan=False, extra="allow")
    speed: float | None = Field(None, gt=0, le=10_000, examples=[20.0], description="faster-than-real-time factor")
    seed: int | None = Field(None, ge=0, le=2**32 - 1, examples=[7])
    faults: list[FaultSpec] = Field(default_factory=list)
    telemetry_hz: float | None = Field(None, gt=0, le=100, description="telemetry frames per simulated second")


class MissionCreate(Model):
    """A team mission: one route of a plan, flown by the team."""

    kind: Literal["team"] = Field("team", description="team (a plan's route) or survey (the scout's survey)")
    plan_id: DbId
    route_index: int = Field(0, ge=0, description="which start's route of the plan to execute")
    fleet: Literal["sim", "mavlink"] = Field("sim", examples=["sim"])
    fleet_options: FleetOptions = Field(default_factory=FleetOptions)
    start: bool = Field(False, description="start at once")

    model_config = ConfigDict(
        allow_inf_nan=False,
        extra="forbid",
        json_schema_extra={"examples": [{"plan_id": 1, "fleet": "sim", "fleet_options": {"speed": 20, "seed": 7}}]},
    )


LatLon = Annotated[list[float], Field(min_length=2, max_length=2, examples=[[36.00145, -78.93807]])]
"""[lat, lon] (deg, WGS84)."""
MAX_SURVEY_VERTICES = 200


class SurveyCreate(Model):
    """A survey mission: the scout flies a lawn-mower survey of an area of a map, and its scan becomes a new map.

    The area is a polygon in the map frame (``polygon``, m) or in WGS84 (``polygon_wgs84``, the map's geo
    origin converts it). Give the altitude (above the take-off point) or the line spacing, not both; the
    overlap of neighbouring swaths sets the other (the Livox Mid-360's swath)."""

    model_config = ConfigDict(
        allow_inf_nan=False,
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "kind": "survey",
                    "map_id": 1,
                    "polygon": [[2, -3], [16, -3], [16, 9], [2, 9]],
                    "altitude_m": 4,
                    "overlap": 0.3,
                    "fleet": "sim",
                    "fleet_options": {"speed": 20},
                }
            ]
        },
    )

    kind: Literal["survey"]
    map_id: DbId = Field(description="the map the area is drawn on (for the simulated scout, the world it scans)")
    polygon: list[XYPair] | None = Field(None, min_length=3, max_length=MAX_SURVEY_VERTICES)
    polygon_wgs84: list[LatLon] | None = Field(None, min_length=3, max_length=MAX_SURVEY_VERTICES)
    altitude_m: float | None = Field(None, gt=0, le=120, examples=[4.0])
    line_spacing_m: float | None = Field(None, gt=0, le=1000)
    overlap: float = Field(0.3, ge=0, lt=1, description="share of a swath its neighbour covers again")
    raise_altitude: bool = Field(
        False,
        description="when the altitude is too low for what stands under the lines (the map's surface), fly the "
        "same lines higher instead of refusing the survey (422)",
    )
    angle_deg: float | None = Field(None, ge=-360, le=360, description="line direction (default: the longest edge)")
    speed_mps: float = Field(2.0, gt=0, le=15)
    home: XYPair | None = Field(
        None, description="where the scout takes off and lands (default: the first line's start)"
    )
    resolution: float | None = Field(
        None, ge=0.01, le=100, description="cell side of the new map (m; default: the map's)"
    )
    fleet: Literal["sim", "mavlink"] = Field("sim", examples=["sim"])
    fleet_options: FleetOptions = Field(default_factory=FleetOptions)
    start: bool = Field(False, description="start at once")

    @model_validator(mode="after")
    def _one_area(self) -> SurveyCreate:
        if (self.polygon is None) == (self.polygon_wgs84 is None):
            raise ValueError("give the area as polygon (map m) or polygon_wgs84 ([lat, lon]), exactly one")
        if self.altitude_m is not None and self.line_spacing_m is not None:
            raise ValueError("give altitude_m or line_spacing_m, not both: the overlap sets the other")
        return self


def _mission_kind(body: Any) -> str:
    kind = body.get("kind", "team") if isinstance(body, dict) else getattr(body, "kind", "team")
    return kind if kind in ("team", "survey") else "team"


MissionRequest = Annotated[
    Annotated[MissionCreate, Tag("team")] | Annotated[SurveyCreate, Tag("survey")], Discriminator(_mission_kind)
]
"""A new mission: a team mission on a plan's route, or a survey (``kind``: team, the default, or survey)."""


class SurveyRead(Model):
    """A survey mission's area, pattern and price."""

    polygon: list[list[float]] = Field(description="the area, map frame (m)")
    altitude_m: float = Field(examples=[4.0])
    altitude_raised_from_m: float | None = Field(
        None, description="the altitude asked for, where raise_altitude raised it over what stands under the lines"
    )
    line_spacing_m: float = Field(examples=[4.8])
    swath_m: float = Field(examples=[6.9])
    overlap: float = Field(examples=[0.3])
    angle_deg: float
    lines: int = Field(examples=[3])
    length_m: float = Field(examples=[52.0], description="along the lines")
    flight_length_m: float = Field(description="home, the lines, home")
    speed_mps: float
    home: list[float] = Field(description="[x, y] (m) where the scout takes off and lands")
    coverage: float = Field(examples=[1.0], description="share of the area within half a swath of a line")
    duration_s: float = Field(description="the flight as priced")
    energy_wh: float = Field(description="the scout's energy as priced")
    budget_wh: float = Field(description="what the scout's pack may spend above its reserve")
    resolution_m: float = Field(description="cell side of the map the scan becomes")
    waypoints: list[list[float]]


class MissionStates(Model):
    """The mission state machine (:mod:`backend.missions.state`), for clients that colour or enable by state."""

    states: list[MissionState]
    active: list[MissionState] = Field(description="executed by a server process now")
    final: list[MissionState] = Field(description="ended for good")
    startable: list[MissionState] = Field(description="a start (or resume) request is accepted")
    transitions: dict[MissionState, list[MissionState]] = Field(description="the states each state may become")


class MissionRead(Model):
    id: int
    kind: Literal["team", "survey"] = "team"
    plan_id: int | None = Field(description="the plan whose route the team flies; null for a survey")
    map_id: int | None = Field(None, description="the map the mission flies over")
    survey: SurveyRead | None = None
    result_map_id: int | None = Field(
        None, description="the map a survey's scan became (once made; a MAVLink survey's once its cloud is uploaded)"
    )
    route_index: int
    fleet: str
    fleet_options: dict[str, Any]
    state: MissionState
    phase: str | None = Field(None, examples=["formation_flight"])
    created_at: datetime
    started_at: datetime | None
    ended_at: datetime | None
    mission_time_s: float
    current_segment: int | None
    last_completed_segment: int
    segments: int = Field(description="number of segment commands")
    awaiting_operator: bool = False
    autonomy_ratio: float | None = Field(
        None, examples=[0.9075], description="1 - (taken-over time and time held for an operator) / mission time"
    )
    failure: dict[str, Any] | None = None
    modules: list[dict[str, Any]] = Field(default_factory=list, description="latest telemetry per module")
    open_intervention: int | None = None
    control: dict[str, Any] | None = Field(
        None,
        examples=[{"operator": "ana", "module": "payload", "reason": "final formation adjustment", "since_t_s": 41.2}],
        description="who holds control now (the open intervention); null while the team runs on its own",
    )
    paused_by: str | None = Field(
        None, examples=["ana"], description="who paused the mission, while it is paused by an operator's Pause"
    )
    battery_wh: dict[str, float] = Field(
        default_factory=dict, description="each module's battery capacity (Wh) as the plan was made with"
    )
    replans: list[ReplanBody] = Field(
        default_factory=list, description="re-plans in flight, in order; each replaces the commands from its first on"
    )


class AlertConsequence(Model):
    t_s: float = Field(description="mission time (s)")
    text: str


class AlertRead(Model):
    """One root cause of a mission's trouble, with what followed from it; the same on every console."""

    id: int
    mission_id: int
    key: str = Field(examples=["fault:rover2:link_lost"], description="the cause: one open alert per key")
    level: Literal["critical", "warning"]
    module: str | None = None
    text: str = Field(examples=["Link lost to rover2"])
    consequences: list[AlertConsequence] = Field(
        default_factory=list,
        examples=[[{"t_s": 12.4, "text": "fly formation failed: no heartbeat from rover2 for 1.5 s"}]],
    )
    raised_t_s: float = Field(description="mission time (s) it was raised")
    raised_at: datetime | None = None
    cleared_t_s: float | None = Field(None, description="mission time its incident ended (resumed, handed back)")
    acked_by: str | None = Field(None, description="who acknowledged it")
    acked_at: datetime | None = None


class AlertList(Model):
    alerts: list[AlertRead]


class ReplayModule(Model):
    """One module's columns: entry ``k`` is the module at frame ``k`` (its last report, when it had none then)."""

    x_m: list[float]
    y_m: list[float]
    z_m: list[float]
    yaw_deg: list[float]
    battery_soc: list[float]
    energy_used_wh: list[float]
    mode: list[int] = Field(description="index into the replay's modes")
    link_ok: list[bool]
    locks: list[int] = Field(description="bit k set: lock k engaged")


class ReplayRead(Model):
    """A finished mission as it happened, in columns: frame ``k`` is mission time ``t_s[k]``."""

    mission_id: int
    duration_s: float
    modes: list[str] = Field(examples=[["assembled", "flying", "landed"]])
    t_s: list[float] = Field(description="frame times (s of mission time)")
    modules: dict[str, ReplayModule]
    team_energy_wh: list[float] = Field(description="energy drawn by the team (rovers and payload) up to each frame")
    autonomy_ratio: list[float] = Field(description="AR up to each frame: 1 - (taken over or held) / time so far")
    events: list[dict[str, Any]] = Field(description="every stored event, in time order: t_s, kind, module, data")
    segments: list[dict[str, Any]] = Field(description="each command: index, kind, mode, state, started_t_s, ended_t_s")
    held: list[list[float]] = Field(description="[start, end] spans taken over or held for an operator (s)")
    replans: list[ReplanBody] = Field(default_factory=list)
    alerts: list[AlertRead] = Field(default_factory=list, description="the mission's alerts, oldest first")


class MissionList(Model):
    missions: list[MissionRead]


class InterventionAction(Model):
    model_config = ConfigDict(
        allow_inf_nan=False,
        extra="forbid",
        json_schema_extra={
            "examples": [{"action": "begin", "reason": "final formation adjustment", "operator": "ana"}]
        },
    )

    action: Literal["begin", "end"]
    reason: str = Field("", max_length=2000, examples=["final formation adjustment before docking"])
    operator: str | None = Field(
        None, min_length=1, max_length=100, description="who takes over or hands back (default: the token's name)"
    )
    module: Literal["scout", "rover1", "rover2", "rover3", "rover4", "payload"] | None = Field(
        None, description="the module taken over; null for the whole team"
    )


class InterventionReason(Model):
    """The reason of a take-over, given after it (a take-over is one press; the words may follow)."""

    model_config = ConfigDict(extra="forbid")

    reason: str = Field(min_length=1, max_length=2000, examples=["rover2 drifted towards the ditch"])


class InterventionRead(Model):
    id: int
    mission_id: int
    started_t_s: float
    ended_t_s: float | None
    module: str | None
    reason: str
    operator: str


class EventRead(Model):
    t_s: float = Field(description="mission time (s)")
    kind: str = Field(examples=["replanned"])
    module: str | None = None
    data: dict[str, Any] = Field(default_factory=dict)


class EventList(Model):
    events: list[EventRead] = Field(description="oldest first")
    more: bool = Field(description="older events exist beyond the limit")


class MissionMetricsRead(Model):
    mission_id: int
    metrics: dict[str, Any] = Field(
        description="autonomy_ratio (AR = 1 - T_h / T, after MOSAIC: T_h is the time taken over by an operator "
        "and the time the team held for one, asking for help or paused; waiting for an operator is not autonomy), "
        "autonomy_ratio_by_module, intervention_time_s, held_for_operator_s, interventions, "
        "interventions_requested (the times the team asked for an operator), "
        "interventions_requested_by_system (take-overs answering such a request), mean_time_between_interventions_s, "
        "docking, by_mode, energy (planned vs executed), energy_by_phase (planned vs executed per command and "
        "per phase: ground, undock, flight, dock; team and payload; a dock also at the attempts it took), "
        "replans, collisions and fence_breaches (each with t_s, module, where, and what it met or why)"
    )


Platform = Literal["harp", "monolithic", "aerial", "ground"]


class GoalChange(Model):
    model_config = ConfigDict(
        allow_inf_nan=False, extra="forbid", json_schema_extra={"examples": [{"goal": [14.0, 5.0]}]}
    )

    goal: XYPair


class GoalChanged(Model):
    goal: list[float]
    team_energy_wh: float = Field(description="the new route's team energy from where the team was asked (Wh)")
    applies_from_command: int = Field(description="the command from which the route to the new goal is flown")


class ObjectReport(Model):
    """Something standing where the map has nothing: the team goes round it from the end of its running command."""

    model_config = ConfigDict(
        allow_inf_nan=False,
        extra="forbid",
        json_schema_extra={"examples": [{"box": [14.5, 5.2, 15.1, 5.9], "height_m": 0.8}]},
    )
    box: list[Annotated[float, Field(ge=-1e7, le=1e7)]] = Field(
        min_length=4, max_length=4, description="[x0, y0, x1, y1] (m, map frame)"
    )
    height_m: float = Field(gt=0, le=100, description="how high it stands over the ground (m)")

    @model_validator(mode="after")
    def _a_box(self) -> ObjectReport:
        x0, y0, x1, y1 = self.box
        if not (x1 > x0 and y1 > y0):
            raise ValueError("box is [x0, y0, x1, y1] with x1 > x0 and y1 > y0")
        if (x1 - x0) * (y1 - y0) > 10_000:
            raise ValueError("box is at most 10,000 m² (an object, not a site: give a fence for an area)")
        return self


class ObjectReported(Model):
    box: list[float]
    height_m: float
    team_energy_wh: float = Field(description="the new route's team energy from where the team was asked (Wh)")
    applies_from_command: int = Field(description="the command from which the route round the object is flown")


Position = Annotated[
    list[float], Field(min_length=2, max_length=3, description="[lon, lat] (deg, WGS84) or [x, y] (m, map frame)")
]
Ring = Annotated[list[Position], Field(min_length=4, max_length=2001, description="a closed ring")]


class FenceZoneProperties(Model):
    zone: Literal["keep_in", "keep_out"] = Field(
        description="keep_in: the team never leaves it; keep_out: the team never enters it (below its ceiling)"
    )
    ceiling_m: float | None = Field(
        None,
        gt=0,
        le=10_000,
        description="m above the ground: a keep-in's highest flight; a keep-out's top, which the team may fly "
        "over with its flight clearance. null: unbounded (no flight over a keep-out)",
    )
    name: str | None = Field(None, max_length=100)


class FencePolygon(Model):
    type: Literal["Polygon"]
    coordinates: list[Ring] = Field(min_length=1, max_length=50, description="outer ring, then holes")


class FenceMultiPolygon(Model):
    type: Literal["MultiPolygon"]
    coordinates: list[Annotated[list[Ring], Field(min_length=1, max_length=50)]] = Field(min_length=1, max_length=50)


class FenceFeature(Model):
    model_config = ConfigDict(allow_inf_nan=False, extra="ignore")  # GeoJSON allows foreign members
    type: Literal["Feature"]
    properties: FenceZoneProperties
    geometry: Annotated[FencePolygon | FenceMultiPolygon, Field(discriminator="type")]


class FenceBody(Model):
    """A site's geofence as a GeoJSON FeatureCollection (RFC 7946)."""

    model_config = ConfigDict(
        allow_inf_nan=False,
        extra="ignore",
        json_schema_extra={
            "examples": [
                {
                    "type": "FeatureCollection",
                    "frame": "map",
                    "features": [
                        {"type": "Feature", "properties": {"zone": "keep_in", "ceiling_m": 30},
                         "geometry": {"type": "Polygon",
                                      "coordinates": [[[0, 0], [30, 0], [30, 12], [0, 12], [0, 0]]]}},
                        {"type": "Feature", "properties": {"zone": "keep_out", "ceiling_m": None, "name": "crane"},
                         "geometry": {"type": "Polygon",
                                      "coordinates": [[[12, 4], [15, 4], [15, 8], [12, 8], [12, 4]]]}},
                    ],
                }
            ]
        },
    )  # fmt: skip
    type: Literal["FeatureCollection"]
    frame: Literal["map", "wgs84"] = Field(
        "wgs84", description="wgs84: [lon, lat] positions (the map needs a geo origin); map: [x, y] metres"
    )
    features: list[FenceFeature] = Field(max_length=200, description="at most one keep_in; any keep_out")


class FenceRead(FenceBody):
    map_id: int


class PlanCreate(Model):
    model_config = ConfigDict(
        allow_inf_nan=False,
        extra="forbid",
        json_schema_extra={
            "examples": [{"map_id": 1, "goal": [16.5, 6.0], "starts": [[1.0, 1.5]], "platform": "harp"}]
        },
    )
    map_id: DbId
    goal: XYPair
    starts: list[XYPair] = Field(min_length=1, max_length=32, examples=[[[1.0, 1.5]]])
    platform: Platform = "harp"
    params: dict[str, Any] = Field(
        default_factory=dict,
        description="overrides of the platform's parameters, as in `harp plan --params FILE`: preset (default or "
        "paper), energy, lattice, flight, drive, terms",
        examples=[{"energy": {"flight_clearance_m": 1.5}}, {"preset": "paper"}],
    )


class PlanCompare(Model):
    model_config = ConfigDict(
        allow_inf_nan=False,
        extra="forbid",
        json_schema_extra={"examples": [{"map_id": 1, "goal": [16.5, 6.0], "starts": [[1.0, 1.5], [2.0, 6.0]]}]},
    )
    map_id: DbId
    goal: XYPair
    starts: list[XYPair] = Field(min_length=1, max_length=32, examples=[[[1.0, 1.5]]])
    params: dict[str, Any] = Field(
        default_factory=dict, description="overrides for every platform, as in PlanCreate (preset, energy...)"
    )


class SegmentBody(Model):
    mode: Literal["ground", "air"]
    length_m: float
    team_energy_wh: float
    payload_energy_wh: float
    points: list[list[float]] = Field(description="[[x, y, z], ...] (m, map frame)")
    below: list[list[float | None]] | None = Field(
        None,
        description="an air segment's height profile: per point [ground, top of what stands within the "
        "formation's reach] (m, map frame; null where unknown), which its altitude clears",
    )


class TransitionBody(Model):
    kind: Literal["undock", "dock"]
    x: float
    y: float
    heading_deg: float
    team_energy_wh: float = Field(0.0, description="Wh; a dock's at its expected number of retries")
    payload_energy_wh: float = 0.0
    expected_retries: float = Field(0.0, description="docking retries the price includes, (1 - p) / p")
    retry_team_energy_wh: float = Field(0.0, description="Wh one docking retry costs the team")
    retry_payload_energy_wh: float = Field(0.0, description="Wh one docking retry costs the payload")


class RouteBody(Model):
    """One start's route, with the same fields as `harp plan --json`."""

    start: list[float]
    feasible: bool
    reason: str | None = None
    team_energy_wh: float = Field(examples=[11.35])
    payload_energy_wh: float = Field(examples=[4.18])
    ground_length_m: float
    air_length_m: float
    module_energy_wh: dict[str, float] = Field(default_factory=dict)
    battery_warnings: list[dict[str, Any]] = Field(default_factory=list)
    segments: list[SegmentBody]
    transitions: list[TransitionBody]


class TeamStateBody(Model):
    x_m: float
    y_m: float
    mode: Literal["ground", "air"] = Field(description="assembled on the ground, or the modules in the air")
    heading_deg: float


class ReplanBody(Model):
    """A re-plan in flight (a ``replanned`` event): why, from which command on, and the new route."""

    t_s: float = Field(description="mission time (s)")
    reason: Literal["operator_hand_back", "docking_failed", "goal_changed", "object_reported"]
    from_command: int = Field(description="index of the first command the new route replaces")
    from_state: TeamStateBody
    old_remaining_team_wh: float = Field(description="what the commands it replaced were priced at (Wh)")
    new_remaining_team_wh: float = Field(description="the new route's team energy (Wh)")
    compute_ms: float = Field(description="time the re-plan took, a new search included (ms)")
    excluded_sites: list[list[float]] = Field(default_factory=list, description="docking sites left out, [x, y] m")
    failure: dict[str, Any] | None = Field(None, description="the docking failure that led to it")
    route: RouteBody


class PlanRead(Model):
    id: int
    map_id: int
    created_at: datetime
    platform: Platform
    goal: list[float]
    starts: list[list[float]]
    params: dict[str, Any] = Field(description="every parameter the plan used")
    fence: FenceBody | None = Field(None, description="the map's geofence the plan was made inside (map frame)")
    routes: list[RouteBody]
    mean_payload_energy_wh: float | None
    mean_team_energy_wh: float | None


class StartAdd(Model):
    model_config = ConfigDict(
        allow_inf_nan=False, extra="forbid", json_schema_extra={"examples": [{"start": [2.0, 6.0]}]}
    )
    start: XYPair


class PlatformSummary(Model):
    payload_wh: list[float | None] = Field(
        description="payload energy before the task per start (Wh); null: infeasible"
    )
    mean_payload_wh: float | None = Field(description="mean over the feasible starts (Wh)")
    feasible: str = Field(examples=["3 of 3"])


class PaperFigures(Model):
    case: str = Field(examples=["case 1 (paper, Fig. 5)"])
    payload_wh: dict[str, float | None] = Field(description="the paper's mean payload energy per platform (Wh)")
    reductions_pct: dict[str, float]


class ComparisonReport(Model):
    """The paper's comparison table for these inputs, as `harp compare --report` prints it."""

    platforms: dict[str, PlatformSummary]
    reductions_pct: dict[str, float] = Field(description="HARP's reduction against each feasible baseline (%)")
    preset: str = Field(examples=["default"])
    paper: PaperFigures | None = Field(description="the paper's figures where the goal and starts are its case")


class CompareRead(Model):
    map_id: int
    goal: list[float]
    starts: list[list[float]]
    platforms: list[PlanRead] = Field(description="harp, monolithic, aerial, ground: each stored as a plan")
    report: ComparisonReport


# -- exports ----------------------------------------------------------------------------------------------

TableName = Literal[
    "maps",
    "plans",
    "missions",
    "segment_executions",
    "events",
    "telemetry",
    "interventions",
    "alerts",
    "docking_attempts",
    "mission_metrics",
]
STREAM_DOC = {
    200: {
        "content": {"text/csv": {}, "application/x-ndjson": {}, "application/octet-stream": {}},
        "description": "the export, streamed",
    }
}


MAX_VERTICES = 1000
"""Most vertices of a survey polygon: a field outline, not a coastline."""


class SurveyRequest(BaseModel):
    """A lawn-mower survey for the scout: the area as map-frame metres of a stored map, or as WGS84 lon/lat."""

    map_id: int | None = Field(None, description="Map whose geo origin and frame the polygon is in.")
    polygon_m: list[tuple[float, float]] | None = Field(
        None, min_length=3, max_length=MAX_VERTICES, description="Vertices (x, y) in the map frame (m)."
    )
    polygon_lonlat: list[tuple[float, float]] | None = Field(
        None, min_length=3, max_length=MAX_VERTICES, description="Vertices (lon, lat) in WGS84 (deg)."
    )
    overlap: float = Field(0.3, ge=0, lt=1, description="Share of the swath adjacent lines share.")
    altitude_m: float | None = Field(None, gt=0, description="Altitude above ground (m); or give line_spacing_m.")
    line_spacing_m: float | None = Field(None, gt=0, description="Distance between lines (m); or give altitude_m.")
    angle_deg: float | None = Field(
        None, description="Line direction, counter-clockwise from east (default: longest edge)."
    )
    speed_mps: float = Field(2.0, gt=0, le=20, description="Survey speed (m/s).")
    home_m: tuple[float, float, float] | None = Field(None, description="Takeoff and landing point (map frame, m).")
    raise_altitude: bool = Field(
        False,
        description="with map_id: when the altitude is too low for what stands under the lines, fly the same "
        "lines higher instead of refusing (422)",
    )

    @model_validator(mode="after")
    def _one_polygon(self) -> SurveyRequest:
        if (self.polygon_m is None) == (self.polygon_lonlat is None):
            raise ValueError("give polygon_m (with map_id) or polygon_lonlat, exactly one")
        if self.polygon_m is not None and self.map_id is None:
            raise ValueError("polygon_m is in a map's frame: give its map_id")
        if self.altitude_m is not None and self.line_spacing_m is not None:
            raise ValueError("give altitude_m or line_spacing_m, not both: the overlap sets the other")
        if self.polygon_lonlat is not None and not all(
            -180 <= lon <= 180 and -90 <= lat <= 90 for lon, lat in self.polygon_lonlat
        ):
            raise ValueError("polygon_lonlat vertices must be (lon, lat) with lon in [-180, 180], lat in [-90, 90]")
        return self


MissionRead.model_rebuild()  # it names ReplanBody, defined further down
