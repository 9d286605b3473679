"""Bodies of the viewer API (``/api/v1/viewer``): what the 3-D view shows, its layers, terrain picking."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

LayerToggle = Literal[
    "cloud", "terrain", "surface", "fence", "basemap", "grid", "cost_to_go_ground", "cost_to_go_air", "routes",
    "trails", "labels",
]  # fmt: skip


class _Model(BaseModel):
    model_config = ConfigDict(allow_inf_nan=False, extra="forbid")


class ViewerShow(_Model):
    """What to show: a mission (with its plan and map), else a plan (with its map), else a map."""

    map_id: int | None = Field(None, ge=1, le=2**31 - 1, examples=[1])
    plan_id: int | None = Field(None, ge=1, le=2**31 - 1, examples=[3])
    mission_id: int | None = Field(None, ge=1, le=2**31 - 1, examples=[None])
    follow_missions: bool | None = Field(
        None, description="switch to any mission that starts sending telemetry (default: on unless a mission is named)"
    )
    layers: dict[LayerToggle, bool] = Field(default_factory=dict, examples=[{"cloud": False}])


class ViewerReplay(_Model):
    """A moment of a finished mission to show: the team then, its trails up to then, the command running."""

    mission_id: int = Field(ge=1, le=2**31 - 1, examples=[4])
    t_s: float = Field(ge=0, le=1e7, examples=[42.5], description="mission time (s)")


class ViewerPick(_Model):
    target: Literal["goal", "start", "fence"] | None = Field(
        examples=["start"], description="what the next click on the terrain sets; null turns picking off"
    )


class PickRead(_Model):
    type: Literal["pick"] = "pick"
    target: Literal["goal", "start", "fence"]
    x: float
    y: float
    z: float


class ViewerRead(_Model):
    map_id: int | None
    plan_id: int | None
    mission_id: int | None
    follow_missions: bool
    routes: int = Field(description="routes of the plan drawn")
    layers: dict[str, bool] = Field(examples=[{"cloud": True, "cost_to_go_air": True}])
    pick_target: Literal["goal", "start", "fence"] | None
    last_pick: PickRead | None
    live_updates: int = Field(description="module-pose updates drawn since start")
    live_rate_hz: float = Field(description="module-pose updates per second over the last 2 s")
    clients: int = Field(description="browsers connected to the view")
    replay_t_s: float | None = Field(None, description="the replayed frame's mission time (s), after a replay request")


class ViewerPalette(_Model):
    """The 3-D view's colours (``#rrggbb``), for legends and route chips on the page."""

    routes: list[str] = Field(description="one per start, in order; start k takes routes[k % len]")
    cost_to_go: list[str] = Field(description="stops from V = 0 (low energy to go) to the layer's maximum")
    infeasible: str = Field(description="states with no route to the goal")
    elevation: list[str] = Field(description="stops from low to high ground (2nd to 98th percentile)")
    goal: str
