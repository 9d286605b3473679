"""The appendix's energy model, number by number, and its parameter handling."""

from __future__ import annotations

import ast
import inspect
import itertools
import json
import math

import numpy as np
import pytest

from planner import energy as en
from planner.energy import EnergyParams
from planner.errors import InputError
from planner.manoeuvres import DriveParams, FlightParams, undock_energy
from planner.platforms import LatticeParams, platform_model, platform_params, recorded_params

P = EnergyParams()


def test_paper_values_are_the_defaults():
    assert (P.rover_mass_kg, P.payload_mass_kg, P.n_rovers, P.docking_tolerance_m) == (3.7, 5.1, 4, 0.15)
    assert (P.track_rpm, P.track_spacing_m, P.ground_clearance_m) == (85.0, 0.558, 0.114)
    assert (P.rover_battery_mah, P.payload_battery_mah, P.scout_battery_mah, P.battery_voltage_v) == (
        3300.0,
        5200.0,
        5200.0,
        22.2,
    )
    lattice = LatticeParams()
    assert (lattice.vehicle_length_m, lattice.vehicle_width_m, lattice.landing_tolerance_m) == (1.41, 1.37, 0.10)
    assert P.assembled_mass_kg == pytest.approx(19.9)


def test_rover_load_is_its_mass_plus_a_quarter_payload():
    assert P.rover_load_kg == pytest.approx(3.7 + 5.1 / 4)


def test_ground_speed_from_motor_rpm_and_sprocket():
    assert P.ground_speed_m_s == pytest.approx(85 * 2 * math.pi * 0.028 / 60)


def test_rolling_resistance_and_traction_by_hand():
    assert en.rolling_resistance(0.05, P) == pytest.approx(0.08 + 1.0 * 0.05)
    a = math.radians(10)
    expected = 4.975 * 9.81 * (0.13 * math.cos(a) + math.sin(a))
    assert en.traction_force_n(4.975, 0.05, a, P) == pytest.approx(expected)
    # downhill steeper than rolling resistance: the motors do no traction work
    assert en.traction_force_n(4.975, 0.0, math.radians(-10), P) == 0.0


def test_ground_energy_by_hand():
    v = 85 * 2 * math.pi * 0.028 / 60
    force = 4.975 * 9.81 * 0.08
    de_g = (10.5 + force * v / 0.5) * 2.0 / v / 3600
    assert en.ground_energy_wh(2.0, 0.0, 0.0, P) == pytest.approx(de_g, rel=1e-12)
    assert en.assembled_ground_energy_wh(2.0, 0.0, 0.0, P) == pytest.approx(4 * de_g, rel=1e-12)
    carried = 8.0 * 2.0 / v / 3600
    assert en.carried_payload_energy_wh(2.0, P) == pytest.approx(carried, rel=1e-12)
    mono = en.ground_energy_wh(2.0, 0.0, 0.0, P, load_mass_kg=19.9, electronics_w=10.5)
    assert mono == pytest.approx((10.5 + 19.9 * 9.81 * 0.08 * v / 0.5) * 2.0 / v / 3600, rel=1e-12)


def test_ground_energy_grows_uphill_and_with_roughness():
    flat = en.ground_energy_wh(1.0, 0.0, 0.0, P)
    assert en.ground_energy_wh(1.0, 0.0, 0.1, P) > flat
    assert en.ground_energy_wh(1.0, 0.04, 0.0, P) > flat
    # steep downhill: only the electronics
    assert en.ground_energy_wh(1.0, 0.0, -0.5, P) == pytest.approx(10.5 / P.ground_speed_m_s / 3600)


def test_flight_power_formula():
    assert en.flight_power_w(P, "rover", "cruise") == pytest.approx(420.0)
    f0 = 0.15
    ratio = 4.0 / 3.7
    assert en.flight_power_w(P, "rover", "cruise", 4.0) == pytest.approx(420 * (f0 + (1 - f0) * ratio**1.5))
    assert en.flight_power_w(P, "payload", "takeoff") == pytest.approx(680.0)
    assert en.flight_power_w(P, "payload", "landing") == pytest.approx(500.0)
    heavier = P.with_overrides({"payload_mass_kg": 6.0})
    assert en.flight_power_w(heavier, "payload", "cruise") == pytest.approx(560 * (f0 + (1 - f0) * (6 / 5.1) ** 1.5))
    with pytest.raises(InputError, match="phase"):
        en.flight_power_w(P, "rover", "hover")
    with pytest.raises(InputError, match="module"):
        en.flight_power_w(P, "drone", "cruise")


