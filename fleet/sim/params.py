"""Parameters of the simulated HARP team: time step, controllers, noise, wind, touchdown dispersion, failsafes.

Speeds, powers, masses and batteries come from :class:`planner.energy.EnergyParams`, the flight dynamics,
controllers and path follower from :mod:`planner.manoeuvres` (one source for plan and execution: the plan
times its transitions with them); everything here is the simulation's own. Units are in the names (``_m``, ``_s``,
``_mps``, ``_mps2``). The touchdown-dispersion defaults are calibrated so that seeded docking trials give
the paper's touchdown error of about 0.11 +- 0.04 m and about 4 successes in 5 (9 of 11 measured): over
1000 seeded single-attempt trials 0.109 +- 0.041 m (maximum 0.25 m) and 79.9 % docked (16.7 % missed the
0.15 m tolerance, 3.4 % had a lock that did not engage); ``tests/test_fleet_docking_stats.py`` checks 150.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

from fleet.docking import DockingCriteria
from fleet.geometry import AssemblyGeometry
from planner.energy import EnergyParams
from planner.manoeuvres import DriveParams, FlightParams


def _check_positive(obj: object, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{type(obj).__name__}.{name} must be a positive number, got {value!r}")


def _check_non_negative(obj: object, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ValueError(f"{type(obj).__name__}.{name} must be a non-negative number, got {value!r}")


@dataclass(frozen=True)
class NoiseParams:
    """RTK-grade position estimates: a slowly wandering bias per module plus white noise (1-sigma, m)."""

    bias_xy_m: float = 0.006
    """Horizontal bias of an RTK fix (u-blox ZED-F9P: about 1 cm + 1 ppm CEP)."""
    bias_z_m: float = 0.012
    """Vertical bias: RTK heights are about twice as noisy as positions."""
    bias_tau_s: float = 60.0
    """Correlation time of the bias (multipath and satellite geometry change slowly)."""
    white_xy_m: float = 0.004
    white_z_m: float = 0.008
    velocity_mps: float = 0.02
    """White noise on the velocity estimate."""
    yaw_deg: float = 0.5
    """White noise on the yaw estimate (magnetometer/dual-antenna heading)."""

    def __post_init__(self) -> None:
        _check_non_negative(self, ("bias_xy_m", "bias_z_m", "white_xy_m", "white_z_m", "velocity_mps", "yaw_deg"))
        _check_positive(self, ("bias_tau_s",))


@dataclass(frozen=True)
class WindParams:
    """Wind: a mean plus gusts (Ornstein-Uhlenbeck, common to the team) and local turbulence per module."""

    mean_mps: tuple[float, float] = (0.0, 0.0)
    gust_sigma_mps: float = 0.6
    """Standard deviation of each horizontal gust component (a light breeze with gusts)."""
    gust_tau_s: float = 3.0
    local_sigma_mps: float = 0.2
    """Per-module turbulence (propwash of neighbours, local eddies)."""
    local_tau_s: float = 0.8
    vertical_ratio: float = 0.3
    """Vertical gust components are this share of the horizontal ones."""

    def __post_init__(self) -> None:
        if len(self.mean_mps) != 2 or not all(math.isfinite(v) for v in self.mean_mps):
            raise ValueError(f"WindParams.mean_mps must be two finite numbers, got {self.mean_mps!r}")
        _check_non_negative(self, ("gust_sigma_mps", "local_sigma_mps", "vertical_ratio"))
        _check_positive(self, ("gust_tau_s", "local_tau_s"))


@dataclass(frozen=True)
class TouchdownParams:
    """Touchdown dispersion of the payload on the rovers.

    When the payload's pads meet the rovers' support rods it slides sideways: the springs, the pitch hinges
    and the connectors' axial clearance give way, and the downwash reflected by the rovers pushes it. The
    slide has a uniformly random direction and a magnitude ``N(slide_mean_m, slide_sigma_m)`` clipped at 0;
    it adds to the payload's own tracking error at contact (RTK noise, gusts, controller lag). Calibrated to
    the paper's 0.11 +- 0.04 m touchdown error and 9 of 11 successes.
    """

    slide_mean_m: float = 0.105
    slide_sigma_m: float = 0.035

    def __post_init__(self) -> None:
        _check_non_negative(self, ("slide_mean_m", "slide_sigma_m"))


@dataclass(frozen=True)
class GroundParams:
    """Assembled driving: track slip (the path follower's figures are :class:`~planner.manoeuvres.DriveParams`)."""

    slip_sigma: float = 0.03
    """Relative 1-sigma slip of the realised twist (track-terrain slip is not modelled by the allocation)."""

    def __post_init__(self) -> None:
        _check_non_negative(self, ("slip_sigma",))


@dataclass(frozen=True)
class FailsafeParams:
    """Watchdogs and time bounds: every command ends, in success or in a typed failure."""

    link_timeout_s: float = 1.5
    """No heartbeat for this long: the link is lost (PX4's default data-link loss timeout is 10 s; the team
    flies in close formation and needs to know sooner)."""
    ack_timeout_s: float = 2.0
    """Heartbeats but no setpoint acknowledged for this long: the module is unresponsive."""
    battery_reserve_soc: float = 0.25
    """State of charge below which a module must land (the energy model's usable fraction is 0.75)."""
    time_factor: float = 3.0
    """A command may take this many times its nominal duration (length / speed, plus phase times) ..."""
    time_margin_s: float = 60.0
    """... plus this margin, before it fails with ``CommandTimeout``."""
    abort_bound_s: float = 90.0
    """Time bound of an abort's safe stop."""

    def __post_init__(self) -> None:
        _check_positive(self, ("link_timeout_s", "ack_timeout_s", "time_factor", "time_margin_s", "abort_bound_s"))
        if not 0 <= self.battery_reserve_soc < 1:
            raise ValueError(f"battery_reserve_soc must be in [0, 1), got {self.battery_reserve_soc}")


@dataclass(frozen=True)
class SimParams:
    """Everything the simulated team needs besides its seed and faults."""

    dt_s: float = 0.02
    """Integration and control step (50 Hz)."""
    telemetry_hz: float = 10.0
    energy: EnergyParams = field(default_factory=EnergyParams)
    geometry: AssemblyGeometry = field(default_factory=AssemblyGeometry)
    docking: DockingCriteria = field(default_factory=DockingCriteria)
    noise: NoiseParams = field(default_factory=NoiseParams)
    wind: WindParams = field(default_factory=WindParams)
    touchdown: TouchdownParams = field(default_factory=TouchdownParams)
    flight: FlightParams = field(default_factory=FlightParams)
    drive: DriveParams = field(default_factory=DriveParams)
    ground: GroundParams = field(default_factory=GroundParams)
    failsafe: FailsafeParams = field(default_factory=FailsafeParams)
    lock_fault_probability: float = 0.005
    """Chance that one electromagnetic lock does not engage although aligned (contact dirt, low voltage)."""
    initial_soc: float = 1.0
    """State of charge of every battery at start."""

    def __post_init__(self) -> None:
        _check_positive(self, ("dt_s", "telemetry_hz"))
        if self.dt_s > 0.05:
            raise ValueError(f"dt_s must be at most 0.05 s for the 0.12 s actuator lag, got {self.dt_s}")
        if not 0 <= self.lock_fault_probability <= 1:
            raise ValueError(f"lock_fault_probability must be in [0, 1], got {self.lock_fault_probability}")
        if not 0 < self.initial_soc <= 1:
            raise ValueError(f"initial_soc must be in (0, 1], got {self.initial_soc}")
        g, e = self.geometry, self.energy
        if (g.track_spacing_m, g.track_motor_rpm, g.sprocket_radius_m, g.payload_support_height_m) != (
            e.track_spacing_m,
            e.track_rpm,
            e.sprocket_radius_m,
            e.payload_support_height_m,
        ):
            raise ValueError(
                "geometry and energy disagree on the tracks (spacing, rpm, sprocket radius) or the payload's "
                "support height; build the geometry "
                "with AssemblyGeometry.from_energy(energy) so plan and execution use the same figures"
            )

    @classmethod
    def ideal(cls) -> SimParams:
        """The team without RTK noise, wind, track slip, touchdown slide or lock faults: what is left of a
        mission is its control laws, so a plan's timing and prices can be checked against it exactly."""
        quiet_noise = {f.name: 0.0 for f in fields(NoiseParams) if f.name != "bias_tau_s"}
        return cls(lock_fault_probability=0.0).with_overrides(
            noise=quiet_noise,
            wind={"gust_sigma_mps": 0.0, "local_sigma_mps": 0.0},
            ground={"slip_sigma": 0.0},
            touchdown={"slide_mean_m": 0.0, "slide_sigma_m": 0.0},
        )

    def with_overrides(self, **groups: Any) -> SimParams:
        """A copy with fields replaced; nested groups may be dicts: ``with_overrides(wind={"gust_sigma_mps": 0})``."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(groups) - known)
        if unknown:
            raise ValueError(f"unknown simulation parameter(s): {', '.join(unknown)}")
        changes: dict[str, Any] = {}
        for name, value in groups.items():
            current = getattr(self, name)
            if isinstance(value, dict) and hasattr(current, "__dataclass_fields__"):
                bad = sorted(set(value) - {f.name for f in fields(current)})
                if bad:
                    raise ValueError(f"unknown {name} parameter(s): {', '.join(bad)}")
                changes[name] = replace(current, **value)
            else:
                changes[name] = value
        return replace(self, **changes)
