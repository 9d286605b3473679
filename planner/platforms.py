"""The four platforms compared on one map and goal, and the parameter set each plans with.

- ``harp``: the reconfigurable team. Assembled ground travel (four rovers carrying the payload) and
  disassembled formation flight, with undock + takeoff and landing + dock transitions.
- ``monolithic``: one fly-drive vehicle carrying the task hardware, with the assembled footprint: one
  drivetrain, takeoff and landing but no docking. The paper gives no mass for it; ours is 10.5 kg (the
  payload module plus one rover's tracks and propulsion, +20 % for one frame), which on case 1 gives the
  paper's 27.1 %; its flight powers are the payload module's scaled by the paper's law ``P_k(m)``.
- ``aerial``: the payload module (5.1 kg, its own powers) flies the whole way: it takes off at the start
  and lands at the goal.
- ``ground``: the assembled vehicle on the ground only.

A platform's parameters are a :class:`PlatformParams`: its :class:`~planner.energy.EnergyParams`, its
:class:`LatticeParams` (geometry, attitude limits, flight-leg rules, allowed modes), how the team flies and
drives (:mod:`planner.manoeuvres`) and the :class:`CostTerms` beyond the appendix (a preset chooses them).
Every plan records them. :func:`platform_params` applies user overrides (a dict, or a JSON file via
:func:`load_overrides`) to a platform's defaults; unknown keys are rejected naming them.

:class:`PlatformModel` prices each kind of lattice edge for a platform, per module (one rover, the
payload...) and for the team, with the functions of :mod:`planner.energy`.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner import energy as en
from planner import manoeuvres
from planner.energy import EnergyParams
from planner.errors import InputError, overridden
from planner.manoeuvres import DriveParams, FlightParams

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
PLATFORMS: tuple[str, ...] = ("harp", "monolithic", "aerial", "ground")
MODES: tuple[str, ...] = ("ground", "air")
SECTIONS: tuple[str, ...] = ("energy", "lattice", "flight", "drive", "terms")
"""Sections of a parameter-override object."""


RISE_KNOTS_M = (0.5, 0.6, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 32.0, 64.0, 128.0)
"""Rises (m) of a site's flight altitude over the plain cruise height at which the team's gathered climb and
descent are priced as flown (those where it gathers); linear between, and on beyond the last."""
MAX_LEGS = 16
"""Largest cap on flight legs: each allowed leg adds a copy of the whole lattice to the search."""
LATTICE_BOUNDS = {
    "vehicle_length_m": 20.0,
    "vehicle_width_m": 20.0,
    "rover_size_m": 10.0,
    "payload_size_m": 10.0,
    "landing_tolerance_m": 5.0,
    "min_flight_leg_m": 1000.0,
    "ceiling_m": 10_000.0,
}
"""Largest geometry accepted (m): a footprint's cells grow with its area, and these are far beyond any team."""


