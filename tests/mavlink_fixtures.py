"""Simulated MAVLink vehicles and the adapter on free loopback ports, for the MAVLink tests."""

from __future__ import annotations

import contextlib
import random
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from fleet.mavlink import MavlinkFleetAdapter, SimVehicles, adapter_connections
from fleet.mavlink.autopilot import AutopilotTeam
from fleet.sim.params import SimParams
from fleet.sim.team import StartPose
from planner.synthetic import DEMO_GEO_ORIGIN

SPEED = 6.0
"""Simulated seconds per wall second in these tests (the adapter's time_scale matches it)."""
STEADY = SimParams().with_overrides(touchdown={"slide_mean_m": 0.03, "slide_sigma_m": 0.01}, lock_fault_probability=0.0)
"""A team whose docking does not depend on luck (the paper's dispersion misses about one landing in five)."""


def _ephemeral_low() -> int:
    """The first port of the kernel's ephemeral range (32768 on Linux when it cannot be read)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def free_udp_base(count: int = 6) -> int:
    """A port P such that P .. P + count - 1 are free UDP ports on 127.0.0.1 now, below the kernel's ephemeral
    range: a port from that range can be handed to any new socket (a sender's, another test's) between this
    check and the bind that uses it, which lost the adapter its port once in a loaded run."""
    rng = random.Random()  # from the OS's entropy: two test workers do not walk the same ports
    top = _ephemeral_low() - count
    for _ in range(200):
        base = rng.randrange(20000, top)
        held = []
        try:
            for port in range(base, base + count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                held.append(s)
                s.bind(("127.0.0.1", port))
            return base
        except OSError:
            continue
        finally:
            for s in held:
                s.close()
    raise RuntimeError("no run of free UDP ports on 127.0.0.1")


@contextlib.contextmanager
def sim_vehicles(
    *,
    start: StartPose | None = None,
    params: SimParams = STEADY,
    terrain: Any = None,
    seed: int = 3,
    speed: float = SPEED,
    **options: Any,
) -> Iterator[tuple[SimVehicles, int]]:
    """Running simulated vehicles and their base port; stopped (sockets closed, threads joined) on exit."""
    base = free_udp_base()
    geo = None if terrain is not None else DEMO_GEO_ORIGIN
    team = AutopilotTeam(params, seed=seed, start=start, terrain=terrain, geo_origin=geo)
    vehicles = SimVehicles(
        team, base_port=base, speed_factor=speed, **{"telemetry_hz": 20.0, "heartbeat_hz": 5.0, **options}
    )
    with vehicles:
        yield vehicles, base


def adapter_for(base: int, *, terrain: Any = None, speed: float = SPEED, **options: Any) -> MavlinkFleetAdapter:
    """The adapter wired to simulated vehicles on ``base`` (time scale and fast link timeout for tests)."""
    geo = None if terrain is not None else DEMO_GEO_ORIGIN
    defaults = {"link_timeout_s": 1.0, "connect_timeout_s": 5.0, "setpoint_hz": 20.0}
    return MavlinkFleetAdapter(
        connections=adapter_connections(base_port=base),
        geo_origin=geo,
        terrain=terrain,
        time_scale=speed,
        **{**defaults, **options},
    )


def mavlink_threads() -> list[str]:
    """Names of the I/O and simulation threads still alive (none once every link and vehicle is closed)."""
    import threading

    return [t.name for t in threading.enumerate() if t.name.startswith(("harp-mavlink", "harp-sim-vehicles"))]
