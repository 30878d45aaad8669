"""Heavy planning in worker processes (``hide serve --heavy-processes``).

Big-grid planning in the heavy *thread* pool shares the GIL with the event loop and the light threads: every
small request waits for it in turn. In worker processes it shares nothing, and a job past its time budget is
ended by killing its process (a thread cannot be stopped).

Each worker is ``python -m hide.server.worker`` with this server's :class:`ServerConfig` (JSON, in the
environment), its own registry view and caches, started on first use. Requests and answers travel over its
stdin/stdout as length-prefixed frames — JSON and response bytes, never pickles:

* request: ``{"route": "subgoal" | "plan_path" | "subgoal_map", "budget_s": s}`` ``\\n`` the request's JSON;
* answer: ``0`` + the response body, or ``1`` + ``{"status", "code", "message", "field", "headers"}``.

A worker that crashes or is killed is replaced; its request gets a 503 (``worker_lost``) or, past the budget,
``time_budget_exceeded``. Published models reach the workers within their reference cache's ``ref_ttl_s``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import struct
import sys
import time
from typing import Any, BinaryIO

from hide.server.errors import ApiError
from hide.server.pool import budget_error

WORKER_CONFIG_ENV = "HIDE_HEAVY_WORKER_CONFIG"
"""Environment variable through which a worker process receives its :class:`ServerConfig` (JSON)."""
MAX_FRAME = 1 << 30
"""Largest frame either side accepts (a 512×512 value map is ~3 MB of JSON)."""
_LEN = struct.Struct(">I")


def write_frame(out: BinaryIO, payload: bytes) -> None:
    """One frame on a blocking binary stream (the worker's side)."""
    out.write(_LEN.pack(len(payload)) + payload)
    out.flush()


def read_frame(inp: BinaryIO) -> bytes | None:
    """One frame from a blocking binary stream; ``None`` at end of stream."""
    head = inp.read(_LEN.size)
    if len(head) < _LEN.size:
        return None
    (n,) = _LEN.unpack(head)
    if n > MAX_FRAME:
        raise ValueError(f"frame of {n} bytes exceeds {MAX_FRAME}")
    body = inp.read(n)
    if len(body) < n:
        return None
    return body


class _Worker:
    def __init__(self, proc: asyncio.subprocess.Process) -> None:
        self.proc = proc

    async def request(self, payload: bytes) -> bytes:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(_LEN.pack(len(payload)) + payload)
        await self.proc.stdin.drain()
        head = await self.proc.stdout.readexactly(_LEN.size)
        (n,) = _LEN.unpack(head)
        if n > MAX_FRAME:
            raise ConnectionError(f"worker frame of {n} bytes")
        return await self.proc.stdout.readexactly(n)

    def kill(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            self.proc.kill()


class ProcessPool:
    """``workers`` worker processes, at most ``workers + queue`` admitted jobs, ``budget_s`` per job (as
    :class:`hide.server.pool.WorkPool`, whose ``admitted``/``full`` it mirrors)."""

    def __init__(self, workers: int, queue: int, budget_s: float, config_json: str) -> None:
        if workers < 1 or queue < 0 or budget_s <= 0:
            raise ValueError(f"bad pool limits: workers={workers}, queue={queue}, budget_s={budget_s}")
        self.workers, self.capacity, self.budget_s = workers, workers + queue, float(budget_s)
        self._config_json = config_json
        self._admitted = 0
        self._idle: asyncio.Queue[_Worker] | None = None
        self._all: list[_Worker] = []
        self._starting: asyncio.Lock | None = None
        self._tasks: set[asyncio.Future[Any]] = set()

    @property
    def admitted(self) -> int:
        return self._admitted

    def full(self) -> bool:
        return self._admitted >= self.capacity

    async def _spawn(self) -> _Worker:
        env = {**os.environ, WORKER_CONFIG_ENV: self._config_json}
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "hide.server.worker", stdin=asyncio.subprocess.PIPE,
            stdout=asyncio.subprocess.PIPE, env=env, limit=MAX_FRAME)
        worker = _Worker(proc)
        try:
            assert proc.stdout is not None
            head = await asyncio.wait_for(proc.stdout.readexactly(_LEN.size), 120)
            ready = await proc.stdout.readexactly(_LEN.unpack(head)[0])
        except (TimeoutError, asyncio.IncompleteReadError) as exc:
            worker.kill()
            raise ApiError(503, "worker_unavailable", "a heavy worker process did not start; retry shortly",
                           headers={"Retry-After": "1"}) from exc
        if ready != b"ready":
            worker.kill()
            raise ApiError(503, "worker_unavailable", f"a heavy worker process said {ready[:80]!r} at start")
        self._all.append(worker)
        return worker

    async def start(self) -> None:
        """Start the workers now (the app's startup) rather than on the first heavy request."""
        await self._ensure_started()

    async def _ensure_started(self) -> asyncio.Queue[_Worker]:
        if self._starting is None:
            self._starting = asyncio.Lock()
        async with self._starting:
            if self._idle is None:
                idle: asyncio.Queue[_Worker] = asyncio.Queue()
                for _ in range(self.workers):
                    idle.put_nowait(await self._spawn())
                self._idle = idle
        return self._idle

    async def _replace(self, worker: _Worker) -> None:
        worker.kill()
        with contextlib.suppress(ValueError):
            self._all.remove(worker)
        with contextlib.suppress(ProcessLookupError, ChildProcessError):
            await worker.proc.wait()
        assert self._idle is not None
        try:
            self._idle.put_nowait(await self._spawn())
        except ApiError:
            # could not start one now: the pool runs one worker short until the next replacement
            pass

    async def run(self, route: str, request_json: bytes) -> bytes:
        """The response body of ``route`` for ``request_json`` from a worker; its errors as :class:`ApiError`."""
        if self.full():
            raise ApiError(503, "overloaded", f"the server is busy ({self._admitted} heavy requests in progress, the "
                           f"limit is {self.capacity}); retry shortly", headers={"Retry-After": "1"})
        self._admitted += 1
        deadline = time.monotonic() + self.budget_s
        try:
            idle = await self._ensure_started()
            try:
                worker = await asyncio.wait_for(idle.get(), max(deadline - time.monotonic(), 0.001))
            except TimeoutError as exc:
                raise budget_error(self.budget_s) from exc
            header = json.dumps({"route": route, "budget_s": max(deadline - time.monotonic(), 0.001)}).encode()
            healthy = False
            try:
                # a little grace beyond the budget: a job that checks its deadline reports it itself
                answer = await asyncio.wait_for(worker.request(header + b"\n" + request_json),
                                                max(deadline - time.monotonic(), 0.001) + 0.5)
                healthy = True
            except TimeoutError as exc:
                raise budget_error(self.budget_s) from exc  # a runaway job: its process is killed (below)
            except (asyncio.IncompleteReadError, ConnectionError, BrokenPipeError) as exc:
                raise ApiError(503, "worker_lost", "the worker process planning this request ended; retry",
                               headers={"Retry-After": "1"}) from exc
            finally:
                if healthy:
                    idle.put_nowait(worker)
                else:  # timed out, died, or the request was cancelled mid-job: a fresh process takes its place
                    self._background(self._replace(worker))
        finally:
            self._admitted -= 1
        if answer[:1] == b"0":
            return answer[1:]
        err: dict[str, Any] = json.loads(answer[1:])
        raise ApiError(int(err["status"]), str(err["code"]), str(err["message"]), err.get("field"), err.get("headers"))

    def _background(self, coro: Any) -> None:
        task = asyncio.ensure_future(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    def shutdown(self) -> None:
        for worker in self._all:
            worker.kill()
