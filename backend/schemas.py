"""Pydantic models of every API body (kept apart from the ORM models). Field names follow `harp ... --json`."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

FiniteFloat = float  # finiteness is checked with allow_inf_nan=False on each model

LayerName = Literal[
    "elevation",
    "roughness",
    "slope",
    "count",
    "observed",
    "obstacle",
    "unsafe_landing",
    "cost_to_go_ground",
    "cost_to_go_air",
]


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
    observed_fraction: float = Field(examples=[0.996])
    obstacle_fraction: float = Field(examples=[0.178])
    unsafe_landing_fraction: float = Field(examples=[0.182])
    elevation: ElevationRange
    geo_origin: GeoOriginBody | None = None
    params: dict[str, Any] = Field(description="terrain parameters the map was built with")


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
    status: Literal["ok"] = "ok"
    database: str = Field(examples=["sqlite"])
    version: str = Field(examples=["0.1.0"])
