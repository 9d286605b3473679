"""A bounded pool for the requests that compute: maps, plans, comparisons, surveys, exports.

They run on worker threads, never on the event loop (the planner's kernels and numpy release the GIL), at
most ``workers`` at a time, with at most ``queue`` more waiting. A request beyond that gets 503 with
``Retry-After`` at once, instead of piling up memory and time: the server keeps answering ``/health``, mission
commands and streams while the pool is busy.

:func:`blocking` is for the short database work of background tasks (coordination, the shared 3-D view): off
the event loop, and never left running when its task is cancelled at shutdown.
"""

from __future__ import annotations

import asyncio
import functools
from collections.abc import Callable
from typing import Any, TypeVar

import anyio
import anyio.to_thread

from backend.errors import DomainError

T = TypeVar("T")


async def blocking(fn: Callable[..., T], *args: Any) -> T:
    """``fn(*args)`` in the loop's default thread pool. A caller cancelled meanwhile still waits for it to
    finish, then is cancelled: a write is not left running while the database closes."""
    future = asyncio.get_running_loop().run_in_executor(None, functools.partial(fn, *args))
    try:
        return await asyncio.shield(future)
    except asyncio.CancelledError:
        await asyncio.wait([future])
        raise


class Busy(DomainError):
    status_code = 503


class HeavyWork:
    def __init__(self, workers: int = 2, queue: int = 8) -> None:
        self.workers, self.queue = workers, queue
        self._limiter: anyio.CapacityLimiter | None = None  # made on first use, inside the event loop
        self.pending = 0
        """Requests running or waiting (counted on the event loop: no lock needed)."""

    async def run(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """``fn(*args, **kwargs)`` on a worker thread; :class:`Busy` (503) when the pool and its queue are full."""
        if self.pending >= self.workers + self.queue:
            raise Busy(
                f"the server is busy with {self.pending} heavy requests (maps, plans, exports): try again shortly",
                headers={"Retry-After": "5"},
            )
        if self._limiter is None:
            self._limiter = anyio.CapacityLimiter(self.workers)
        self.pending += 1
        try:
            return await anyio.to_thread.run_sync(functools.partial(fn, *args, **kwargs), limiter=self._limiter)
        finally:
            self.pending -= 1
