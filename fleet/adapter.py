"""The contract every fleet backend implements (simulated team, MAVLink), chosen by configuration.

The contract is asyncio-native, made for the server's mission executor:

.. code-block:: python

    async with create_adapter("sim", seed=7, start=start_pose_for_route(route)) as fleet:
        events = fleet.subscribe_events()          # every event, in order, never dropped
        telemetry = fleet.subscribe_telemetry()    # latest frames; a slow reader loses the oldest
        for command in commands_from_route(route):
            handle = await fleet.submit(command)   # returns at once; CommandRejected if it cannot start
            result = await handle.wait()           # CommandResult: success, or a typed CommandFailure
            if not result.ok:
                ...                                # retry, ask a person, or await fleet.abort()

- :meth:`FleetAdapter.submit` starts a command and returns a :class:`CommandHandle` without waiting;
  ``handle.progress`` is its latest :class:`CommandProgress`, ``handle.progress_updates()`` streams them,
  ``await handle.wait()`` gives the :class:`CommandResult`. A result's ``failure`` is one of the typed
  failures of :mod:`fleet.errors`; ``result.raise_for_failure()`` raises it.
- One segment command runs at a time; :class:`~fleet.commands.Hold`, ``Resume`` and ``Abort`` may be
  submitted at any moment and act on it.
- Telemetry and events are delivered through :class:`Subscription` objects (async iterators over asyncio
  queues); :meth:`FleetAdapter.telemetry` returns the latest frame without waiting. Nothing in the
  contract blocks the event loop: an implementation that talks to hardware from a thread hands its items
  to the loop with ``loop.call_soon_threadsafe(broadcast.publish, item)``.
- Every command ends: implementations bound each command's duration (its ``timeout_s`` or a bound derived
  from it) and detect lost links, silent modules and low batteries, so a caller never waits forever.
"""

from __future__ import annotations

import asyncio
import importlib
import inspect
import itertools
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, Generic, Literal, Self, TypeVar

import numpy as np
from numpy.typing import NDArray

from fleet.commands import Abort, Command, Hold, Resume
from fleet.errors import CommandFailure, CommandRejected
from fleet.telemetry import FleetEvent, TeamTelemetry
from planner.fence import Fence
from planner.platforms import PlatformParams
from planner.route import Route
from planner.terrain import TerrainMap

T = TypeVar("T")
CommandStatus = Literal["running", "held", "succeeded", "failed"]


@dataclass(frozen=True)
class CommandProgress:
    """How far a command has got: ``fraction`` in ``[0, 1]`` and the phase it is in."""

    command_id: int
    t_s: float
    fraction: float
    phase: str
    status: CommandStatus
    detail: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "command_id": self.command_id,
            "t_s": round(self.t_s, 3),
            "fraction": round(self.fraction, 4),
            "phase": self.phase,
            "status": self.status,
            "detail": self.detail,
        }


@dataclass(frozen=True)
class CommandResult:
    """How a command ended. ``energy_wh`` is the energy each module drew while it ran (Wh)."""

    command_id: int
    kind: str
    started_s: float
    ended_s: float
    failure: CommandFailure | None = None
    energy_wh: dict[str, float] = field(default_factory=dict)
    data: dict[str, Any] = field(default_factory=dict)
    """Command-specific figures, e.g. ``attempts`` (docking attempts as dicts) for a dock."""

    @property
    def ok(self) -> bool:
        return self.failure is None

    @property
    def status(self) -> CommandStatus:
        return "succeeded" if self.failure is None else "failed"

    @property
    def duration_s(self) -> float:
        return self.ended_s - self.started_s

    def raise_for_failure(self) -> None:
        if self.failure is not None:
            raise self.failure

    def to_dict(self) -> dict[str, Any]:
        return {
            "command_id": self.command_id,
            "kind": self.kind,
            "status": self.status,
            "started_s": round(self.started_s, 3),
            "ended_s": round(self.ended_s, 3),
            "failure": None if self.failure is None else self.failure.to_dict(),
            "energy_wh": {k: round(v, 5) for k, v in self.energy_wh.items()},
            "data": self.data,
        }


_CLOSED = object()