def test_aerial_edge_by_hand():
    assert en.aerial_edge_energy_wh(10.0, P) == pytest.approx((4 * 420 + 560) * 10 / (3600 * 1.0))
    split = en.flight_energy_wh(10.0, P, "rover") * 4 + en.flight_energy_wh(10.0, P, "payload")
    assert split == pytest.approx(en.aerial_edge_energy_wh(10.0, P), rel=1e-12)


def test_the_monolithic_vehicle_flies_by_the_papers_mass_law_from_the_payloads_reference():
    """P_k(m) = P_k,ref [f_0 + (1 - f_0)(m / m_ref)^(3/2)] with the payload module's 5.1 kg powers, m = 10.5 kg."""
    law = 0.15 + 0.85 * (10.5 / 5.1) ** 1.5
    assert en.flight_power_w(P, "monolithic", "cruise") == pytest.approx(560 * law)
    assert en.flight_power_w(P, "monolithic", "cruise", 5.1) == pytest.approx(560.0)  # the reference itself
    takeoff_s, descent_s = 1.5 / 1.0, 1.5 / 0.5
    assert en.takeoff_energy_wh(P, "monolithic") == pytest.approx(680 * law * takeoff_s / 3600)
    assert en.landing_energy_wh(P, "monolithic", 2.0) == pytest.approx(500 * law * (2 + descent_s) / 3600)


def test_turn_energy_by_hand():
    v = P.ground_speed_m_s
    arc = 0.63 * math.pi / 4
    expected = (10.5 + 0.5 * 4.975 * 9.81 * v / 0.5) * arc / v / 3600
    assert en.turn_energy_wh(math.pi / 4, P) == pytest.approx(expected)
    assert en.turn_energy_wh(-math.pi / 2, P) == pytest.approx(2 * expected)


def test_batteries_and_reserve_flags():
    assert en.battery_capacity_wh(3300, 22.2) == pytest.approx(73.26)
    assert en.battery_budget_wh(P, "rover") == pytest.approx(73.26 * 0.75)
    assert P.module("payload").battery_wh == pytest.approx(115.44)
    assert en.battery_warnings({"rover": 50.0, "payload": 10.0}, P) == []
    (warning,) = en.battery_warnings({"rover": 60.0, "payload": 10.0}, P)
    assert warning.module == "rover"
    assert warning.deficit_wh == pytest.approx(60.0 - 73.26 * 0.75)
    assert "rover" in warning.message() and "reserve" in warning.message()


def test_overrides_from_dict_and_file(tmp_path):
    p = EnergyParams.from_dict({"rover_mass_kg": 4.0, "air_speed_m_s": 2.0})
    assert (p.rover_mass_kg, p.air_speed_m_s, p.payload_mass_kg) == (4.0, 2.0, 5.1)
    path = tmp_path / "energy.json"
    path.write_text(json.dumps({"drivetrain_efficiency": 0.6}))
    assert en.load_energy_params(path).drivetrain_efficiency == 0.6
    assert EnergyParams.from_dict(p.to_dict()) == p


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"rover_mas_kg": 4.0}, "unknown energy parameter.*rover_mas_kg"),
        ({"rover_mass_kg": "heavy"}, "rover_mass_kg must be a finite number"),
        ({"air_speed_m_s": 0}, "air_speed_m_s must be > 0"),
        ({"drivetrain_efficiency": 1.5}, "drivetrain_efficiency must be at most 1"),
        ({"n_rovers": 2.5}, "n_rovers must be a positive integer"),
        ({"rover_electronics_w": float("nan")}, "rover_electronics_w"),
    ],
)
def test_bad_overrides_name_the_parameter(data, match):
    with pytest.raises(InputError, match=match):
        EnergyParams.from_dict(data)


