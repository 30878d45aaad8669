"""CPU work off the event loop: a bounded worker pool with a per-request time budget.

Planning (MVProp, line of sight, the window network) and publishing (verify, rebuild, write) run in
``workers`` threads — numba and torch release the GIL, so the event loop keeps answering ``/healthz``
and reading requests while they run. At most ``workers + queue`` jobs are admitted at once; the next
one is refused at once with ``503 overloaded`` (``Retry-After``), so a burst cannot queue unbounded
work. Each job gets a :class:`Deadline`: loops (``/v1/plan_path``) check it between steps, and a caller
that waits longer than the budget gets ``503 time_budget_exceeded`` (the slot is released only when
the thread really finishes, so the admitted work stays bounded).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import threading
import time
from collections.abc import AsyncIterator, Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

from hide.server.errors import ApiError

T = TypeVar("T")


class BudgetExceeded(Exception):
    """Raised inside a job whose :class:`Deadline` has passed."""


class Deadline:
    """The monotonic time by which a job must be done."""

    def __init__(self, budget_s: float) -> None:
        self.budget_s = float(budget_s)
        self.at = time.monotonic() + self.budget_s

    def remaining(self) -> float:
        return self.at - time.monotonic()

    def check(self) -> None:
        """:class:`BudgetExceeded` if the time is up."""
        if time.monotonic() > self.at:
            raise BudgetExceeded(f"the request's time budget of {self.budget_s:g} s is spent")


def budget_error(budget_s: float) -> ApiError:
    return ApiError(503, "time_budget_exceeded", f"the request needed more than this server's time budget of "
                    f"{budget_s:g} s per request; use a smaller grid or fewer steps, or retry when the server "
                    "is less busy", headers={"Retry-After": "1"})


class WorkPool:
    """``workers`` threads, at most ``workers + queue`` admitted jobs, ``budget_s`` per job."""

    def __init__(self, workers: int, queue: int, budget_s: float, *, nice: int = 0) -> None:
        if workers < 1 or queue < 0 or budget_s <= 0:
            raise ValueError(f"bad pool limits: workers={workers}, queue={queue}, budget_s={budget_s}")
        self.workers, self.capacity, self.budget_s = workers, workers + queue, float(budget_s)
        self.nice = nice
        self._executor = ThreadPoolExecutor(workers, thread_name_prefix="hide-work", initializer=self._lower)
        self._admitted = 0
        self._lock = threading.Lock()

    def _lower(self) -> None:
        # Linux schedules threads as tasks: a positive nice on this worker thread lets the event loop and the
        # light pool take the CPU first (the heavy pool's jobs still finish, later)
        if self.nice > 0 and hasattr(os, "setpriority"):
            with contextlib.suppress(OSError):
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), self.nice)

    @property
    def admitted(self) -> int:
        """Jobs running or queued now."""
        return self._admitted

    def full(self) -> bool:
        """Whether the next job would be refused now."""
        return self._admitted >= self.capacity

    def _release(self, _: Future[object]) -> None:
        with self._lock:
            self._admitted -= 1

    async def run(self, fn: Callable[[Deadline], T]) -> T:
        """Run ``fn(deadline)`` in the pool; 503 if full or over budget (see the module docstring)."""
        with self._lock:
            if self._admitted >= self.capacity:
                raise ApiError(503, "overloaded", f"the server is busy ({self._admitted} requests in progress, "
                               f"the limit is {self.capacity}); retry shortly", headers={"Retry-After": "1"})
            self._admitted += 1
        deadline = Deadline(self.budget_s)
        try:
            fut = self._executor.submit(fn, deadline)
        except BaseException:
            with self._lock:
                self._admitted -= 1
            raise
        fut.add_done_callback(self._release)
        try:
            # a little grace beyond the budget: a job that checks its deadline reports it itself
            return await asyncio.wait_for(asyncio.wrap_future(fut), self.budget_s + 0.5)
        except BudgetExceeded as exc:
            raise budget_error(self.budget_s) from exc
        except TimeoutError as exc:
            fut.cancel()  # a job still queued never starts; a running one finishes and frees its slot
            raise budget_error(self.budget_s) from exc

    def shutdown(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)


class Gate:
    """At most ``active`` holders at once (on one event loop) and ``waiting`` more in line; beyond, 503 at once.

    For uploads: each may hold up to ``max_upload_bytes`` while it is read and verified, so only a few run
    at once; the ones in line have not read their body yet (they cost a socket, no memory)."""

    def __init__(self, active: int, waiting: int, what: str) -> None:
        if active < 1 or waiting < 0:
            raise ValueError(f"bad gate limits: active={active}, waiting={waiting}")
        self._sem = asyncio.Semaphore(active)
        self.limit, self.what = active + waiting, what
        self._inside = 0

    @contextlib.asynccontextmanager
    async def enter(self) -> AsyncIterator[None]:
        if self._inside >= self.limit:
            raise ApiError(503, "overloaded", f"{self._inside} {self.what} are in progress or waiting (the limit "
                           f"is {self.limit}); retry shortly", headers={"Retry-After": "2"})
        self._inside += 1
        try:
            async with self._sem:
                yield
        finally:
            self._inside -= 1