class Subscription(Generic[T]):
    """An async iterator over published items; ``close()`` (or leaving ``async with``) ends it.

    ``maxsize == 0`` keeps every item; otherwise the oldest queued item is dropped when full (telemetry,
    where the newest frame is what matters). Iteration ends when the subscription or its source closes.
    """

    def __init__(self, source: Broadcast[T], maxsize: int, droppable: Callable[[T], bool] | None = None) -> None:
        self._source = source
        self._maxsize = maxsize
        self._droppable = droppable
        self._items: deque[Any] = deque()
        self._waiter: asyncio.Future[None] | None = None
        self.dropped = 0
        self.closed = False

    def _push(self, item: Any) -> None:
        if self.closed:
            return
        if self._maxsize and item is not _CLOSED and len(self._items) >= self._maxsize:
            self._drop_one()
            self.dropped += 1
        self._items.append(item)
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)

    def _drop_one(self) -> None:
        """Make room: the oldest item that ``droppable`` allows to lose (else the oldest of all)."""
        if self._droppable is not None:
            for k, queued in enumerate(self._items):
                if queued is not _CLOSED and self._droppable(queued):
                    del self._items[k]
                    return
        self._items.popleft()

    def get_nowait(self) -> T | None:
        """The next queued item, or ``None`` when nothing is queued (or the stream ended)."""
        if self._items and self._items[0] is not _CLOSED:
            return self._items.popleft()
        return None

    def pending(self) -> list[T]:
        """Everything queued now, without waiting."""
        out: list[T] = []
        while (item := self.get_nowait()) is not None:
            out.append(item)
        return out

    async def get(self) -> T:
        """Wait for the next item; ``StopAsyncIteration`` once the stream has ended."""
        while not self._items:
            if self.closed:
                raise StopAsyncIteration
            self._waiter = asyncio.get_running_loop().create_future()
            try:
                await self._waiter
            finally:
                self._waiter = None
        item = self._items[0]
        if item is _CLOSED:
            raise StopAsyncIteration
        return self._items.popleft()

    def __aiter__(self) -> AsyncIterator[T]:
        return self

    async def __anext__(self) -> T:
        return await self.get()

    def close(self) -> None:
        if not self.closed:
            self._source._discard(self)
            self._push(_CLOSED)
            self.closed = True

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class Broadcast(Generic[T]):
    """Fan-out of items to subscriptions. ``publish`` must run on the event loop's thread."""

    def __init__(self) -> None:
        self._subs: list[Subscription[T]] = []
        self.closed = False

    def subscribe(self, *, maxsize: int = 0, droppable: Callable[[T], bool] | None = None) -> Subscription[T]:
        """A new subscription; with ``maxsize``, a full queue first loses its oldest ``droppable`` item."""
        sub: Subscription[T] = Subscription(self, maxsize, droppable)
        if self.closed:
            sub.close()
        else:
            self._subs.append(sub)
        return sub

    def publish(self, item: T) -> None:
        for sub in self._subs:
            sub._push(item)

    def _discard(self, sub: Subscription[T]) -> None:
        if sub in self._subs:
            self._subs.remove(sub)

    @property
    def subscribers(self) -> int:
        return len(self._subs)

    def close(self) -> None:
        self.closed = True
        for sub in list(self._subs):
            sub.close()


class CommandHandle:
    """A submitted command: its id, latest progress, progress stream and final result.

    Implementations call :meth:`update` and :meth:`finish` on the event loop's thread.
    """

    def __init__(self, command_id: int, command: Command, t_s: float) -> None:
        self.id = command_id
        self.command = command
        self._progress = CommandProgress(command_id, t_s, 0.0, "starting", "running")
        self._updates: Broadcast[CommandProgress] = Broadcast()
        self._result: CommandResult | None = None
        self._future: asyncio.Future[CommandResult] = asyncio.get_running_loop().create_future()

    @property
    def progress(self) -> CommandProgress:
        return self._progress

    @property
    def result(self) -> CommandResult | None:
        """The result once the command has ended, else ``None``."""
        return self._result

    def done(self) -> bool:
        return self._result is not None

    def progress_updates(self, *, maxsize: int = 256) -> Subscription[CommandProgress]:
        """Progress as it happens; the stream ends when the command ends."""
        return self._updates.subscribe(maxsize=maxsize)

    async def wait(self, timeout_s: float | None = None) -> CommandResult:
        """The result, once the command ends (``TimeoutError`` after ``timeout_s`` seconds of wall time)."""
        return await asyncio.wait_for(asyncio.shield(self._future), timeout_s)

    def update(self, progress: CommandProgress) -> None:
        if self._result is None:
            self._progress = progress
            self._updates.publish(progress)

    def finish(self, result: CommandResult) -> None:
        if self._result is not None:
            return
        self._result = result
        status: CommandStatus = result.status
        self._progress = CommandProgress(
            self.id, result.ended_s, 1.0 if result.ok else self._progress.fraction, self._progress.phase, status
        )
        self._updates.publish(self._progress)
        self._updates.close()
        if not self._future.done():
            self._future.set_result(result)


@dataclass(frozen=True)
class MissionSetup:
    """What a mission tells the adapter that flies it: the route and its commands, the command it starts
    (or resumes) at, the map it was planned on and the parameters its plan priced it with."""

    route: Route | None
    """None for a survey: its one command is the scout's."""
    commands: tuple[Command, ...]
    next_index: int
    terrain: TerrainMap | None
    params: PlatformParams
    battery_soc: dict[str, float] | None = None
    """A resumed mission's modules' state of charge (0..1) in its last stored telemetry: a simulated team goes
    on with it (real vehicles report their own). None for a mission that starts afresh."""
    start_t_s: float = 0.0
    """The mission time (s) the adapter's clock starts at: a resumed mission's records go on from its first
    part's instead of starting again at 0."""
    fence: Fence | None = None
    """The site's geofence the fleet watches: a module outside it is a ``fence_breach``, and the team holds."""
    world: NDArray[np.float64] | None = None
    """``(N, 3)`` points (m, map frame) of what stands there, the stored map's source cloud: a simulated fleet
    flies and drives against it (:mod:`fleet.sim.world`), not against the map. Real vehicles meet the real one."""


