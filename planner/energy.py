"""Energy model of the HARP team (paper, Appendix "Air-Ground Planning Cost Model").

Every energy is in watt-hours (Wh), power in watts (W), mass in kg, length in m, time in s, angles in rad.

The appendix formulas, exactly:

- per-rover load ``m_l = m_r + m_p / 4`` (:meth:`EnergyParams.rover_load_kg`);
- rolling resistance ``C_rr = C_0 + k_r r`` (:func:`rolling_resistance`);
- traction ``F_tr = max(0, m_l g (C_rr cos a + sin a))`` (:func:`traction_force_n`);
- ground energy ``dE_g = (P_e + F_tr v / eta) dl / v / 3600`` (:func:`ground_energy_wh`), assembled ground
  cost ``4 dE_g`` (:func:`assembled_ground_energy_wh`);
- flight power ``P_k(m) = P_k,ref [f_0 + (1 - f_0)(m / m_ref)^(3/2)]`` for ``k`` in takeoff, cruise, landing
  (:func:`flight_power_w`);
- aerial edge ``[4 P_cr(m_r) + P_cr(m_p)] d / (3600 v_a)`` (:func:`aerial_edge_energy_wh`);
- transition energies for takeoff, landing, docking and undocking: phase power times phase duration, the
  durations as the team flies them (:mod:`planner.manoeuvres`).

The appendix leaves open how takeoff, landing, docking and turning are priced; this module and
:mod:`planner.manoeuvres` price them with the same ingredients (phase power times phase duration,
electronics power times time, the ground formula with a skid-steer resistance) and say so at each function.
The carried payload's electronics (its only draw when it rides on the rovers) are priced by
:func:`carried_payload_energy_wh`; the planner adds them to the appendix's ``4 dE_g`` so that team energy
is the sum over all modules.

Parameters live in one frozen dataclass, :class:`EnergyParams`: paper values where the paper gives them,
otherwise documented plausible values (each field's docstring gives the one-line reason). Override any
of them with :meth:`EnergyParams.from_dict` / :meth:`EnergyParams.with_overrides` (unknown keys are
rejected) or :func:`load_energy_params` (a JSON file).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.errors import InputError, check_numbers, overridden

FloatArray = NDArray[np.float64]
ModuleName = Literal["rover", "payload", "scout", "monolithic"]
FlightPhase = Literal["takeoff", "cruise", "landing"]

MODULES: tuple[str, ...] = ("rover", "payload", "scout", "monolithic")
FLIGHT_PHASES: tuple[str, ...] = ("takeoff", "cruise", "landing")
SECONDS_PER_HOUR = 3600.0
PHASE_SPEED_FRACTION = 0.25
"""A flying module climbing (descending) faster than this share of its climb (descent) rate draws its takeoff
(landing) power, else its cruise power: the simulated team's test, which the plan prices by too."""


