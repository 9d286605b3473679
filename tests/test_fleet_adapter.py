"""The asyncio adapter contract, on the simulated team: submit, progress, results, streams, control, close."""

from __future__ import annotations

import asyncio
import itertools

import pytest

from fleet.adapter import Broadcast, FleetAdapter, adapter_class, create_adapter
from fleet.commands import DriveAssembled, FlyFormation, Undock, commands_from_route
from fleet.errors import CommandAborted, CommandRejected, LinkLost
from fleet.sim import SimParams, StartPose, start_pose_for_route
from fleet.sim.adapter import SimFleetAdapter
from tests.fleet_helpers import hand_route, line


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, timeout=60))


def test_a_route_runs_through_the_adapter_with_progress_events_and_telemetry():
    route = hand_route()

    async def mission():
        async with create_adapter("sim", seed=5, start=start_pose_for_route(route)) as fleet:
            assert isinstance(fleet, SimFleetAdapter)
            events = fleet.subscribe_events()
            telemetry = fleet.subscribe_telemetry(maxsize=100_000)
            results, fractions = [], []
            for command in commands_from_route(route):
                handle = await fleet.submit(command)
                assert fleet.active is handle and not handle.done()
                updates = handle.progress_updates()
                result = await handle.wait()
                results.append(result)
                fractions.append([p.fraction for p in updates.pending()])
                assert handle.done() and handle.result is result and handle.progress.status == result.status
            return results, fractions, events.pending(), telemetry.pending(), fleet.telemetry()

    results, fractions, events, frames, last = run(mission())
    assert [r.kind for r in results] == ["drive_assembled", "undock", "fly_formation", "dock", "drive_assembled"]
    assert all(r.ok for r in results), [r.failure for r in results]
    for f in fractions:  # progress of each command rises to 1
        assert f and f[-1] == 1.0 and all(a <= b + 1e-9 for a, b in itertools.pairwise(f))
    kinds = [e.kind for e in events]
    assert kinds.count("segment_started") == 5 and kinds.count("segment_completed") == 5
    assert [e.seq for e in events] == list(range(1, len(events) + 1))
    times = [f.t_s for f in frames]
    assert times == sorted(times) and len(frames) > 100
    assert last.module("payload").mode == "assembled" and last.module("payload").locks == (True,) * 4


def test_the_adapter_is_deterministic_at_infinite_speed():
    route = hand_route()

    async def once():
        async with SimFleetAdapter(seed=9, start=start_pose_for_route(route)) as fleet:
            events = fleet.subscribe_events()
            for command in commands_from_route(route)[:3]:
                await fleet.run(command)
            return [(e.t_s, e.kind, repr(e.data)) for e in events.pending()]

    assert run(once()) == run(once())


def test_submit_rejects_a_second_segment_command_and_wrong_modes():
    async def go():
        async with SimFleetAdapter(seed=1, start=StartPose(0, 0, 0, 0)) as fleet:
            with pytest.raises(CommandRejected, match="undock first"):
                await fleet.submit(FlyFormation(path=line((0, 0), (2, 0), 1.5), heading_deg=0))
            first = await fleet.submit(DriveAssembled(path=line((0, 0), (3, 0), 0.0)))
            with pytest.raises(CommandRejected, match="still running"):
                await fleet.submit(Undock(x=0, y=0, heading_deg=0))
            assert (await first.wait()).ok

    run(go())


def test_hold_resume_and_abort_through_the_adapter():
    async def go():
        async with SimFleetAdapter(seed=2, start=StartPose(0, 0, 0, 0, flying_altitude_m=1.5)) as fleet:
            events = fleet.subscribe_events()
            handle = await fleet.submit(FlyFormation(path=line((0, 0), (10, 0), 1.5), heading_deg=0))
            while handle.progress.fraction < 0.2:
                await asyncio.sleep(0)
            assert (await (await fleet.hold()).wait()).ok
            assert handle.progress.status == "held"
            with pytest.raises(TimeoutError):
                await handle.wait(timeout_s=0.05)  # held: it does not end by itself
            assert (await (await fleet.resume()).wait()).ok
            while handle.progress.fraction < 0.6:
                await asyncio.sleep(0)
            abort = await fleet.abort()
            result = await handle.wait()
            assert isinstance(result.failure, CommandAborted)
            assert (await abort.wait()).ok
            return [e.kind for e in events.pending()]

    kinds = run(go())
    assert kinds[:3] == ["segment_started", "hold", "resumed"]
    assert "aborted" in kinds and kinds.index("segment_failed") < kinds.index("aborted")