@dataclass(frozen=True)
class LatticeParams:
    """Geometry and rules of the hybrid lattice. Paper values are marked "paper"; others give a reason."""

    vehicle_length_m: float = 1.41
    """Paper: the assembled system measures 141 x 137 cm; length is taken along the direction of travel."""
    vehicle_width_m: float = 1.37
    """Paper: the assembled system measures 141 x 137 cm."""
    rover_size_m: float = 0.50
    """Paper: a rover measures 50 x 50 cm; the four rovers at the corners are the vehicle's support points."""
    payload_size_m: float = 0.90
    """Paper: the payload module measures 90 x 90 cm (the aerial platform's landing footprint)."""
    max_pitch_deg: float = 20.0
    """Steepest grade along travel: the map's drivable slope (grip and 85 rpm motor torque)."""
    max_roll_deg: float = 15.0
    """Side slope limit: keeps the drill near vertical and the tracks from slipping sideways."""
    landing_tolerance_m: float = 0.10
    """Paper: the landing guides tolerate 10 cm of lateral error, so a transition needs that margin free."""
    min_flight_leg_m: float = 1.5
    """A hop shorter than the vehicle's 1.41 m length cannot clear what blocked it; 0 disables the rule."""
    max_flight_legs: int | None = None
    """Optional cap on the number of flight legs of a route (None: no cap)."""
    allowed_modes: tuple[str, ...] = MODES
    """Modes the platform may use: ``ground`` (assembled travel), ``air`` (flight)."""
    ceiling_m: float = 120.0
    """Highest flight above ground (m): 120 m (400 ft), the common legal limit; cells needing more are no-fly."""

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name in ("max_flight_legs", "allowed_modes"):
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InputError(f"lattice parameter {f.name} must be a finite number, got {value!r}")
            if value < 0 or (value == 0 and f.name not in ("min_flight_leg_m", "landing_tolerance_m")):
                raise InputError(f"lattice parameter {f.name} must be > 0, got {value!r}")
        for name in ("max_pitch_deg", "max_roll_deg"):
            if getattr(self, name) >= 90:
                raise InputError(f"lattice parameter {name} must be below 90 degrees, got {getattr(self, name)}")
        for name, most in LATTICE_BOUNDS.items():
            if getattr(self, name) > most:
                raise InputError(f"lattice parameter {name} must be at most {most}, got {getattr(self, name)!r}")
        legs = self.max_flight_legs
        if legs is not None and (isinstance(legs, bool) or not isinstance(legs, int) or not 0 <= legs <= MAX_LEGS):
            raise InputError(
                f"lattice parameter max_flight_legs must be null or an integer in 0..{MAX_LEGS}, got {legs!r}"
            )
        modes = self.allowed_modes
        if isinstance(modes, str) or not modes or any(m not in MODES for m in modes) or len(set(modes)) != len(modes):
            raise InputError(f"lattice parameter allowed_modes must list distinct modes of {MODES}, got {modes!r}")

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["allowed_modes"] = list(self.allowed_modes)
        return data

    def with_overrides(self, data: dict[str, Any]) -> LatticeParams:
        """A copy with the values in ``data`` replaced; unknown keys raise :class:`InputError` naming them."""
        if not isinstance(data, dict):
            raise InputError(f"lattice parameters must be a JSON object, got {type(data).__name__}")
        known = {f.name for f in fields(self)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"unknown lattice parameter(s): {', '.join(unknown)}")
        data = dict(data)
        if isinstance(data.get("allowed_modes"), list):
            data["allowed_modes"] = tuple(data["allowed_modes"])
        return replace(self, **data)


@dataclass(frozen=True)
class CostTerms:
    """Terms the planner prices beyond the paper's appendix: ours, all on by default; the ``paper`` preset
    turns every one off, leaving the appendix's ground, aerial and transition energies."""

    carried_payload_electronics: bool = True
    """The payload's electronics while the rovers carry it (the appendix prices the rovers' 4 dE_g only)."""
    turns: bool = True
    """Skid-steer turning in place by the ground formula (the appendix prices path length only)."""
    leg_acceleration: bool = True
    """Each flight leg's acceleration and braking at cruise power (the appendix prices cruise only)."""
    drive_stops: bool = True
    """The path follower's slow-down at the end of a drive before an undock."""
    climbs: bool = True
    """A leg's climbs and descents over what stands below it, at takeoff and landing power, and the climb or
    descent at a transition site near something tall (the appendix prices level cruise)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            if not isinstance(getattr(self, f.name), bool):
                raise InputError(f"cost term {f.name} must be true or false, got {getattr(self, f.name)!r}")

    def with_overrides(self, data: dict[str, Any]) -> CostTerms:
        """A copy with the values in ``data`` replaced; unknown keys raise :class:`InputError` naming them."""
        return overridden(self, data, "cost term")


PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "paper": {"terms": {f.name: False for f in fields(CostTerms)}},
}
"""Named starting points of the parameters, chosen with ``{"preset": name}`` in the overrides: ``default``
(the paper's terms and ours, as the simulated team flies) and ``paper`` (the appendix's terms only)."""


@dataclass(frozen=True)
class PlatformParams:
    """Everything a platform plans with; ``to_dict`` is what a plan records.

    ``flight`` and ``drive`` are how the team flies and drives (:mod:`planner.manoeuvres`): the plan times
    undock, dock, flight legs and drives with them, and the simulated team of a mission uses the same values.
    """

    platform: str
    energy: EnergyParams
    lattice: LatticeParams
    flight: FlightParams = field(default_factory=FlightParams)
    drive: DriveParams = field(default_factory=DriveParams)
    terms: CostTerms = field(default_factory=CostTerms)
    preset: str = "default"

    def to_dict(self) -> dict[str, Any]:
        return {
            "platform": self.platform,
            "preset": self.preset,
            "energy": self.energy.to_dict(),
            "lattice": self.lattice.to_dict(),
            "flight": asdict(self.flight),
            "drive": asdict(self.drive),
            "terms": asdict(self.terms),
        }


_DEFAULT_MODES = {"harp": MODES, "monolithic": MODES, "aerial": ("air",), "ground": ("ground",)}


def default_platform_params(platform: str) -> PlatformParams:
    """The defaults of ``platform``: paper energy parameters, and the platform's allowed modes."""
    check_platform(platform)
    return PlatformParams(platform, EnergyParams(), LatticeParams(allowed_modes=_DEFAULT_MODES[platform]))