@dataclass(frozen=True)
class EnergyParams:
    """All numbers of the energy model. Paper values are marked "paper"; every other value gives its reason.

    Flight powers ``*_power_w`` are the module's electrical power in that phase at its reference mass
    ``*_reference_mass_kg``; :func:`flight_power_w` scales them to another mass.
    """

    # --- masses and team -------------------------------------------------------------------------------
    rover_mass_kg: float = 3.7
    """Paper: each rover weighs 3.7 kg."""
    payload_mass_kg: float = 5.1
    """Paper: the payload module (with its drill) weighs 5.1 kg."""
    scout_mass_kg: float = 1.85
    """Paper: the scout's takeoff mass is 1.85 kg."""
    monolithic_mass_kg: float = 10.5
    """Ours (paper gives none): payload module plus one rover's tracks and propulsion, +20 % for one frame."""
    n_rovers: int = 4
    """Paper: four rovers carry one payload module."""
    gravity_m_s2: float = 9.81
    """Standard gravity."""

    # --- ground locomotion -----------------------------------------------------------------------------
    rolling_resistance_c0: float = 0.08
    """C_0: tracked vehicles on firm soil or short grass show rolling resistance of 0.05-0.10."""
    rolling_resistance_k_r: float = 1.0
    """k_r (1/m): a cell as rough as the 5 cm landing limit adds 0.05 to C_rr, as loose gravel does."""
    drivetrain_efficiency: float = 0.5
    """eta: a 90:1 spur-geared DC motor (~60 %) times rubber-track losses (~85 %)."""
    track_rpm: float = 85.0
    """Paper: the JGB37-520R90-12 track motors are rated at 85 rpm."""
    sprocket_radius_m: float = 0.028
    """Drive-sprocket pitch radius that fits the 24 cm tall track module; gives 0.25 m/s at 85 rpm."""
    track_spacing_m: float = 0.558
    """Paper: track centre-to-centre spacing of a rover (used by the fleet's left/right track split)."""
    ground_clearance_m: float = 0.114
    """Paper: ground clearance of a rover (the terrain map's obstacle height uses it)."""
    rover_electronics_w: float = 10.5
    """P_e of a rover: Orange Pi 5 Max (~6 W), Pixhawk 6C Mini + RTK-GPS (~1.5 W), a 12-V lock (~3 W)."""
    payload_electronics_w: float = 8.0
    """Payload electronics: Orange Pi (~6 W) plus Pixhawk 6C Mini and RTK-GPS (~2 W); its draw when carried."""
    monolithic_electronics_w: float = 10.5
    """The monolithic vehicle has one computer, flight controller and drivetrain controller, like a rover."""
    turn_resistance_coefficient: float = 0.5
    """Skid-steer turning slides the tracks sideways: lateral resistance 0.4-0.6 of the load on grass/soil."""
    turn_radius_m: float = 0.63
    """Distance from the assembled vehicle's centre to a rover's centre (141 x 137 cm footprint, 50 cm rovers)."""

    # --- flight ----------------------------------------------------------------------------------------
    air_speed_m_s: float = 1.0
    """v_a: a cautious formation speed that keeps consensus offsets tight enough to dock after the leg."""
    climb_rate_m_s: float = 1.0
    """Takeoff climb rate: below PX4's 1.5 m/s default, the modules climb close to one another."""
    descent_rate_m_s: float = 0.5
    """Landing descent rate: below PX4's 0.7 m/s landing default, for the 10 cm landing guides."""
    flight_clearance_m: float = 1.5
    """Cruise height above terrain: the 0.49 m tall vehicle's obstacles plus 1 m of margin."""
    free_landing_align_s: float = 2.0
    """Hover time before an ordinary landing (rovers at a transition site, the monolithic, aerial-only)."""
    dock_lock_s: float = 5.0
    """Time on the ground to energize the four electromagnetic locks and confirm capture."""
    undock_release_s: float = 5.0
    """Time on the ground to release the locks and check every module before the payload lifts off."""
    docking_success_probability: float = 0.8
    """Paper: 9 of 11 attempts captured; the sim is calibrated to it (79.9 % of 1000); plans price retries."""
    docking_tolerance_m: float = 0.15
    """Paper: an attempt succeeds within 0.15 m of the formation's centre; a failed one lands this far off."""
    payload_support_height_m: float = 0.15
    """Payload reference point above ground when assembled: the assembled 0.49 m less the payload's 0.34 m."""
    max_lift_ratio: float = 2.0
    """A module lifts at most this times its reference mass: multirotors are built for about 2:1 thrust."""
    mass_independent_power_fraction: float = 0.15
    """f_0: avionics, computer and ESC losses (~60-80 W of 400-700 W) that do not scale with mass."""
    rover_reference_mass_kg: float = 3.7
    """m_ref of the rover's flight powers: they are quoted at the paper's 3.7 kg."""
    rover_takeoff_power_w: float = 520.0
    """Climbing at 1 m/s needs ~25 % more than cruise thrust power."""
    rover_cruise_power_w: float = 420.0
    """~115 W/kg, typical of 9-in two-blade props on 6S at 3.7 kg (~8 min on the 73 Wh pack)."""
    rover_landing_power_w: float = 380.0
    """Descending takes ~10 % less than cruise power."""
    payload_reference_mass_kg: float = 5.1
    """m_ref of the payload's flight powers: they are quoted at the paper's 5.1 kg."""
    payload_takeoff_power_w: float = 680.0
    """Climbing at 1 m/s needs ~25 % more than cruise thrust power."""
    payload_cruise_power_w: float = 560.0
    """~110 W/kg: 11-in props at 730 KV are a little more efficient than the rovers' 9-in."""
    payload_landing_power_w: float = 500.0
    """Descending takes ~10 % less than cruise power."""
    scout_reference_mass_kg: float = 1.85
    """m_ref of the scout's flight powers: they are quoted at the paper's 1.85 kg."""
    scout_takeoff_power_w: float = 290.0
    """Climbing at 1 m/s needs ~25 % more than cruise thrust power."""
    scout_cruise_power_w: float = 230.0
    """~125 W/kg for a 1.85 kg quad on 9-in tri-blades (less efficient than two-blade), LiDAR aboard."""
    scout_landing_power_w: float = 210.0
    """Descending takes ~10 % less than cruise power."""
    monolithic_reference_mass_kg: float = 5.1
    """m_ref of the monolithic's flight powers: the payload module's, scaled by the paper's mass law."""
    monolithic_takeoff_power_w: float = 680.0
    """The payload module's takeoff power at its 5.1 kg: one reference for the law P_k(m)."""
    monolithic_cruise_power_w: float = 560.0
    """The payload module's cruise power at its 5.1 kg: one reference for the law P_k(m)."""
    monolithic_landing_power_w: float = 500.0
    """The payload module's landing power at its 5.1 kg: one reference for the law P_k(m)."""

    # --- batteries -------------------------------------------------------------------------------------
    battery_voltage_v: float = 22.2
    """Paper: 6S LiPo packs, 22.2 V nominal."""
    rover_battery_mah: float = 3300.0
    """Paper: each rover flies on a 6S 3300 mAh pack."""
    payload_battery_mah: float = 5200.0
    """Paper: the payload module's 6S 5200 mAh pack."""
    scout_battery_mah: float = 5200.0
    """Paper: the scout's 6S 5200 mAh pack."""
    monolithic_battery_mah: float = 8500.0
    """The packs of the modules it is made of: the payload's 5200 plus a rover's 3300 mAh."""
    battery_usable_fraction: float = 0.75
    """Share of a pack a route may spend; the last quarter is the reserve for a go-around and a safe landing."""

    def __post_init__(self) -> None:
        n = self.n_rovers
        if isinstance(n, bool) or not isinstance(n, (int, float)) or int(n) != n or n < 1:
            raise InputError(f"energy parameter n_rovers must be a positive integer, got {n!r}")
        check_numbers(self, "energy", may_be_zero=_MAY_BE_ZERO, skip=("n_rovers",))
        for name in ("drivetrain_efficiency", "battery_usable_fraction", "docking_success_probability"):
            if getattr(self, name) > 1:
                raise InputError(f"energy parameter {name} must be at most 1, got {getattr(self, name)!r}")
        if self.mass_independent_power_fraction >= 1:
            raise InputError(
                "energy parameter mass_independent_power_fraction must be below 1, "
                f"got {self.mass_independent_power_fraction!r}"
            )
        for name in ("rover", "payload", "scout"):  # the monolithic's propulsion is sized for its mass by the law
            mass, reference = getattr(self, f"{name}_mass_kg"), getattr(self, f"{name}_reference_mass_kg")
            if mass > self.max_lift_ratio * reference:
                raise InputError(
                    f"energy parameter {name}_mass_kg: a {mass:g} kg {name} cannot fly; its propulsion lifts at most "
                    f"{self.max_lift_ratio:g} x its {reference:g} kg reference mass (max_lift_ratio)"
                )

    # --- derived quantities ----------------------------------------------------------------------------
    @property
    def ground_speed_m_s(self) -> float:
        """Rated track speed (m/s) from the rated motor speed and the sprocket radius (the plan drives at
        :meth:`planner.manoeuvres.DriveParams.speed_m_s`, a share of it)."""
        return self.track_rpm * 2.0 * math.pi * self.sprocket_radius_m / 60.0

    @property
    def rover_load_kg(self) -> float:
        """m_l = m_r + m_p / 4 (kg): what each rover carries when assembled (the appendix's 4 is n_rovers)."""
        return self.rover_mass_kg + self.payload_mass_kg / self.n_rovers

    @property
    def assembled_mass_kg(self) -> float:
        """Mass of the assembled vehicle (kg): n_rovers rovers plus the payload (19.9 kg with paper values)."""
        return self.n_rovers * self.rover_mass_kg + self.payload_mass_kg

    def module(self, name: str) -> ModuleSpec:
        """The numbers of one module (``rover``, ``payload``, ``scout`` or ``monolithic``)."""
        if name not in MODULES:
            raise InputError(f"unknown module {name!r}; choose one of {', '.join(MODULES)}")
        electronics = {
            "rover": self.rover_electronics_w,
            "payload": self.payload_electronics_w,
            "scout": 0.0,
            "monolithic": self.monolithic_electronics_w,
        }[name]
        return ModuleSpec(
            name=name,
            mass_kg=getattr(self, f"{name}_mass_kg"),
            reference_mass_kg=getattr(self, f"{name}_reference_mass_kg"),
            takeoff_power_w=getattr(self, f"{name}_takeoff_power_w"),
            cruise_power_w=getattr(self, f"{name}_cruise_power_w"),
            landing_power_w=getattr(self, f"{name}_landing_power_w"),
            electronics_w=electronics,
            battery_wh=battery_capacity_wh(getattr(self, f"{name}_battery_mah"), self.battery_voltage_v),
        )

    # --- (de)serialization -----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnergyParams:
        """Paper defaults overridden by ``data``; unknown keys raise :class:`InputError` naming them."""
        return cls().with_overrides(data)

    def with_overrides(self, data: dict[str, Any]) -> EnergyParams:
        """A copy with the values in ``data`` replaced; unknown keys raise :class:`InputError` naming them."""
        return overridden(self, data, "energy")


