"""Docking statistics over seeded simulated trials match the paper (0.11 +- 0.04 m, 9 of 11 succeed).

Each trial is a full dock command from the flight formation: rover alignment (rover 1 leading), rover
landing, payload alignment over the formation centre, descent, touchdown, locking; one attempt per trial
(``max_attempts=1``) so every trial is one docking attempt as in the paper's experiment.
"""

from __future__ import annotations

import numpy as np
import pytest

from fleet.commands import Dock
from fleet.sim import SimTeam, StartPose

TRIALS = 150


def attempt(seed: int) -> dict:
    team = SimTeam(seed=seed, start=StartPose(0.0, 0.0, 0.0, 0.0, flying_altitude_m=1.5))
    heading = float(np.random.default_rng(seed).uniform(-180, 180))
    result = team.execute(Dock(x=1.5, y=0.8, heading_deg=heading, ground_z_m=0.0, max_attempts=1))
    attempts = result.data["attempts"] if result.ok else result.failure.detail["attempts"]
    assert len(attempts) == 1
    return attempts[0]


@pytest.mark.slow
def test_touchdown_error_and_success_rate_match_the_paper():
    attempts = [attempt(seed) for seed in range(TRIALS)]
    errors = np.array([a["touchdown_error_m"] for a in attempts])
    success = np.array([a["success"] for a in attempts])
    # paper: 0.11 +- 0.04 m over 11 trials, maximum 0.17 m; 9 of 11 (81.8 %) docked
    assert 0.095 <= errors.mean() <= 0.125, errors.mean()
    assert 0.028 <= errors.std() <= 0.052, errors.std()
    assert 0.72 <= success.mean() <= 0.90, success.mean()
    # success is exactly "error below 0.15 m and all four locks engaged"
    for a in attempts:
        assert a["success"] == (a["touchdown_error_m"] < 0.15 and all(a["locks_engaged"]))
    # both failure modes occur, as they do on the real system
    outcomes = {a["outcome"] for a in attempts}
    assert outcomes == {"docked", "miss", "locks"}
    assert errors.max() < 0.3
