"""The bad radio link `harp link-relay` plays between MAVLink vehicles and the fleet adapter: its profile is
pure and tested exactly here. (The whole field mission through it, on `harp sim-vehicles` in its own process,
completed when run alone but not reliably in the loaded suite, where the adapter shares the test process and its
stalls read as offboard loss: it is not in the suite.)"""

from __future__ import annotations

import random

import pytest

from fleet.mavlink.link_relay import LinkProfile


def test_a_profile_loses_delays_duplicates_and_reorders_as_it_says():
    rng = random.Random(1)
    assert LinkProfile().fate(rng, 0.0) == [0.0]
    assert LinkProfile(loss=1.0).fate(rng, 0.0) == []
    assert LinkProfile(delay_s=0.2).fate(rng, 5.0) == [0.2]
    assert LinkProfile(delay_s=0.2, duplicate=1.0).fate(rng, 5.0) == [0.2, pytest.approx(0.201)]
    assert LinkProfile(delay_s=0.2, reorder=1.0).fate(rng, 5.0) == [0.0]  # overtakes what is in flight
    outage = LinkProfile(outages=((10.0, 5.0),))
    assert [bool(outage.fate(rng, t)) for t in (9.99, 10.0, 14.99, 15.0)] == [True, False, False, True]
    jittery = LinkProfile(delay_s=0.2, jitter_s=0.05)
    delays = [jittery.fate(rng, 0.0)[0] for _ in range(2000)]
    assert 0.15 <= min(delays) < 0.16 and 0.24 < max(delays) <= 0.25
    lossy = LinkProfile(loss=0.2)
    lost = sum(not lossy.fate(random.Random(k), 0.0) for k in range(4000))
    assert 700 < lost < 900  # 800 expected; 4.5 standard deviations either way


@pytest.mark.parametrize(
    "field", [{"loss": 1.5}, {"delay_s": -1.0}, {"delay_s": 0.1, "jitter_s": 0.2}, {"outages": ((5.0, 0.0),)}]
)
def test_a_profile_that_cannot_be_is_refused(field):
    with pytest.raises(ValueError):
        LinkProfile(**field)
