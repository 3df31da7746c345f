"""Worker processes that run jobs of episodes: the one pool of ``gea-leaderboard run`` and ``gea-collect``.

A job is a picklable batch of work (the leaderboard's chunk of episodes, gea-collect's chunk of
expert attempts). Each worker is a *spawned* process (no simulator or GL state crosses a fork)
that builds one :class:`JobRunner` and keeps it, with its :class:`EnvCache`, across jobs; it
streams the events of a job back as they happen, over a pipe of its own, so a dead worker is
pinned on the job it was running. What a job and its events mean, and what a failure costs
(a retry, an error record, a failed attempt), is the caller's: the pool reports
:class:`JobFailed` with the events already received and starts a new worker in place of a dead one.
Collection is a run like an evaluation, with a runner that records what it sees (the idea of
LeRobot's ``eval_policy(..., return_episode_data=True)``).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import sys
import traceback
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable, Iterable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from typing import Any, Generic, Protocol, TypeVar

Event = tuple[str, Any]
Job = TypeVar("Job")
Value = TypeVar("Value")


class JobRunner(Protocol):
    """Lives in one worker; runs its jobs one after another."""

    def run(self, job: Any) -> Iterable[Event]: ...

    def close(self) -> None: ...


@dataclass
class JobFailed(Generic[Job]):
    """A job that did not finish: its runner raised (``error``, the traceback; the worker lives on)
    or its worker process died (``exitcode``). ``events`` are those it sent before."""

    job: Job
    events: list[Event]
    error: str | None = None
    exitcode: int | None = None


class EnvCache(Generic[Value]):
    """The envs (or whatever is costly to build per task) of the last ``capacity`` keys a worker used.

    Building a simulator can cost more than an episode, and a worker mostly gets jobs of the task
    it ran last; ``close`` is called on what falls out.
    """

    def __init__(self, capacity: int, close: Callable[[Value], None]):
        self.capacity, self._close = capacity, close
        self._items: OrderedDict[Hashable, Value] = OrderedDict()

    def get(self, key: Hashable, build: Callable[[], Value]) -> Value:
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]
        while len(self._items) >= self.capacity:  # make room first: never two sets of envs too many
            self._close(self._items.popitem(last=False)[1])
        value = self._items[key] = build()
        return value

    def discard(self, key: Hashable) -> None:
        """Close and forget ``key``'s value (its state is unknown after an error)."""
        if key in self._items:
            self._close(self._items.pop(key))

    def close(self) -> None:
        while self._items:
            self._close(self._items.popitem(last=False)[1])


def limit_threads() -> None:
    # On 2 cores, one torch thread per process is several times faster than two. The variable
    # is read when torch starts, so an agent that imports torch later gets one thread too;
    # importing torch here would cost every worker seconds of start-up for agents that never
    # use it (random, expert: most of a short BabyAI run).
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    limit_torch_threads()


def limit_torch_threads() -> None:
    """One torch thread, if torch is loaded (it ignores OMP_NUM_THREADS set after it started)."""
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def _die_with_parent() -> None:
    # Linux: a worker whose coordinator was killed (kill -9) dies too, instead of finishing its job
    # and writing output (a gea-collect shard) beside the rerun that replaces the coordinator.
    with contextlib.suppress(Exception):
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def _worker_main(conn: Connection, make_runner: Callable[[], JobRunner]) -> None:
    limit_threads()
    _die_with_parent()
    runner = make_runner()
    limit_torch_threads()  # the runner (its agent, its expert) may have imported torch
    try:
        while True:
            job = conn.recv()
            if job is None:
                break
            try:
                for event in runner.run(job):
                    conn.send(("event", event))
            except Exception:  # noqa: BLE001 - the coordinator decides what the job's failure costs
                conn.send(("error", traceback.format_exc(limit=4)))
            else:
                conn.send(("done", None))
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        runner.close()


def take_job(queue: deque[Job], last_key: Hashable | None, running: set[Hashable],
             key: Callable[[Job], Hashable]) -> Job:
    """The next job for a worker: of the task it has envs for, else of a task no other worker is
    running, else the first."""
    for wanted in (lambda job: key(job) == last_key, lambda job: key(job) not in running):
        for index, job in enumerate(queue):
            if wanted(job):
                del queue[index]
                return job
    return queue.popleft()


@dataclass
class _Worker:
    process: Any
    conn: Connection
    # Sent and not yet done, oldest first. The worker runs them in order, so only the oldest
    # has started; the others are only in its pipe.
    jobs: deque[Any] = field(default_factory=deque)
    events: list[Event] = field(default_factory=list)  # of the oldest job
    last_key: Hashable | None = None


