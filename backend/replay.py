"""A finished mission as it happened, from its stored telemetry and events: the team at any moment, the
trails up to it, the command running then, and the energy and autonomy-ratio curves.

:func:`load_replay` reads a mission once into arrays (frames x modules); every question after that is a
binary search on the frame times (:meth:`Replay.index_at`), so scrubbing costs the same at any moment of
a long mission. A module missing from a frame (its link was down) keeps its last report.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import String, cast, select
from sqlalchemy.orm import Session

from backend.errors import Conflict, NotFound
from backend.missions.alerts import alert_dict
from backend.missions.state import ACTIVE
from fleet.geometry import MODULES
from fleet.telemetry import ModuleTelemetry, TeamTelemetry
from storage.metrics import merge_intervals, stored_holds, stored_replans
from storage.models import AlertRecord, EventRecord, Intervention, MissionRecord, SegmentExecution, TelemetrySample

FloatArray = NDArray[np.float64]
MODES = ("assembled", "flying", "landed")


@dataclass(frozen=True)
class Replay:
    """A mission's stored telemetry as arrays: ``F`` frames (``t_s``, s) by ``M`` modules (``modules``)."""

    mission_id: int
    duration_s: float
    t_s: FloatArray
    modules: tuple[str, ...]
    position_m: FloatArray  # (F, M, 3)
    yaw_deg: FloatArray  # (F, M)
    battery_soc: FloatArray  # (F, M)
    energy_used_wh: FloatArray  # (F, M)
    mode: NDArray[np.int8]  # (F, M), index into MODES
    link_ok: NDArray[np.bool_]  # (F, M)
    locks: NDArray[np.int16]  # (F, M), bit k: lock k engaged
    events: list[dict[str, Any]]
    segments: list[dict[str, Any]]
    held: list[tuple[float, float]]
    """Spans taken over or held for an operator, merged where they overlap (as the mission's own AR merges
    them): what the autonomy ratio discounts."""
    replans: list[dict[str, Any]]
    alerts: list[dict[str, Any]] = field(default_factory=list)
    """The mission's alerts (``AlertRead``), oldest first: a replay shows those raised by its moment."""

    def index_at(self, t_s: float) -> int:
        """The last frame at or before ``t_s`` (the first before the first)."""
        return max(0, int(np.searchsorted(self.t_s, t_s, side="right")) - 1)

    def frame_at(self, t_s: float) -> TeamTelemetry:
        """The team as it reported itself at ``t_s``."""
        k = self.index_at(t_s)
        modules = []
        for j, name in enumerate(self.modules):
            bits = int(self.locks[k, j])
            count = 4 if name == "payload" else (1 if name.startswith("rover") else 0)
            modules.append(
                ModuleTelemetry(
                    module=name,
                    t_s=float(self.t_s[k]),
                    position_m=tuple(self.position_m[k, j].tolist()),
                    yaw_deg=float(self.yaw_deg[k, j]),
                    velocity_mps=(0.0, 0.0, 0.0),
                    mode=MODES[int(self.mode[k, j])],  # type: ignore[arg-type]
                    locks=tuple(bool(bits >> b & 1) for b in range(count)),
                    battery_soc=float(self.battery_soc[k, j]),
                    energy_used_wh=float(self.energy_used_wh[k, j]),
                    link="ok" if self.link_ok[k, j] else "lost",
                )
            )
        return TeamTelemetry(float(self.t_s[k]), tuple(modules))

    def paths_until(self, t_s: float, step_m: float = 0.05) -> dict[str, FloatArray]:
        """Each module's path up to ``t_s`` (``(K, 3)`` m), its points at least ``step_m`` apart."""
        k = self.index_at(t_s) + 1
        out = {}
        for j, name in enumerate(self.modules):
            p = self.position_m[:k, j]
            if len(p) > 1:  # a point each time the path has come another step_m (the last one always)
                along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
                keep = np.concatenate([[True], np.diff(np.floor(along / step_m)) > 0])
                keep[-1] = True
                p = p[keep]
            out[name] = p
        return out

    def command_at(self, t_s: float) -> int | None:
        """Index of the command running at ``t_s`` (the last one started by then), None before the first."""
        started = [s for s in self.segments if s["started_t_s"] <= t_s]
        return int(started[-1]["index"]) if started else None

    def autonomy_ratio(self) -> FloatArray:
        """``AR(t) = 1 - T_h(t) / t`` at every frame (1 at t = 0): the curve the page draws."""
        t = self.t_s
        held = np.zeros_like(t)
        for start, end in self.held:
            held += np.clip(np.minimum(t, end) - start, 0.0, None)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(t > 0, 1.0 - held / np.where(t > 0, t, 1.0), 1.0)

    def to_dict(self) -> dict[str, Any]:
        """The replay as the API sends it: columns, not rows (a 10-minute mission at 20 Hz is 12,000 frames)."""
        modules = {}
        for j, name in enumerate(self.modules):
            modules[name] = {
                "x_m": _col(self.position_m[:, j, 0]),
                "y_m": _col(self.position_m[:, j, 1]),
                "z_m": _col(self.position_m[:, j, 2]),
                "yaw_deg": _col(self.yaw_deg[:, j], 1),
                "battery_soc": _col(self.battery_soc[:, j], 4),
                "energy_used_wh": _col(self.energy_used_wh[:, j], 4),
                "mode": self.mode[:, j].tolist(),
                "link_ok": self.link_ok[:, j].tolist(),
                "locks": self.locks[:, j].tolist(),
            }
        team = [j for j, name in enumerate(self.modules) if name != "scout"]
        return {
            "mission_id": self.mission_id,
            "duration_s": self.duration_s,
            "modes": list(MODES),
            "t_s": _col(self.t_s),
            "modules": modules,
            "team_energy_wh": _col(self.energy_used_wh[:, team].sum(axis=1), 4),
            "autonomy_ratio": _col(self.autonomy_ratio(), 5),
            "events": self.events,
            "segments": self.segments,
            "held": [[round(a, 3), round(b, 3)] for a, b in self.held],
            "replans": self.replans,
            "alerts": self.alerts,
        }


