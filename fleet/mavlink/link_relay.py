"""A UDP relay that plays a bad radio link between vehicles and the fleet adapter: loss, delay with jitter,
duplicates, reordering and outages, in both directions (what ``tc netem`` would do, where the kernel has no
netem).

Vehicles send to the relay's port ``listen_base + k``; the relay forwards each datagram to the adapter at
``forward_base + k`` from a socket of its own, and what the adapter answers back to the vehicle it came from.
Each datagram's fate is drawn by :meth:`LinkProfile.fate` (pure: a random generator and the link's time in,
the delays of the copies to send out), so a profile is tested exactly and a run is repeatable by its seed.
"""

from __future__ import annotations

import asyncio
import dataclasses
import functools
import random
from collections import Counter
from collections.abc import Sequence
from typing import Any


@dataclasses.dataclass(frozen=True)
class LinkProfile:
    """How the link treats each datagram, the same in both directions."""

    loss: float = 0.0
    """Probability (0..1) a datagram is lost."""
    delay_s: float = 0.0
    """Mean one-way delay (s)."""
    jitter_s: float = 0.0
    """The delay varies uniformly by up to this much either way (s); datagrams then pass each other."""
    duplicate: float = 0.0
    """Probability a datagram arrives twice (the copy 1 ms later)."""
    reorder: float = 0.0
    """Probability a datagram skips the delay and overtakes those in flight."""
    outages: tuple[tuple[float, float], ...] = ()
    """``(start_s, duration_s)`` from the relay's start: nothing passes then."""

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} is a probability: 0 to 1, got {getattr(self, name)}")
        if self.delay_s < 0 or self.jitter_s < 0 or self.jitter_s > self.delay_s:
            raise ValueError("delay and jitter are seconds, jitter at most the delay")
        if any(start < 0 or duration <= 0 for start, duration in self.outages):
            raise ValueError("an outage is START_S:DURATION_S, both positive")

    def in_outage(self, t_s: float) -> bool:
        return any(start <= t_s < start + duration for start, duration in self.outages)

    def fate(self, rng: random.Random, t_s: float) -> list[float]:
        """The delays (s) after which copies of a datagram sent at ``t_s`` arrive: none when it is lost."""
        if self.in_outage(t_s) or rng.random() < self.loss:
            return []
        delay = 0.0 if rng.random() < self.reorder else self.delay_s + rng.uniform(-self.jitter_s, self.jitter_s)
        return [delay, delay + 0.001] if rng.random() < self.duplicate else [delay]

    @classmethod
    def parse_outage(cls, text: str) -> tuple[float, float]:
        """``START_S:DURATION_S`` (e.g. ``30:10``)."""
        try:
            start, duration = (float(v) for v in text.split(":"))
        except ValueError:
            raise ValueError(f"an outage is START_S:DURATION_S, got {text!r}") from None
        return start, duration


class _Leg(asyncio.DatagramProtocol):
    """One socket of a relayed port: what it receives goes, after its fate, to ``forward(data)``."""

    def __init__(self, relay: LinkRelay, direction: str) -> None:
        self.relay, self.direction = relay, direction
        self.transport: asyncio.DatagramTransport | None = None
        self.peer: tuple[str, int] | None = None
        self.other: _Leg | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.direction == "up":
            self.peer = addr  # the vehicle: answers go back to where it sends from
        other = self.other
        if other is None or other.transport is None:
            return
        target = other.peer if self.direction == "down" else None
        if self.direction == "down" and target is None:
            return  # no vehicle has spoken on this port yet
        self.relay.pass_on(self.direction, data, other.transport, target)


class LinkRelay:
    """The relay of ``ports`` ports (asyncio); :attr:`counts` says what it did, per direction."""

    def __init__(
        self,
        profile: LinkProfile,
        *,
        listen_base: int,
        forward_base: int,
        ports: int = 6,
        host: str = "127.0.0.1",
        seed: int = 0,
    ) -> None:
        self.profile, self.host, self.ports = profile, host, ports
        self.listen_base, self.forward_base = listen_base, forward_base
        self.rng = random.Random(seed)
        self.counts: Counter[str] = Counter()
        self._legs: list[_Leg] = []
        self._start = 0.0

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self._start = loop.time()
        for k in range(self.ports):
            up, down = _Leg(self, "up"), _Leg(self, "down")
            up.other, down.other = down, up
            await loop.create_datagram_endpoint(
                functools.partial(_same, up), local_addr=(self.host, self.listen_base + k)
            )
            await loop.create_datagram_endpoint(
                functools.partial(_same, down), remote_addr=(self.host, self.forward_base + k)
            )
            self._legs += [up, down]

    def close(self) -> None:
        for leg in self._legs:
            if leg.transport is not None:
                leg.transport.close()

    def pass_on(
        self, direction: str, data: bytes, out: asyncio.DatagramTransport, target: tuple[str, int] | None
    ) -> None:
        loop = asyncio.get_running_loop()
        t_s = loop.time() - self._start
        delays = self.profile.fate(self.rng, t_s)
        self.counts[f"{direction}_received"] += 1
        if not delays:
            self.counts[f"{direction}_{'outage' if self.profile.in_outage(t_s) else 'lost'}"] += 1
        self.counts[f"{direction}_duplicated"] += max(0, len(delays) - 1)
        for delay in delays:
            loop.call_later(delay, _send, out, data, target)

    def report(self) -> dict[str, Any]:
        return {"profile": dataclasses.asdict(self.profile), **dict(sorted(self.counts.items()))}


def _same(leg: _Leg) -> _Leg:
    return leg


def _send(out: asyncio.DatagramTransport, data: bytes, target: tuple[str, int] | None) -> None:
    if not out.is_closing():
        out.sendto(data, target)


async def run_relay(relay: LinkRelay, duration_s: float | None, stop: asyncio.Event) -> None:
    await relay.start()
    try:
        await asyncio.wait_for(stop.wait(), duration_s)
    except TimeoutError:
        pass
    finally:
        relay.close()


def profile_from(
    loss: float, delay_ms: float, jitter_ms: float, duplicate: float, reorder: float, outages: Sequence[str]
) -> LinkProfile:
    """A profile from the command line's units (ms, ``START_S:DURATION_S``)."""
    return LinkProfile(
        loss=loss,
        delay_s=delay_ms / 1000,
        jitter_s=jitter_ms / 1000,
        duplicate=duplicate,
        reorder=reorder,
        outages=tuple(LinkProfile.parse_outage(o) for o in outages),
    )
