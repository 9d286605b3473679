"""``harp link-relay``: a bad radio link between MAVLink vehicles and the fleet adapter, on loopback UDP."""

from __future__ import annotations

import asyncio
import json
import signal
from typing import Annotated

import typer

from backend.cli.common import app, fail


@app.command("link-relay")
def link_relay_command(
    listen_base: Annotated[int, typer.Option(help="Vehicles send to BASE + k (point harp sim-vehicles or PX4 here).")],
    forward_base: Annotated[int, typer.Option(help="The adapter listens on BASE + k (its udpin ports).")],
    ports: Annotated[int, typer.Option(min=1, max=64, help="How many modules (ports) to relay.")] = 6,
    host: Annotated[str, typer.Option(help="Address of both sides (loopback).")] = "127.0.0.1",
    loss: Annotated[float, typer.Option(help="Probability a datagram is lost, each way (0..1).")] = 0.0,
    delay_ms: Annotated[float, typer.Option(help="Mean one-way delay (ms).")] = 0.0,
    jitter_ms: Annotated[float, typer.Option(help="Delay varies by up to this much either way (ms).")] = 0.0,
    duplicate: Annotated[float, typer.Option(help="Probability a datagram arrives twice.")] = 0.0,
    reorder: Annotated[float, typer.Option(help="Probability a datagram overtakes those in flight.")] = 0.0,
    outage: Annotated[
        list[str] | None, typer.Option(help="START_S:DURATION_S after the start when nothing passes; repeatable.")
    ] = None,
    seed: Annotated[int, typer.Option(help="Random seed: the same seed and traffic, the same fates.")] = 0,
    duration: Annotated[float | None, typer.Option(help="Stop after this many seconds (default: Ctrl-C).")] = None,
) -> None:
    """Relay UDP ports LISTEN_BASE + k to FORWARD_BASE + k and back, losing, delaying, duplicating and reordering
    datagrams and cutting the link in outages, as a radio on a bad day does (where tc netem is not at hand). On
    exit it prints what it did as JSON: datagrams received, lost and duplicated, each way."""
    from fleet.mavlink.link_relay import LinkRelay, profile_from, run_relay

    try:
        profile = profile_from(loss, delay_ms, jitter_ms, duplicate, reorder, outage or [])
    except ValueError as exc:
        fail(str(exc))
    relay = LinkRelay(profile, listen_base=listen_base, forward_base=forward_base, ports=ports, host=host, seed=seed)

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await run_relay(relay, duration, stop)

    try:
        asyncio.run(main())
    except OSError as exc:
        fail(f"cannot open the relay's ports: {exc.strerror or exc}")
    typer.echo(json.dumps(relay.report()))