def _col(values: FloatArray, digits: int = 3) -> list[float]:
    return np.round(values, digits).tolist()  # type: ignore[no-any-return]


def load_replay(session: Session, mission_id: int) -> Replay:
    """Read a finished mission's replay; :class:`NotFound`, or :class:`Conflict` for one still in progress
    (it is watched live) or with no telemetry."""
    mission = session.get(MissionRecord, mission_id)
    if mission is None:
        raise NotFound(f"mission {mission_id} not found")
    if mission.state in ACTIVE or mission.state == "created":
        raise Conflict(f"mission {mission_id} is {mission.state}: a replay is of a mission that has ended")
    s = TelemetrySample.__table__.c  # Core, not the ORM, and the locks as their JSON text: 72,000 rows in 0.2 s
    columns = [s.t_s, s.module, s.x_m, s.y_m, s.z_m, s.yaw_deg, s.battery_fraction, s.energy_used_wh, s.mode,
               s.link_ok, cast(s.locks, String)]  # fmt: skip
    query = select(*columns).where(s.mission_id == mission_id).order_by(s.t_s, s.id)
    rows = session.connection().execute(query).all()
    if not rows:
        raise Conflict(f"mission {mission_id} recorded no telemetry: there is nothing to replay")
    arrays = _frames(rows)
    duration = float(max(mission.mission_time_s, float(arrays["t_s"][-1])))
    held = stored_holds(session, mission_id)
    held += [(iv.started_t_s, iv.ended_t_s if iv.ended_t_s is not None else mission.mission_time_s)
             for iv in session.scalars(select(Intervention).where(Intervention.mission_id == mission_id))]  # fmt: skip
    return Replay(
        mission_id=mission_id,
        duration_s=duration,
        **arrays,
        events=_events(session, mission_id),
        segments=_segments(session, mission_id),
        held=merge_intervals(held, duration),
        replans=stored_replans(session, mission_id, with_time=True),
        alerts=[
            alert_dict(a)
            for a in session.scalars(
                select(AlertRecord).where(AlertRecord.mission_id == mission_id).order_by(AlertRecord.id)
            )
        ],
    )


def _frames(rows: list[Any]) -> dict[str, Any]:
    """Rows (in the order stored) to frame x module arrays; a module missing from a frame keeps its last."""
    cols = list(zip(*rows, strict=True))
    times, frame = np.unique(np.asarray(cols[0], dtype=np.float64), return_inverse=True)
    present = set(cols[1])
    names = tuple(m for m in MODULES if m in present) + tuple(sorted(present - set(MODULES)))
    column = {name: j for j, name in enumerate(names)}
    j = np.array([column[n] for n in cols[1]])
    f, m = len(times), len(names)
    seen = np.full((f, m), -1, dtype=np.int64)
    seen[frame, j] = np.arange(len(rows))
    filled = np.maximum.accumulate(seen, axis=0)  # each (frame, module): the latest row at or before it
    first = filled[np.argmax(filled >= 0, axis=0), np.arange(m)]
    idx = np.where(filled >= 0, filled, first[None, :]).ravel()  # before its first report: its first report

    def field(k: int, dtype: Any) -> NDArray[Any]:
        return np.asarray(cols[k], dtype=dtype)[idx].reshape(f, m)

    modes = {name: k for k, name in enumerate(MODES)}
    mode = np.array([modes.get(v, 0) for v in cols[8]], dtype=np.int8)[idx].reshape(f, m)
    masks = {text: _lock_bits(text) for text in set(cols[10])}  # a handful of distinct values
    bits = np.array([masks[text] for text in cols[10]], dtype=np.int16)
    return {
        "t_s": times,
        "modules": names,
        "position_m": np.stack([field(2, np.float64), field(3, np.float64), field(4, np.float64)], axis=-1),
        "yaw_deg": field(5, np.float64),
        "battery_soc": field(6, np.float64),
        "energy_used_wh": field(7, np.float64),
        "mode": mode,
        "link_ok": field(9, bool),
        "locks": bits[idx].reshape(f, m),
    }


def _lock_bits(text: str | None) -> int:
    """``[true, false, ...]`` (the stored JSON) as bits: bit k set when lock k is engaged."""
    values = json.loads(text) if text else None
    return sum(1 << b for b, v in enumerate(values or ()) if v)


def _events(session: Session, mission_id: int) -> list[dict[str, Any]]:
    query = select(EventRecord).where(EventRecord.mission_id == mission_id).order_by(EventRecord.t_s, EventRecord.id)
    return [
        {"t_s": round(e.t_s, 3), "kind": e.kind, "module": e.module, "data": e.data} for e in session.scalars(query)
    ]


def _segments(session: Session, mission_id: int) -> list[dict[str, Any]]:
    query = select(SegmentExecution).where(SegmentExecution.mission_id == mission_id).order_by(SegmentExecution.id)
    return [
        {
            "index": s.index,
            "kind": s.kind,
            "mode": s.mode,
            "state": s.state,
            "started_t_s": round(s.started_t_s, 3),
            "ended_t_s": None if s.ended_t_s is None else round(s.ended_t_s, 3),
        }
        for s in session.scalars(query)
    ]