class FleetAdapter(ABC):
    """Abstract fleet backend. Use as ``async with adapter:`` (or ``await start()`` / ``await close()``)."""

    name: str = "fleet"

    FROM_SETUP: tuple[str, ...] = ()
    """Constructor keywords :meth:`for_mission` fills from the mission's setup, not from its options."""

    @classmethod
    def check_options(cls, options: dict[str, Any]) -> None:
        """Refuse (``ValueError``) mission options this backend would not take, before the mission is stored:
        by default, names that are not keywords of its constructor (or are filled from the setup)."""
        known = set(inspect.signature(cls.__init__).parameters) - {"self", *cls.FROM_SETUP}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ValueError(
                f"unknown {cls.name} fleet option(s): {', '.join(unknown)}; use {', '.join(sorted(known))}"
            )

    @classmethod
    def for_mission(cls, options: dict[str, Any], setup: MissionSetup) -> Self:
        """The adapter for one mission: the mission's ``fleet_options`` (what an operator may set) completed
        from ``setup`` (what the backend needs from the plan). Raises ``ValueError``/``TypeError`` for bad
        options."""
        return cls(**options)

    def __init__(self) -> None:
        self._events: Broadcast[FleetEvent] = Broadcast()
        self._telemetry: Broadcast[TeamTelemetry] = Broadcast()
        self._ids = itertools.count(1)

    @abstractmethod
    async def start(self) -> None:
        """Connect to (or create) the team; telemetry starts flowing."""

    @abstractmethod
    async def close(self) -> None:
        """Stop: a running command fails with ``CommandAborted``; subscriptions end."""

    @abstractmethod
    async def submit(self, command: Command) -> CommandHandle:
        """Start ``command`` and return at once; raises :class:`~fleet.errors.CommandRejected` when it cannot
        start (another segment command is running, the team is in the wrong mode, the adapter is closed)."""

    @abstractmethod
    def telemetry(self) -> TeamTelemetry:
        """The latest telemetry frame, without waiting."""

    @property
    @abstractmethod
    def active(self) -> CommandHandle | None:
        """The running segment command, if any."""

    def subscribe_telemetry(self, *, maxsize: int = 64) -> Subscription[TeamTelemetry]:
        """Telemetry frames as they come; a reader that falls behind loses the oldest frames."""
        return self._telemetry.subscribe(maxsize=maxsize)

    def subscribe_events(self) -> Subscription[FleetEvent]:
        """Every event from now on, in order; none is dropped."""
        return self._events.subscribe(maxsize=0)

    async def run(self, command: Command) -> CommandResult:
        """Submit ``command`` and wait for its result."""
        handle = await self.submit(command)
        return await handle.wait()

    async def hold(self) -> CommandHandle:
        return await self.submit(Hold())

    async def resume(self) -> CommandHandle:
        return await self.submit(Resume())

    async def abort(self) -> CommandHandle:
        return await self.submit(Abort())

    def _next_id(self) -> int:
        return next(self._ids)

    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()


ADAPTERS: dict[str, str] = {
    "sim": "fleet.sim.adapter:SimFleetAdapter",
    "mavlink": "fleet.mavlink:MavlinkFleetAdapter",
}
"""Fleet backends by configuration name, as ``module:class`` (imported only when chosen)."""


def adapter_class(kind: str) -> type[FleetAdapter]:
    """The fleet backend named ``kind`` (``sim`` or ``mavlink``); ``ValueError`` for an unknown name."""
    target = ADAPTERS.get(kind)
    if target is None:
        raise ValueError(f"unknown fleet adapter {kind!r}; choose one of {', '.join(sorted(ADAPTERS))}")
    module_name, class_name = target.split(":")
    cls = getattr(importlib.import_module(module_name), class_name)
    if not (isinstance(cls, type) and issubclass(cls, FleetAdapter)):
        raise TypeError(f"{target} is not a FleetAdapter")
    return cls


def create_adapter(kind: str, **options: Any) -> FleetAdapter:
    """The fleet adapter named ``kind``, built with ``options`` (its constructor's keywords)."""
    return adapter_class(kind)(**options)


__all__ = [
    "ADAPTERS",
    "Broadcast",
    "CommandHandle",
    "CommandProgress",
    "CommandRejected",
    "CommandResult",
    "CommandStatus",
    "FleetAdapter",
    "MissionSetup",
    "Subscription",
    "adapter_class",
    "create_adapter",
]