def check_platform(platform: str) -> None:
    if platform not in PLATFORMS:
        raise InputError(f"unknown platform {platform!r}; choose one of {', '.join(PLATFORMS)}")


def platform_params(platform: str, overrides: dict[str, Any] | None = None) -> PlatformParams:
    """``platform``'s defaults with ``overrides`` applied.

    ``overrides`` is ``{"energy": {...}, "lattice": {...}, "flight": {...}, "drive": {...}}`` (every platform),
    optionally with per-platform sections ``{"aerial": {"energy": {...}, "lattice": {...}}}`` applied after it.
    """
    params = default_platform_params(platform)
    if not overrides:
        return params
    if not isinstance(overrides, dict):
        raise InputError(f"parameter overrides must be a JSON object, got {type(overrides).__name__}")
    unknown = sorted(set(overrides) - {*SECTIONS, *PLATFORMS, "preset"})
    if unknown:
        raise InputError(
            f"unknown parameter section(s): {', '.join(unknown)}; use preset, energy, lattice, flight, drive, terms "
            "or a platform name"
        )
    preset = overrides.get("preset", "default")
    if preset not in PRESETS:
        raise InputError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    params = replace(params, preset=preset)
    for section in (PRESETS[preset], overrides, overrides.get(platform) or {}):
        params = _apply_section(params, section, where=platform if section is overrides.get(platform) else None)
    return params


def _apply_section(params: PlatformParams, section: dict[str, Any], where: str | None) -> PlatformParams:
    if not isinstance(section, dict):
        raise InputError(f"parameter section {where} must be a JSON object")
    if where is not None:
        unknown = sorted(set(section) - set(SECTIONS))
        if unknown:
            raise InputError(f"unknown parameter section(s) in {where}: {', '.join(unknown)}")
    energy, lattice, flight, drive, terms = params.energy, params.lattice, params.flight, params.drive, params.terms
    try:
        if "energy" in section:
            energy = energy.with_overrides(section["energy"])
        if "lattice" in section:
            lattice = lattice.with_overrides(section["lattice"])
        if "flight" in section:
            flight = flight.with_overrides(section["flight"])
        if "drive" in section:
            drive = drive.with_overrides(section["drive"])
        if "terms" in section:
            terms = terms.with_overrides(section["terms"])
    except TypeError as exc:
        raise InputError(f"bad parameter value: {exc}") from None
    return replace(params, energy=energy, lattice=lattice, flight=flight, drive=drive, terms=terms)


def recorded_params(data: dict[str, Any]) -> PlatformParams:
    """The parameters a plan recorded (:meth:`PlatformParams.to_dict`). A plan of an older version may lack
    a section or hold a key this version dropped: the defaults fill in, the dropped keys are ignored."""

    def known(cls: type, section: Any) -> dict[str, Any]:
        names = {f.name for f in fields(cls)}
        return {k: v for k, v in (section or {}).items() if k in names}

    lattice = known(LatticeParams, data.get("lattice"))
    if isinstance(lattice.get("allowed_modes"), list):
        lattice["allowed_modes"] = tuple(lattice["allowed_modes"])
    return PlatformParams(
        str(data.get("platform", "harp")),
        EnergyParams(**known(EnergyParams, data.get("energy"))),
        LatticeParams(**lattice),
        FlightParams(**known(FlightParams, data.get("flight"))),
        DriveParams(**known(DriveParams, data.get("drive"))),
    )