_MAY_BE_ZERO = frozenset(
    {
        "rolling_resistance_c0",
        "rolling_resistance_k_r",
        "rover_electronics_w",
        "payload_electronics_w",
        "monolithic_electronics_w",
        "turn_resistance_coefficient",
        "mass_independent_power_fraction",
        "free_landing_align_s",
        "dock_lock_s",
        "undock_release_s",
        "flight_clearance_m",
    }
)


@dataclass(frozen=True)
class ModuleSpec:
    """One module's numbers, gathered from :class:`EnergyParams` by :meth:`EnergyParams.module`."""

    name: str
    mass_kg: float
    reference_mass_kg: float
    takeoff_power_w: float
    cruise_power_w: float
    landing_power_w: float
    electronics_w: float
    battery_wh: float

    def power_ref_w(self, phase: str) -> float:
        """P_k,ref (W) of flight phase ``takeoff``, ``cruise`` or ``landing``."""
        if phase not in FLIGHT_PHASES:
            raise InputError(f"unknown flight phase {phase!r}; choose one of {', '.join(FLIGHT_PHASES)}")
        return float(getattr(self, f"{phase}_power_w"))


@dataclass(frozen=True)
class TransitionEnergy:
    """Energy (Wh) of one mode transition: per rover, for the payload, and for the whole team."""

    rover_wh: float
    payload_wh: float
    team_wh: float


