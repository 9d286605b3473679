"""The plan times transitions, flight legs and drives as the team flies them: hand-made cases, then the sim."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from fleet.commands import DriveAssembled, FlyFormation, Undock
from fleet.geometry import MODULES, ROVERS
from fleet.sim import SimParams, SimTeam, StartPose
from planner import manoeuvres as mv
from planner.energy import EnergyParams
from planner.errors import InputError
from planner.manoeuvres import FlightParams, PhaseTime
from planner.platforms import platform_model, platform_params

E, F = EnergyParams(), FlightParams()


def test_a_phase_is_priced_at_each_modules_power_for_its_state():
    phase = PhaseTime("x", 10.0, {"ground": 10.0}, {"climb": 3.0, "hover": 5.0, "descend": 2.0})
    rover, payload = mv.phase_energy_wh(E, phase)
    assert rover == pytest.approx(10.5 * 10 / 3600)
    assert payload == pytest.approx((680 * 3 + 560 * 5 + 500 * 2) / 3600)
    total = mv.timeline_energy(E, (phase, phase))
    assert total.team_wh == pytest.approx(2 * (4 * rover + payload))


def test_the_locks_cost_every_module_its_electronics_over_the_lock_time():
    unlocking = mv.undock_timeline(E, F)[0]
    locking = next(p for p in mv.dock_timeline(E, F) if p.name == "locking")
    # a rover's 10.5 W and the payload's 8 W of electronics over the 5 s release and the 5 s lock
    for phase in (unlocking, locking):
        assert mv.phase_energy_wh(E, phase) == pytest.approx((0.0145833, 0.0111111), rel=1e-5)


def test_a_docking_retry_is_priced_at_its_expected_number():
    """Retries ``(1 - p) / p``: none when docking always captures, one at p = 1/2, three at p = 1/4."""

    def dock_wh(p: float) -> float:
        return mv.dock_energy(EnergyParams(docking_success_probability=p), F).team_wh

    always = dock_wh(1.0)
    one_retry = dock_wh(0.5) - always
    assert one_retry > 0
    assert dock_wh(0.25) - always == pytest.approx(3 * one_retry)
    assert dock_wh(0.8) - always == pytest.approx(0.25 * one_retry)
    assert mv.dock_retry_energy(E, F).team_wh == pytest.approx(one_retry)  # what a route stores per retry
    assert mv.expected_dock_retries(EnergyParams(docking_success_probability=0.8)) == pytest.approx(0.25)


def test_a_flight_leg_adds_its_acceleration_and_braking():
    """At 1 m/s with 0.5 m/s^2 the reference spends v / a = 2 s more than cruise, at cruise power."""
    harp = platform_model("harp")
    extra = harp.departure(3.0).team_wh - harp.air(3.0).team_wh
    assert extra == pytest.approx((4 * 420 + 560) * 2.0 / 3600)


def test_a_drive_adds_the_followers_slow_down_at_its_end():
    """The follower slows as v d / R over its last R = 0.3 m and stops 0.05 m short: (R / v)(ln(R / tol) - 1)
    more seconds at electronics power, at 0.95 of the rated track speed."""
    v = 0.95 * E.ground_speed_m_s
    stop = platform_model("harp").stop()
    assert stop.team_wh == pytest.approx((4 * 10.5 + 8.0) * 0.3 / v * (math.log(0.3 / 0.05) - 1) / 3600)
    assert float(platform_model("aerial").stop().team_wh) == 0.0  # what does not drive does not stop


def test_a_vertical_move_that_never_ends_is_refused():
    with pytest.raises(InputError, match="does not end"):
        mv.vertical_move(0.0, 1.0, 1.0, lambda x, v: x > 2.0, F)


def _phase_energies(team: SimTeam, command) -> dict[str, tuple[float, float]]:
    """``{phase: (one rover's Wh, the payload's Wh)}`` the sim spent in each phase of a command."""
    marks: list[tuple[str, np.ndarray]] = []

    def spy(phase: str, fraction: float) -> None:
        if not marks or marks[-1][0] != phase:
            marks.append((phase, team.physics.energy_used_wh.copy()))

    team.on_phase = spy
    assert team.execute(command).ok
    marks.append(("end", team.physics.energy_used_wh.copy()))
    rovers = [MODULES.index(r) for r in ROVERS]
    used = {a[0]: b[1] - a[1] for a, b in itertools.pairwise(marks)}
    return {name: (float(wh[rovers].mean()), float(wh[MODULES.index("payload")])) for name, wh in used.items()}


def test_the_plan_prices_each_undock_phase_as_the_ideal_sim_flies_it():
    """Same control laws, no weather: each phase's energy within 10 %, the whole undock within 5 %."""
    team = SimTeam(seed=1, start=StartPose(0, 0, 0, 0), params=SimParams.ideal())
    flown = _phase_energies(team, Undock(x=0.0, y=0.0, heading_deg=0.0))
    timeline = mv.undock_timeline(E, F)
    for phase in timeline:
        assert flown[phase.name] == pytest.approx(mv.phase_energy_wh(E, phase), rel=0.1), phase.name
    total = mv.timeline_energy(E, timeline)
    assert sum(r for r, _ in flown.values()) == pytest.approx(total.rover_wh, rel=0.05)
    assert sum(p for _, p in flown.values()) == pytest.approx(total.payload_wh, rel=0.05)