def test_bad_override_files(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        en.load_energy_params(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        en.load_energy_params(bad)


def test_platform_overrides_with_sections():
    overrides = {"energy": {"air_speed_m_s": 2.0}, "aerial": {"lattice": {"min_flight_leg_m": 0.0}}}
    aerial = platform_params("aerial", overrides)
    harp = platform_params("harp", overrides)
    assert aerial.energy.air_speed_m_s == harp.energy.air_speed_m_s == 2.0
    assert aerial.lattice.min_flight_leg_m == 0.0
    assert harp.lattice.min_flight_leg_m == LatticeParams().min_flight_leg_m
    assert aerial.lattice.allowed_modes == ("air",)
    assert platform_params("ground").lattice.allowed_modes == ("ground",)
    with pytest.raises(InputError, match="unknown parameter section"):
        platform_params("harp", {"enrgy": {}})
    with pytest.raises(InputError, match=r"unknown lattice parameter.*footprint"):
        platform_params("harp", {"lattice": {"footprint": 2}})
    with pytest.raises(InputError, match="allowed_modes"):
        platform_params("harp", {"lattice": {"allowed_modes": ["swim"]}})
    with pytest.raises(InputError, match="max_flight_legs"):
        platform_params("harp", {"lattice": {"max_flight_legs": -1}})
    with pytest.raises(InputError, match="unknown platform"):
        platform_params("hovercraft")


def test_platform_models_price_edges_per_module():
    harp, mono, aerial = (platform_model(n) for n in ("harp", "monolithic", "aerial"))
    e = harp.ground_move(1.0, 0.0, 0.0)
    assert e.team_wh == pytest.approx(4 * e.modules["rover"] + e.modules["payload"])
    assert harp.drive_speed_m_s == pytest.approx(0.95 * P.ground_speed_m_s)
    assert e.payload_wh == pytest.approx(8.0 * 1.0 / harp.drive_speed_m_s / 3600)
    assert harp.air(3.0).team_wh == pytest.approx(en.aerial_edge_energy_wh(3.0, P))
    assert harp.air(3.0).payload_wh == pytest.approx(560 * 3 / 3600)
    assert mono.air(3.0).team_wh == pytest.approx(560 * (0.15 + 0.85 * (10.5 / 5.1) ** 1.5) * 3 / 3600)
    assert mono.ground_move(1.0, 0.0, 0.0).payload_wh == mono.ground_move(1.0, 0.0, 0.0).team_wh
    assert aerial.air(3.0).team_wh == pytest.approx(560 * 3 / 3600)
    assert harp.undock().team_wh == pytest.approx(undock_energy(P, FlightParams()).team_wh)
    assert mono.dock().team_wh == pytest.approx(en.landing_energy_wh(P, "monolithic", P.free_landing_align_s))


@pytest.mark.parametrize("cls", [EnergyParams, LatticeParams, FlightParams, DriveParams])
def test_every_parameter_gives_its_source_or_reason(cls):
    """Each field is followed by a docstring: "Paper: ..." or a one-line reason."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body
    documented = set()
    for node, after in itertools.pairwise(body):
        if isinstance(node, ast.AnnAssign) and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant):
            text = after.value.value
            assert isinstance(text, str) and len(text.strip()) > 10 and "\n" not in text.strip()
            documented.add(node.target.id)
    fields = {f for f in cls.__dataclass_fields__}
    assert fields == documented


def test_arrays_broadcast():
    lengths = np.array([1.0, 2.0, 3.0])
    out = en.ground_energy_wh(lengths, np.zeros(3), np.zeros(3), P)
    np.testing.assert_allclose(out, lengths * en.ground_energy_wh(1.0, 0.0, 0.0, P))


@pytest.mark.parametrize("platform", ["harp", "monolithic", "aerial", "ground"])
def test_recorded_parameters_replay_to_the_same_set(platform):
    changed = platform_params(
        platform,
        {
            "energy": {"air_speed_m_s": 1.5},
            "lattice": {"max_flight_legs": 2},
            "flight": {"settle_s": 1.0},
            "drive": {"speed_fraction": 0.8},
        },
    )
    recorded = json.loads(json.dumps(changed.to_dict()))
    replayed = platform_params(platform, {k: v for k, v in recorded.items() if k != "platform"})
    assert replayed == changed
    assert recorded_params(recorded) == changed


def test_a_plan_recorded_by_an_older_version_replays_with_defaults():
    """Plans of earlier versions lack the flight and drive sections and hold a dropped energy key."""
    recorded = platform_params("harp").to_dict()
    del recorded["flight"], recorded["drive"]
    recorded["energy"] = {**recorded["energy"], "docking_align_s": 10.0, "air_speed_m_s": 1.5}
    params = recorded_params(recorded)
    assert params.energy.air_speed_m_s == 1.5
    assert params.flight == FlightParams() and params.drive == DriveParams()


def test_reserve_shortfalls_project_the_overrun_onto_the_rest_of_the_route():
    from planner.energy import EnergyParams, reserve_shortfalls

    params = EnergyParams()
    capacity = params.module("payload").battery_wh
    remaining = {"payload": 0.1 * capacity}
    (short,) = reserve_shortfalls(remaining, {"payload": 0.5}, 3.0, params)  # 0.25 C above the 0.25 reserve
    assert short.module == "payload"
    assert short.energy_wh == pytest.approx(0.3 * capacity) and short.budget_wh == pytest.approx(0.25 * capacity)
    assert short.deficit_wh == pytest.approx(0.05 * capacity)
    assert reserve_shortfalls(remaining, {"payload": 0.5}, 2.4, params) == []  # 0.24 C of 0.25 C: enough
    assert reserve_shortfalls(remaining, {"payload": 0.36}, 0.5, params) == []  # under plan counts as the plan
    (low,) = reserve_shortfalls(remaining, {"payload": 0.2}, 1.0, params)  # already inside its reserve
    assert low.budget_wh == 0.0