def load_overrides(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a parameter-override JSON file (see :func:`platform_params` for its shape)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"cannot read parameter file {path}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"parameter file {path} is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"parameter file {path} must hold a JSON object")
    return data


@dataclass(frozen=True)
class EdgeEnergy:
    """Energy (Wh) of an edge: the whole team's and one module of each kind's (``modules``)."""

    team_wh: FloatArray
    modules: dict[str, FloatArray]
    payload_key: str

    @property
    def payload_wh(self) -> FloatArray:
        """The payload module's energy (the monolithic vehicle carries its payload: all of its energy)."""
        return self.modules[self.payload_key]


@dataclass(frozen=True)
class PlatformModel:
    """Edge prices of one platform. Arrays broadcast; lengths in m, angles in rad, energies in Wh."""

    params: PlatformParams

    @property
    def name(self) -> str:
        return self.params.platform

    @property
    def energy(self) -> EnergyParams:
        return self.params.energy

    @property
    def lattice(self) -> LatticeParams:
        return self.params.lattice

    @property
    def modules(self) -> dict[str, int]:
        """Module kinds of the platform and how many of each."""
        if self.name == "monolithic":
            return {"monolithic": 1}
        if self.name == "aerial":
            return {"payload": 1}
        return {"rover": self.energy.n_rovers, "payload": 1}

    @property
    def payload_key(self) -> str:
        return "monolithic" if self.name == "monolithic" else "payload"

    @property
    def drive_speed_m_s(self) -> float:
        """v (m/s) of the ground formulas: the follower's speed (:meth:`DriveParams.speed_m_s`)."""
        return self.params.drive.speed_m_s(self.energy)

    @property
    def footprint_m(self) -> tuple[float, float]:
        """(length, width) (m) of what stands on the ground: the assembled vehicle, or the payload alone."""
        if self.name == "aerial":
            return (self.lattice.payload_size_m, self.lattice.payload_size_m)
        return (self.lattice.vehicle_length_m, self.lattice.vehicle_width_m)

    @property
    def flight_reach_m(self) -> float:
        """How far (m) the flying platform's bodies reach from its centre: for the team, a rover's far corner in
        the flight formation (the docking geometry scaled by ``formation_spread``); the payload's or the
        monolithic's own half-diagonal otherwise."""
        lat = self.lattice
        if self.name == "aerial":
            return lat.payload_size_m * math.sqrt(0.5)
        if self.name == "monolithic":
            return math.hypot(lat.vehicle_length_m, lat.vehicle_width_m) / 2
        offset = math.hypot(lat.vehicle_length_m - lat.rover_size_m, lat.vehicle_width_m - lat.rover_size_m) / 2
        rover_far = self.params.flight.formation_spread * offset + lat.rover_size_m * math.sqrt(0.5)
        return max(rover_far, lat.payload_size_m * math.sqrt(0.5))

    @property
    def drives(self) -> bool:
        return "ground" in self.lattice.allowed_modes

    @property
    def flies(self) -> bool:
        return "air" in self.lattice.allowed_modes

    @property
    def lands_only_at_goal(self) -> bool:
        """The aerial platform's payload lands once, at the goal; the others may land wherever it is safe."""
        return self.name == "aerial"

    def _edge(self, team: ArrayLike, modules: Mapping[str, ArrayLike]) -> EdgeEnergy:
        return EdgeEnergy(
            np.asarray(team, np.float64),
            {k: np.asarray(v, np.float64) for k, v in modules.items()},
            self.payload_key,
        )

    def ground_move(self, length_m: ArrayLike, roughness_m: ArrayLike, grade_rad: ArrayLike) -> EdgeEnergy:
        """Driving ``length_m`` (along the surface) on ``roughness_m`` at ``grade_rad``.

        Team: the appendix's ``4 dE_g`` plus the carried payload's electronics; monolithic: one drivetrain
        of its own mass and electronics.
        """
        p, v = self.energy, self.drive_speed_m_s
        if self.name == "monolithic":
            e = en.ground_energy_wh(
                length_m, roughness_m, grade_rad, p, load_mass_kg=p.monolithic_mass_kg,
                electronics_w=p.monolithic_electronics_w, speed_m_s=v,
            )  # fmt: skip
            return self._edge(e, {"monolithic": e})
        rover = en.ground_energy_wh(length_m, roughness_m, grade_rad, p, speed_m_s=v)
        payload = en.carried_payload_energy_wh(length_m, p, v) * self.params.terms.carried_payload_electronics
        # n_rovers * dE_g is en.assembled_ground_energy_wh, bit for bit, without computing dE_g twice.
        return self._edge(p.n_rovers * rover + payload, {"rover": rover, "payload": payload})

    def turn(self, angle_rad: ArrayLike) -> EdgeEnergy:
        """Turning in place by ``angle_rad`` (the payload, carried, spends its electronics meanwhile)."""
        p, v = self.energy, self.drive_speed_m_s
        if not self.params.terms.turns:
            zero = np.zeros_like(np.asarray(angle_rad, np.float64))
            return self._edge(zero, dict.fromkeys(self.modules, zero))
        if self.name == "monolithic":
            e = en.turn_energy_wh(
                angle_rad, p, load_mass_kg=p.monolithic_mass_kg, electronics_w=p.monolithic_electronics_w, speed_m_s=v
            )
            return self._edge(e, {"monolithic": e})
        rover = en.turn_energy_wh(angle_rad, p, speed_m_s=v)
        arc = p.turn_radius_m * np.abs(np.asarray(angle_rad, np.float64))
        payload = en.carried_payload_energy_wh(arc, p, v) * self.params.terms.carried_payload_electronics
        return self._edge(p.n_rovers * rover + payload, {"rover": rover, "payload": payload})

    def stop(self) -> EdgeEnergy:
        """The end of a drive before an undock: the follower's slow-down (:meth:`DriveParams.stop_s`) at
        electronics power (nothing for a platform that does not drive). A route's last drive stops at the
        goal too; that stop is the same for every route and left out, so that V is 0 at the goal."""
        stops = self.drives and self.params.terms.drive_stops
        h = self.params.drive.stop_s(self.energy) / en.SECONDS_PER_HOUR if stops else 0.0
        modules = {name: self.energy.module(name).electronics_w * h for name in self.modules}
        return self._edge(sum(n * modules[name] for name, n in self.modules.items()), modules)

    def air(self, length_m: ArrayLike) -> EdgeEnergy:
        """Flying ``length_m``: the appendix's ``[4 P_cr(m_r) + P_cr(m_p)] d / (3600 v_a)`` for the team."""
        p = self.energy
        if self.name == "monolithic":
            e = en.flight_energy_wh(length_m, p, "monolithic")
            return self._edge(e, {"monolithic": e})
        payload = en.flight_energy_wh(length_m, p, "payload")
        if self.name == "aerial":
            return self._edge(payload, {"payload": payload})
        rover = en.flight_energy_wh(length_m, p, "rover")
        return self._edge(en.aerial_edge_energy_wh(length_m, p), {"rover": rover, "payload": payload})

    def _vertical(self, height_m: ArrayLike, phase: str, rate_m_s: float) -> EdgeEnergy:
        """Every flying module in ``phase`` for ``height_m / rate_m_s`` seconds (0 with the climbs term off)."""
        hours = np.asarray(height_m, np.float64) / rate_m_s / en.SECONDS_PER_HOUR * self.params.terms.climbs
        modules = {name: en.flight_power_w(self.energy, name, phase) * hours for name in self.modules}
        return self._edge(sum(n * modules[name] for name, n in self.modules.items()), modules)

    def climb(self, height_m: ArrayLike) -> EdgeEnergy:
        """Climbing ``height_m`` (m, >= 0) in flight: takeoff power at ``climb_rate_m_s``, every module."""
        return self._vertical(height_m, "takeoff", self.energy.climb_rate_m_s)

    def descend(self, height_m: ArrayLike) -> EdgeEnergy:
        """Descending ``height_m`` (m, >= 0) in flight: landing power at ``descent_rate_m_s``, every module."""
        return self._vertical(height_m, "landing", self.energy.descent_rate_m_s)

    def air_profile(self, length_m: ArrayLike, rise_m: ArrayLike) -> EdgeEnergy:
        """Flying ``length_m`` while the altitude changes by ``rise_m`` (m, up > 0), every module together.

        As the simulated team flies a leg: it cruises at ``v_a`` and climbs or descends meanwhile, no faster
        than ``climb_rate_m_s`` or ``descent_rate_m_s``, so the step lasts ``t = max(length / v_a, t_v)``; a
        module draws its takeoff (landing) power over the step when its vertical speed exceeds
        :data:`~planner.energy.PHASE_SPEED_FRACTION` of that rate, else cruise power. With the climbs term
        off, or a level step, it is :meth:`air`.
        """
        seconds, phase = self._profile_timing(length_m, rise_m)
        modules = {name: np.take(self._phase_powers_w(name), phase) * seconds / en.SECONDS_PER_HOUR
                   for name in self.modules}  # fmt: skip
        return self._edge(sum(n * modules[name] for name, n in self.modules.items()), modules)

    def air_profile_team_wh(self, length_m: ArrayLike, rise_m: ArrayLike) -> FloatArray:
        """The team's energy (Wh) of :meth:`air_profile`, without the per-module arrays (the lattice prices every
        air step of a map with it)."""
        seconds, climbing, descending = self._profile_parts(length_m, rise_m)
        team_w = np.sum([n * self._phase_powers_w(name) for name, n in self.modules.items()], axis=0)
        cruise_w, takeoff_w, landing_w = (float(w) for w in team_w)
        energy = np.where(climbing, takeoff_w, np.where(descending, landing_w, cruise_w))
        energy *= seconds / en.SECONDS_PER_HOUR
        return np.asarray(energy, np.float64)

    def _phase_powers_w(self, module: str) -> FloatArray:
        """A module's cruise, takeoff and landing power (W), in the phase order of :meth:`_profile_timing`."""
        return np.array([float(en.flight_power_w(self.energy, module, k)) for k in ("cruise", "takeoff", "landing")])

    def _profile_timing(self, length_m: ArrayLike, rise_m: ArrayLike) -> tuple[FloatArray, NDArray[np.intp]]:
        """Seconds of air steps and their phase (0 cruise, 1 takeoff, 2 landing): see :meth:`air_profile`."""
        seconds, climbing, descending = self._profile_parts(length_m, rise_m)
        return seconds, np.where(climbing, 1, np.where(descending, 2, 0)).astype(np.intp)

    def _profile_parts(self, length_m: ArrayLike, rise_m: ArrayLike) -> tuple[FloatArray, BoolArray, BoolArray]:
        """Seconds of air steps, and whether each climbs (descends) fast enough to draw takeoff (landing) power.

        A climb is no faster than its rate, so its vertical speed passes ``f`` times the rate exactly when the
        rise passes ``f`` times what the rate climbs in the cruise time: no division by the step's time. NaN
        rises give NaN seconds, neither climbing nor descending."""
        p = self.energy
        cruise_s = np.asarray(length_m, np.float64) / p.air_speed_m_s
        rise = np.asarray(rise_m, np.float64) * self.params.terms.climbs
        f = en.PHASE_SPEED_FRACTION
        with np.errstate(invalid="ignore"):
            seconds = np.maximum(np.maximum(rise / p.climb_rate_m_s, -rise / p.descent_rate_m_s), cruise_s)
            return seconds, rise > f * p.climb_rate_m_s * cruise_s, -rise > f * p.descent_rate_m_s * cruise_s

    def departure(self, length_m: ArrayLike) -> EdgeEnergy:
        """The first ``length_m`` of a flight leg: :meth:`air` plus the leg's acceleration and braking
        (:func:`~planner.manoeuvres.leg_overhead_s` at cruise power), which every leg flies once."""
        p = self.energy
        extra_s = manoeuvres.leg_overhead_s(p, self.params.flight) if self.params.terms.leg_acceleration else 0.0
        extra_m = extra_s * p.air_speed_m_s
        return self.air(np.asarray(length_m, np.float64) + extra_m)

    def undock(self) -> EdgeEnergy:
        """Ground to air: undock + takeoff (harp), takeoff (monolithic, aerial)."""
        p = self.energy
        if self.name == "monolithic":
            e = en.takeoff_energy_wh(p, "monolithic")
            return self._edge(e, {"monolithic": e})
        if self.name == "aerial":
            e = en.takeoff_energy_wh(p, "payload")
            return self._edge(e, {"payload": e})
        t = manoeuvres.undock_energy(p, self.params.flight)
        return self._edge(t.team_wh, {"rover": t.rover_wh, "payload": t.payload_wh})

    def dock(self) -> EdgeEnergy:
        """Air to ground: landing + dock (harp), landing (monolithic, aerial)."""
        p = self.energy
        if self.name == "monolithic":
            e = en.landing_energy_wh(p, "monolithic", p.free_landing_align_s)
            return self._edge(e, {"monolithic": e})
        if self.name == "aerial":
            e = en.landing_energy_wh(p, "payload", p.free_landing_align_s)
            return self._edge(e, {"payload": e})
        t = manoeuvres.dock_energy(p, self.params.flight)
        return self._edge(t.team_wh, {"rover": t.rover_wh, "payload": t.payload_wh})

    def transition_rise(self, kind: str, rise_m: ArrayLike) -> EdgeEnergy:
        """What an ``undock`` or a ``dock`` costs beyond :meth:`undock` or :meth:`dock` at a site whose flight
        altitude stands ``rise_m`` (m) above the plain cruise height (something tall within the formation's
        reach); 0 with the climbs term off.

        A single body (monolithic, aerial) takes off to or lands from that altitude: :meth:`climb` or
        :meth:`descend` of the rise. The team spreads as it climbs, as on open ground, while the rise is
        small (its undock ends as the payload reaches the altitude; a dock's rovers come down as they
        align); above :func:`~planner.manoeuvres.gathers` it climbs or descends gathered over the site first
        (:func:`~planner.manoeuvres.gathered_timeline`), priced at :data:`RISE_KNOTS_M` and linear between.
        """
        if kind not in ("undock", "dock"):
            raise InputError(f"unknown transition {kind!r}; choose undock or dock")
        rise = np.asarray(rise_m, np.float64) * self.params.terms.climbs
        if self.name != "harp":
            return self.climb(rise) if kind == "undock" else self.descend(rise)
        flight = self.params.flight
        knots = [k for k in RISE_KNOTS_M if manoeuvres.gathers(flight, k)]
        timelines = [manoeuvres.gathered_timeline(self.energy, flight, k, kind) for k in knots]
        priced = [manoeuvres.timeline_energy(self.energy, t) for t in timelines]
        gathered = rise > manoeuvres.gather_above_m(flight)
        last = 1.0 / (knots[-1] - knots[-2])

        def extra(values: list[float]) -> FloatArray:
            inside = np.interp(rise, knots, values)
            beyond = np.maximum(rise - knots[-1], 0.0) * (values[-1] - values[-2]) * last
            return np.asarray(np.where(gathered, inside + beyond, 0.0), np.float64)

        rover, payload = extra([p.rover_wh for p in priced]), extra([p.payload_wh for p in priced])
        return self._edge(self.energy.n_rovers * rover + payload, {"rover": rover, "payload": payload})

    def dock_retry(self) -> tuple[float, float, float]:
        """``(expected retries, team Wh, payload Wh)`` of one docking retry: what :meth:`dock` prices on top of
        one attempt (zeros for platforms that land instead of docking)."""
        if self.name != "harp":
            return 0.0, 0.0, 0.0
        t = manoeuvres.dock_retry_energy(self.energy, self.params.flight)
        return manoeuvres.expected_dock_retries(self.energy), t.team_wh, t.payload_wh


def platform_model(platform: str, overrides: dict[str, Any] | None = None) -> PlatformModel:
    """The :class:`PlatformModel` of ``platform`` with ``overrides`` applied (see :func:`platform_params`)."""
    return PlatformModel(platform_params(platform, overrides))