def load_energy_params(path: str | os.PathLike[str]) -> EnergyParams:
    """Paper defaults overridden by a JSON object file of ``{name: value}``."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"cannot read energy parameters {path}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"energy parameters {path} are not valid JSON ({exc})") from None
    return EnergyParams.from_dict(data)


def battery_capacity_wh(capacity_mah: float, voltage_v: float) -> float:
    """Nominal pack energy (Wh) from capacity (mAh) and nominal voltage (V)."""
    return capacity_mah * voltage_v / 1000.0


# --- ground ---------------------------------------------------------------------------------------------


def rolling_resistance(roughness_m: ArrayLike, params: EnergyParams) -> FloatArray:
    """C_rr = C_0 + k_r r for roughness ``r`` (m, the map's IQR of z)."""
    return params.rolling_resistance_c0 + params.rolling_resistance_k_r * np.asarray(roughness_m, np.float64)


def traction_force_n(
    load_mass_kg: float, roughness_m: ArrayLike, grade_rad: ArrayLike, params: EnergyParams
) -> FloatArray:
    """F_tr = max(0, m_l g (C_rr cos a + sin a)) (N) for a load ``m_l`` (kg) on grade ``a`` (rad, uphill > 0)."""
    grade = np.asarray(grade_rad, np.float64)
    crr = rolling_resistance(roughness_m, params)
    return np.maximum(0.0, load_mass_kg * params.gravity_m_s2 * (crr * np.cos(grade) + np.sin(grade)))


def ground_energy_wh(
    length_m: ArrayLike,
    roughness_m: ArrayLike,
    grade_rad: ArrayLike,
    params: EnergyParams,
    *,
    load_mass_kg: float | None = None,
    electronics_w: float | None = None,
    speed_m_s: float | None = None,
) -> FloatArray:
    """dE_g = (P_e + F_tr v / eta) dl / v / 3600 (Wh) of one drivetrain over path length ``dl`` (m).

    Defaults are one rover of the assembled vehicle: ``m_l = m_r + m_p / 4``, the rover's ``P_e``, and
    ``v`` the rated track speed. Arrays broadcast; ``length_m`` is measured along the surface.
    """
    mass = params.rover_load_kg if load_mass_kg is None else load_mass_kg
    p_e = params.rover_electronics_w if electronics_w is None else electronics_w
    v = params.ground_speed_m_s if speed_m_s is None else speed_m_s
    force = traction_force_n(mass, roughness_m, grade_rad, params)
    power = p_e + force * v / params.drivetrain_efficiency
    return power * np.asarray(length_m, np.float64) / v / SECONDS_PER_HOUR


def assembled_ground_energy_wh(
    length_m: ArrayLike, roughness_m: ArrayLike, grade_rad: ArrayLike, params: EnergyParams
) -> FloatArray:
    """The appendix's assembled ground cost ``4 dE_g`` (Wh): all rovers driving, each carrying ``m_l``."""
    return params.n_rovers * ground_energy_wh(length_m, roughness_m, grade_rad, params)


def carried_payload_energy_wh(length_m: ArrayLike, params: EnergyParams, speed_m_s: float | None = None) -> FloatArray:
    """Payload module's energy (Wh) while carried over ``length_m`` (m) at ``speed_m_s`` (default the rated
    track speed): only its electronics draw power."""
    v = params.ground_speed_m_s if speed_m_s is None else speed_m_s
    return params.payload_electronics_w * np.asarray(length_m, np.float64) / v / SECONDS_PER_HOUR


def turn_energy_wh(
    angle_rad: ArrayLike,
    params: EnergyParams,
    *,
    load_mass_kg: float | None = None,
    electronics_w: float | None = None,
    speed_m_s: float | None = None,
) -> FloatArray:
    """Energy (Wh) of one drivetrain turning the vehicle in place by ``angle_rad``.

    Priced with the ground formula: the drivetrain runs at ``v`` along an arc of ``turn_radius_m * |angle|``
    against the skid-steer resistance ``turn_resistance_coefficient * m_l g`` (flat ground). Defaults are
    one rover of the assembled vehicle.
    """
    mass = params.rover_load_kg if load_mass_kg is None else load_mass_kg
    p_e = params.rover_electronics_w if electronics_w is None else electronics_w
    v = params.ground_speed_m_s if speed_m_s is None else speed_m_s
    arc = params.turn_radius_m * np.abs(np.asarray(angle_rad, np.float64))
    force = params.turn_resistance_coefficient * mass * params.gravity_m_s2
    return (p_e + force * v / params.drivetrain_efficiency) * arc / v / SECONDS_PER_HOUR


# --- flight ---------------------------------------------------------------------------------------------


def flight_power_w(params: EnergyParams, module: str, phase: str, mass_kg: ArrayLike | None = None) -> FloatArray:
    """P_k(m) = P_k,ref [f_0 + (1 - f_0)(m / m_ref)^(3/2)] (W) of ``module`` in flight ``phase``.

    ``mass_kg`` defaults to the module's own mass; ``phase`` is ``takeoff``, ``cruise`` or ``landing``.
    """
    spec = params.module(module)
    mass = np.asarray(spec.mass_kg if mass_kg is None else mass_kg, np.float64)
    f0 = params.mass_independent_power_fraction
    return spec.power_ref_w(phase) * (f0 + (1.0 - f0) * (mass / spec.reference_mass_kg) ** 1.5)


def flight_energy_wh(length_m: ArrayLike, params: EnergyParams, module: str) -> FloatArray:
    """Cruise energy (Wh) of one ``module`` flying ``length_m`` (m) at ``v_a``: ``P_cr(m) d / (3600 v_a)``."""
    power = flight_power_w(params, module, "cruise")
    return power * np.asarray(length_m, np.float64) / (SECONDS_PER_HOUR * params.air_speed_m_s)


def aerial_edge_energy_wh(length_m: ArrayLike, params: EnergyParams) -> FloatArray:
    """The appendix's aerial edge ``[4 P_cr(m_r) + P_cr(m_p)] d / (3600 v_a)`` (Wh): the team in formation."""
    power = params.n_rovers * flight_power_w(params, "rover", "cruise") + flight_power_w(params, "payload", "cruise")
    return power * np.asarray(length_m, np.float64) / (SECONDS_PER_HOUR * params.air_speed_m_s)


def takeoff_energy_wh(params: EnergyParams, module: str) -> float:
    """Energy (Wh) of one ``module`` climbing to ``flight_clearance_m`` at ``climb_rate_m_s``: ``P_to t``."""
    seconds = params.flight_clearance_m / params.climb_rate_m_s
    return float(flight_power_w(params, module, "takeoff")) * seconds / SECONDS_PER_HOUR


def landing_energy_wh(params: EnergyParams, module: str, align_s: float) -> float:
    """Energy (Wh) of one ``module`` hovering ``align_s`` (s) then descending ``flight_clearance_m``: ``P_ld t``."""
    seconds = landing_duration_s(params, align_s)
    return float(flight_power_w(params, module, "landing")) * seconds / SECONDS_PER_HOUR


def landing_duration_s(params: EnergyParams, align_s: float) -> float:
    """Duration (s) of a landing: alignment hover plus the descent from ``flight_clearance_m``."""
    return align_s + params.flight_clearance_m / params.descent_rate_m_s


def battery_budget_wh(params: EnergyParams, module: str) -> float:
    """Energy (Wh) ``module`` may spend on a route: its pack's nominal energy times the usable fraction."""
    return params.module(module).battery_wh * params.battery_usable_fraction


def reserve_shortfalls(
    remaining_wh: dict[str, float], soc: dict[str, float], overrun: float, params: EnergyParams
) -> list[BatteryWarning]:
    """Modules (``rover1`` .. ``rover4``, ``payload``) that would go below their reserve on the rest of a
    route if it costs ``overrun`` times its plan, as the mission so far did (at least its plan).

    ``remaining_wh``: each module's planned energy (Wh) for the rest of the route; ``soc``: its state of charge
    now. What a module may still spend is its charge above the reserve, ``(soc - (1 - usable)) x capacity``;
    a warning's ``energy_wh`` is the projected need and ``budget_wh`` that (never below 0).
    """
    out = []
    reserve = 1.0 - params.battery_usable_fraction
    for module, planned in remaining_wh.items():
        capacity = params.module("rover" if module.startswith("rover") else module).battery_wh
        available = (soc[module] - reserve) * capacity
        need = float(planned) * max(float(overrun), 1.0)
        if need > available:
            out.append(BatteryWarning(module, need, max(available, 0.0), need - available))
    return out


@dataclass(frozen=True)
class BatteryWarning:
    """A module whose route energy would take it below its reserve, and by how much (Wh)."""

    module: str
    energy_wh: float
    budget_wh: float
    deficit_wh: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "module": self.module,
            "energy_wh": float(self.energy_wh),
            "budget_wh": float(self.budget_wh),
            "deficit_wh": float(self.deficit_wh),
        }

    def message(self) -> str:
        return (
            f"{self.module} would spend {self.energy_wh:.2f} Wh of its {self.budget_wh:.2f} Wh budget: "
            f"{self.deficit_wh:.2f} Wh into its reserve"
        )


def battery_warnings(module_energy_wh: dict[str, float], params: EnergyParams) -> list[BatteryWarning]:
    """Modules of ``{module: energy_wh}`` (energy of one module of that kind) that exceed their budget."""
    warnings = []
    for module, energy in module_energy_wh.items():
        budget = battery_budget_wh(params, module)
        if energy > budget:
            warnings.append(BatteryWarning(module, float(energy), budget, float(energy) - budget))
    return warnings