def test_a_fault_reaches_the_caller_as_a_typed_failure_and_an_event():
    async def go():
        faults = [{"kind": "link_loss", "module": "rover4", "during": "fly_formation", "after_s": 1.0}]
        async with SimFleetAdapter(seed=3, start=StartPose(0, 0, 0, 0, flying_altitude_m=1.5), faults=faults) as fleet:
            events = fleet.subscribe_events()
            result = await fleet.run(FlyFormation(path=line((0, 0), (10, 0), 1.5), heading_deg=0))
            return result, events.pending()

    result, events = run(go())
    assert isinstance(result.failure, LinkLost) and result.failure.module == "rover4"
    with pytest.raises(LinkLost):
        result.raise_for_failure()
    assert [e.kind for e in events][-3:] == ["fault_raised", "segment_failed", "intervention_requested"]
    assert result.to_dict()["failure"]["code"] == "link_lost"


def test_close_aborts_the_running_command_and_ends_the_streams():
    async def go():
        fleet = SimFleetAdapter(seed=4, start=StartPose(0, 0, 0, 0), speed_factor=1.0)
        await fleet.start()
        telemetry = fleet.subscribe_telemetry()
        handle = await fleet.submit(DriveAssembled(path=line((0, 0), (5, 0), 0.0)))
        frames = []

        async def read():
            async for frame in telemetry:  # ends when the adapter closes
                frames.append(frame)

        reader = asyncio.create_task(read())
        await asyncio.sleep(0.25)
        await fleet.close()
        result = await handle.wait()
        await asyncio.wait_for(reader, 1.0)
        with pytest.raises(CommandRejected, match="closed"):
            await fleet.submit(DriveAssembled(path=line((0, 0), (1, 0), 0.0)))
        return result, frames

    result, frames = run(go())
    assert isinstance(result.failure, CommandAborted)
    assert frames and all(f.t_s <= result.ended_s for f in frames)  # it flowed, and stopped with the close


def test_broadcast_drops_the_oldest_for_bounded_subscribers_and_keeps_everything_otherwise():
    async def go():
        b: Broadcast[int] = Broadcast()
        bounded, unbounded = b.subscribe(maxsize=3), b.subscribe()
        for k in range(10):
            b.publish(k)
        got = [await bounded.get() for _ in range(3)]
        b.close()
        rest = [k async for k in unbounded]
        return got, bounded.dropped, rest

    got, dropped, rest = run(go())
    assert got == [7, 8, 9] and dropped == 7 and rest == list(range(10))


def test_adapters_are_chosen_by_name():
    with pytest.raises(ValueError, match="unknown fleet adapter 'ros'"):
        create_adapter("ros")
    assert adapter_class("mavlink").__name__ == "MavlinkFleetAdapter"
    with pytest.raises(ValueError, match="speed_factor"):
        create_adapter("sim", speed_factor=0.0)
    adapter = create_adapter("sim", params=SimParams(), seed=1)
    assert isinstance(adapter, FleetAdapter) and adapter.name == "sim"
    assert adapter.telemetry().module("scout").mode == "landed"


def test_a_full_subscription_loses_droppable_items_first():
    from fleet.adapter import Broadcast

    source: Broadcast[str] = Broadcast()
    sub = source.subscribe(maxsize=3, droppable=lambda item: item.startswith("t"))
    for item in ["t1", "e1", "t2", "e2", "t3", "e3"]:
        source.publish(item)
    assert sub.pending() == ["e1", "e2", "e3"] and sub.dropped == 3  # every event kept, telemetry lost first
    for item in ["e4", "e5", "e6", "e7"]:
        source.publish(item)
    assert sub.pending() == ["e5", "e6", "e7"]  # nothing droppable left: the oldest goes