def test_a_changed_flight_parameter_changes_the_price_and_the_flight_alike():
    """Slower legs (half the path acceleration): the plan's price and the sim's energy grow together."""
    slow = FlightParams(path_accel_mps2=0.25)
    path = np.column_stack([np.linspace(0, 6, 13), np.zeros(13), np.full(13, 1.5)])

    def flown_wh(flight: FlightParams) -> float:
        params = dataclasses.replace(SimParams.ideal(), flight=flight)
        team = SimTeam(seed=2, start=StartPose(0, 0, 0, 0, flying_altitude_m=1.5), params=params)
        result = team.execute(FlyFormation(path=path, heading_deg=0.0))
        assert result.ok
        return sum(result.energy_wh.values())

    def planned_wh(flight: FlightParams) -> float:
        model = platform_model("harp", {"flight": {"path_accel_mps2": flight.path_accel_mps2}})
        return float(model.departure(6.0).team_wh)

    planned_extra = planned_wh(slow) - planned_wh(F)
    flown_extra = flown_wh(slow) - flown_wh(F)
    assert planned_extra > 0.1
    assert flown_extra == pytest.approx(planned_extra, rel=0.1)
    assert flown_wh(F) == pytest.approx(planned_wh(F), rel=0.03)


def test_a_straight_drive_costs_what_the_plan_prices():
    team = SimTeam(seed=3, start=StartPose(0, 0, 0, 0), params=SimParams.ideal())
    path = np.column_stack([np.linspace(0, 4, 9), np.zeros(9), np.zeros(9)])
    result = team.execute(DriveAssembled(path=path))
    harp = platform_model("harp")
    planned = float(harp.ground_move(4.0, 0.0, 0.0).team_wh + harp.stop().team_wh)
    assert sum(result.energy_wh.values()) == pytest.approx(planned, rel=0.02)


@pytest.mark.parametrize(
    ("section", "values", "named"),
    [
        ("flight", {"settle_s": -1.0}, "settle_s"),
        ("flight", {"path_accel_mps2": 0.0}, "path_accel_mps2"),
        ("flight", {"kp": "fast"}, "kp"),
        ("flight", {"payload_lift_m": 2.0}, "payload_lift_m"),
        ("drive", {"speed_fraction": 1.5}, "speed_fraction"),
        ("drive", {"wheels": 4}, "wheels"),
        ("energy", {"docking_success_probability": 0.0}, "docking_success_probability"),
        ("energy", {"docking_success_probability": 1.2}, "docking_success_probability"),
        ("energy", {"undock_release_s": -5.0}, "undock_release_s"),
        ("energy", {"rover_mass_kg": 8.0}, "a 8 kg rover cannot fly"),
        ("energy", {"payload_mass_kg": 50.0}, "payload_mass_kg"),
    ],
)
def test_impossible_values_are_refused_naming_the_parameter(section, values, named):
    with pytest.raises(InputError, match=named):
        platform_params("harp", {section: values})


def test_the_paper_preset_prices_the_appendix_terms_only():
    paper, ours = platform_model("harp", {"preset": "paper"}), platform_model("harp")
    assert paper.params.preset == "paper" and paper.params.to_dict()["terms"]["turns"] is False
    assert float(paper.ground_move(1.0, 0.0, 0.0).payload_wh) == 0.0  # the appendix's 4 dE_g: rovers only
    assert float(paper.turn(math.pi / 4).team_wh) == 0.0
    assert float(paper.departure(3.0).team_wh) == pytest.approx(float(paper.air(3.0).team_wh))
    assert float(paper.stop().team_wh) == 0.0
    assert float(ours.ground_move(1.0, 0.0, 0.0).payload_wh) > 0 and float(ours.turn(math.pi / 4).team_wh) > 0
    assert paper.undock().team_wh == ours.undock().team_wh  # transitions are the appendix's too
    with pytest.raises(InputError, match="unknown preset 'fast'"):
        platform_params("harp", {"preset": "fast"})
    with pytest.raises(InputError, match="cost term turns must be true or false"):
        platform_params("harp", {"terms": {"turns": "no"}})