class WorkerPool(Generic[Job]):
    """``workers`` spawned processes, each running ``make_runner()`` (a picklable callable) once.

    ``pipeline_depth`` jobs at most are sent to a worker at a time: with 2, a worker starts its
    next job while the coordinator records the last one (an fsync is ~5 ms, a tenth of a short
    episode), instead of waiting for that round trip.
    """

    def __init__(self, workers: int, make_runner: Callable[[], JobRunner], pipeline_depth: int = 1):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers, self.make_runner, self.pipeline_depth = workers, make_runner, pipeline_depth
        self._ctx = mp.get_context("spawn")

    def run(
        self,
        queue: deque[Job],
        key: Callable[[Job], Hashable],
        on_event: Callable[[Job, Event], None],
        on_failed: Callable[[JobFailed[Job]], None],
        on_done: Callable[[Job, list[Event]], None] = lambda job, events: None,
        refill: Callable[[], Iterable[Job]] | None = None,
    ) -> None:
        """Run the jobs of ``queue`` until it is empty and every worker idle.

        The callbacks run in this process and may add jobs to ``queue`` (a retry); ``refill``, if
        given, is asked for new jobs before each assignment (work that depends on results so far).
        ``key(job)`` names what a worker must build for it (the env id, the task): a worker gets
        jobs of its last key first. An exception from a callback stops the run (the workers are
        told to stop, then killed if they do not within 10 s).
        """
        if refill is not None:
            queue.extend(refill())
        size = self.workers if refill is not None else min(self.workers, len(queue))
        pool = [self._start() for _ in range(size)]
        try:
            while True:
                if refill is not None:
                    queue.extend(refill())
                self._assign(pool, queue, key)
                busy = [w for w in pool if w.jobs]
                if not busy:
                    if queue:  # every send failed and the workers were replaced: assign again
                        continue
                    return
                ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy])
                for worker in busy:
                    if worker.conn in ready or worker.process.sentinel in ready:
                        self._drain(worker, on_event, on_done, on_failed)
                        if worker.jobs and not worker.process.is_alive():
                            self._drain(worker, on_event, on_done, on_failed)  # sent just before it died
                            if worker.jobs:
                                self._crashed(worker, queue, on_failed)
                                pool[pool.index(worker)] = self._start()
        finally:
            self._stop(pool)

    def _start(self) -> _Worker:
        parent, child = self._ctx.Pipe()
        process = self._ctx.Process(target=_worker_main, args=(child, self.make_runner), daemon=True)
        process.start()
        child.close()
        return _Worker(process, parent)

    def _assign(self, pool: list[_Worker], queue: deque[Job], key: Callable[[Job], Hashable]) -> None:
        """Give every idle worker a job, then each a job ahead while the queue still holds one per
        worker (near the end a job waiting behind another would idle a worker)."""
        for depth in range(1, self.pipeline_depth + 1):
            for index, worker in enumerate(pool):
                if not queue or len(worker.jobs) >= depth or (depth > 1 and len(queue) < len(pool)):
                    continue
                if not worker.jobs and not worker.process.is_alive():
                    worker = pool[index] = self._start()
                running = {key(job) for w in pool if w is not worker for job in w.jobs}
                job = take_job(queue, worker.last_key, running, key)
                try:
                    worker.conn.send(job)
                except (BrokenPipeError, OSError):
                    # It died since it was last seen alive (a job ahead goes to a worker that may
                    # be dying in its current one): the job never reached it.
                    queue.appendleft(job)
                    if not worker.jobs:  # nothing running to report its death: replace it
                        pool[index] = self._start()  # (it gets work on the next call)
                    continue  # else its death is seen by run()'s wait(), and handled there
                worker.jobs.append(job)
                worker.last_key = key(job)

    @staticmethod
    def _drain(worker: _Worker, on_event: Callable[[Any, Event], None], on_done: Callable[[Any, list[Event]], None],
               on_failed: Callable[[JobFailed[Any]], None]) -> None:
        while worker.jobs and worker.conn.poll():
            try:
                kind, payload = worker.conn.recv()
            except (EOFError, OSError):
                return
            job = worker.jobs[0]
            if kind == "event":
                worker.events.append(payload)
                on_event(job, payload)
                continue
            worker.jobs.popleft()
            events, worker.events = worker.events, []
            if kind == "done":
                on_done(job, events)
            else:
                on_failed(JobFailed(job, events, error=payload))

    @staticmethod
    def _crashed(worker: _Worker, queue: deque[Any], on_failed: Callable[[JobFailed[Any]], None]) -> None:
        """The oldest job failed; the jobs behind it never started, so they go back to the queue's
        front as they were (no attempt spent)."""
        running = worker.jobs.popleft()
        queue.extendleft(reversed(worker.jobs))
        worker.jobs.clear()
        worker.conn.close()
        on_failed(JobFailed(running, worker.events, exitcode=worker.process.exitcode))

    @staticmethod
    def _stop(pool: list[_Worker]) -> None:
        for worker in pool:
            with contextlib.suppress(BrokenPipeError, OSError):
                worker.conn.send(None)
        for worker in pool:
            worker.process.join(timeout=10)
            if worker.process.is_alive():
                worker.process.kill()
