"""The bounded pool of heavy requests: at most so many at once, so many waiting, the rest 503 at once."""

from __future__ import annotations

import asyncio
import threading

import pytest

from backend.heavy import Busy, HeavyWork


def test_the_pool_runs_off_the_loop_queues_then_refuses():
    release = threading.Event()
    loop_threads: set[int] = set()

    def blocking(k: int) -> int:
        release.wait(timeout=30)
        return k

    async def scenario() -> tuple[list[int], str, dict[str, str] | None]:
        loop_threads.add(threading.get_ident())
        pool = HeavyWork(workers=1, queue=1)
        running = asyncio.create_task(pool.run(blocking, 1))
        waiting = asyncio.create_task(pool.run(blocking, 2))
        while pool.pending < 2:
            await asyncio.sleep(0.001)
        with pytest.raises(Busy) as refused:
            await pool.run(blocking, 3)
        ticks = 0
        while ticks < 5:  # the loop stays free while both run or wait
            await asyncio.sleep(0)
            ticks += 1
        release.set()
        done = [await running, await waiting]
        assert pool.pending == 0
        assert await pool.run(threading.get_ident) not in loop_threads  # a worker thread, not the loop
        return done, refused.value.message, refused.value.headers

    done, message, headers = asyncio.run(scenario())
    assert done == [1, 2] and "busy with 2 heavy requests" in message and headers == {"Retry-After": "5"}
    assert Busy.status_code == 503
