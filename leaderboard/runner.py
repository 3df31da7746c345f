"""Run an agent on benchmark episodes: plan, execute in isolated workers, record, resume.

Every episode has a seed derived from (run seed, benchmark, task, episode index) alone, so the
same command yields the same episodes whatever the number of workers or the executor. Episodes
are grouped in chunks of ``batch_size`` episodes of one task; a worker runs a chunk's envs in
lockstep so the agent acts on a batch. A failed episode (exception, or a worker process that
died) is retried once, then recorded with ``status: "error"``; it is never dropped.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

import gymnasium as gym

from gea_api.seeding import episode_seed  # shared with gea-collect; re-exported here
from gea_envs.benchmarks import BenchmarksFile, load_benchmarks
from gea_envs.core import InvalidActionMode
from leaderboard.results import EpisodeRecord

MAX_ATTEMPTS = 2  # first try + one retry


@dataclass(frozen=True)
class EpisodeItem:
    benchmark: str
    task: str
    split: str
    episode: int
    seed: int
    env_id: str
    attempts: int = 1


@dataclass
class RunConfig:
    """What a worker needs to run episodes (picklable, sent to every worker)."""

    agent: str
    benchmarks_file: str
    max_steps: int | None = None
    video_dir: str | None = None
    video_episodes: int = 0
    render_size: int | None = None
    # "raise": an invalid text action fails the episode (retried, then an error record);
    # "noop": it is a counted no-op step (the env's info["invalid_action"]), so the episode is scored.
    invalid_action: InvalidActionMode = "raise"


def plan_episodes(
    benchmarks: BenchmarksFile, tasks: dict[str, list[str]], split: str, episodes: dict[str, int], run_seed: int
) -> list[EpisodeItem]:
    """All episodes of a run, in a fixed order (benchmark, task, index)."""
    items = []
    for key, task_names in tasks.items():
        bench = benchmarks.benchmark(key)
        bench.check_split(split)
        for task in task_names:
            env_id = bench.env_id(task)
            for index in range(episodes[key]):
                items.append(EpisodeItem(key, task, split, index, episode_seed(run_seed, key, task, index), env_id))
    return items


def make_chunks(items: list[EpisodeItem], batch_size: int) -> list[list[EpisodeItem]]:
    chunks: list[list[EpisodeItem]] = []
    for item in items:
        if chunks and len(chunks[-1]) < batch_size and chunks[-1][0].env_id == item.env_id:
            chunks[-1].append(item)
        else:
            chunks.append([item])
    return chunks


# -- inside a worker ---------------------------------------------------------------------------
Event = tuple[str, Any]  # ("record", EpisodeRecord dict) | ("failed", (EpisodeItem, message))


class ChunkRunner:
    """Runs chunks of episodes with one agent, reusing envs across chunks of the same task."""

    MAX_CACHED_TASKS = 2

    def __init__(self, config: RunConfig):
        from gea_api.agents import make_agent
        from gea_envs import register_benchmarks

        self.config = config
        self.benchmarks = load_benchmarks(config.benchmarks_file)
        register_benchmarks(self.benchmarks)
        self.agent = make_agent(config.agent)
        self._envs: dict[str, list[gym.Env]] = {}

    def _envs_for(self, env_id: str, split: str, count: int) -> list[gym.Env]:
        key = f"{env_id}@{split}"
        envs = self._envs.pop(key, [])
        while len(self._envs) >= self.MAX_CACHED_TASKS:
            for env in self._envs.pop(next(iter(self._envs))):
                env.close()
        kwargs: dict[str, Any] = {"split": split, "invalid_action": self.config.invalid_action}
        if self.config.max_steps is not None:
            kwargs["max_episode_steps"] = self.config.max_steps
        if self.config.render_size is not None:
            kwargs["render_size"] = self.config.render_size
        while len(envs) < count:
            envs.append(gym.make(env_id, **kwargs))
        self._envs[key] = envs
        return envs[:count]  # a smaller chunk (a retry, the last of a task) leaves the rest cached

    def run(self, chunk: list[EpisodeItem]) -> Iterator[Event]:
        try:
            envs = self._envs_for(chunk[0].env_id, chunk[0].split, len(chunk))
        except Exception:  # noqa: BLE001 - the env could not be built: every episode failed
            self._envs.pop(f"{chunk[0].env_id}@{chunk[0].split}", None)
            message = traceback.format_exc(limit=4)
            for item in chunk:
                yield ("failed", (item, message))
            return
        yield from self._run_lockstep(chunk, envs)

    def _run_lockstep(self, chunk: list[EpisodeItem], envs: list[gym.Env]) -> Iterator[Event]:
        from gea_envs import spec_of
        from leaderboard.metrics import normalized_score

        active: dict[int, dict[str, Any]] = {}
        for slot, (item, env) in enumerate(zip(chunk, envs, strict=True)):
            try:
                obs, info = env.reset(seed=item.seed)
                self.agent.reset(slot, spec_of(env), env, item.seed)
            except Exception:  # noqa: BLE001
                yield ("failed", (item, traceback.format_exc(limit=4)))
                continue
            frames = [obs["rgb"]] if item.episode < self.config.video_episodes else None
            active[slot] = dict(item=item, env=env, obs=obs, info=info, ret=0.0, length=0, invalid=0,
                                start=time.perf_counter(), frames=frames)
        while active:
            slots = list(active)
            try:
                actions = self.agent.act([active[s]["obs"] for s in slots], slots)
                if len(actions) != len(slots):
                    raise ValueError(f"agent returned {len(actions)} actions for {len(slots)} observations")
            except Exception:  # noqa: BLE001 - the agent failed: every running episode failed
                message = traceback.format_exc(limit=4)
                for s in slots:
                    yield ("failed", (active.pop(s)["item"], message))
                return
            for slot, action in zip(slots, actions, strict=True):
                state = active[slot]
                try:
                    obs, reward, terminated, truncated, info = state["env"].step(action)
                except Exception:  # noqa: BLE001
                    yield ("failed", (active.pop(slot)["item"], traceback.format_exc(limit=4)))
                    continue
                state.update(obs=obs, info=info)
                state["ret"] += float(reward)
                state["length"] += 1
                state["invalid"] += int(bool(info.get("invalid_action", False)))
                if state["frames"] is not None:
                    state["frames"].append(obs["rgb"])
                if terminated or truncated:
                    del active[slot]
                    item: EpisodeItem = state["item"]
                    success = bool(info.get("success", False))
                    bench = self.benchmarks.benchmark(item.benchmark)
                    record = EpisodeRecord(
                        benchmark=item.benchmark, task=item.task, split=item.split, episode=item.episode,
                        seed=item.seed, status="ok", success=success, episode_return=state["ret"],
                        length=state["length"],
                        normalized_score=normalized_score(bench, item.task, success, state["ret"]),
                        invalid_actions=state["invalid"], wall_time_s=round(time.perf_counter() - state["start"], 4),
                        sim_seed=state["env"].unwrapped.sim_seed, instruction=obs["instruction"],
                        attempts=item.attempts,
                        video=self._save_video(item, state["frames"]),
                    )
                    yield ("record", asdict(record))

    def _save_video(self, item: EpisodeItem, frames: list | None) -> str | None:
        if frames is None or self.config.video_dir is None:
            return None
        import imageio.v2 as imageio

        rel = Path("videos") / item.benchmark / item.task / f"episode{item.episode:04d}.mp4"
        path = Path(self.config.video_dir) / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.mp4")
        # macro_block_size=1: frame sizes need not be multiples of 16.
        imageio.mimwrite(tmp, frames, fps=10, macro_block_size=1)
        tmp.replace(path)
        return str(rel)

    def close(self) -> None:
        for envs in self._envs.values():
            for env in envs:
                env.close()
        self._envs.clear()


def _limit_threads() -> None:
    # On 2 cores, one torch thread per process is several times faster than two. The variable
    # is read when torch starts, so an agent that imports torch later gets one thread too;
    # importing torch here would cost every worker seconds of start-up for agents that never
    # use it (random, expert: most of a short BabyAI run).
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _limit_torch_threads()


def _limit_torch_threads() -> None:
    """One torch thread, if torch is loaded (it ignores OMP_NUM_THREADS set after it started)."""
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def _worker_main(conn: Connection, config: RunConfig) -> None:
    _limit_threads()
    runner = ChunkRunner(config)
    _limit_torch_threads()  # the agent may have imported torch
    try:
        while True:
            chunk = conn.recv()
            if chunk is None:
                break
            for event in runner.run(chunk):
                conn.send(event)
            conn.send(("chunk_done", None))
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        runner.close()


# -- executors ---------------------------------------------------------------------------------
OnEvent = Callable[[Event], None]


# Chunks sent to a worker ahead of the one it runs. With one, the worker starts its next episode
# while the main process records (fsyncs) the last one and picks the next chunk; without, it
# waited for that round trip after every episode (~5 ms an fsync: a tenth of a short episode).
PIPELINE_DEPTH = 2


@dataclass
class _Worker:
    process: Any
    conn: Connection
    # Sent and not yet done, oldest first. The worker runs them in order, so only the oldest
    # has started; the others are only in its pipe.
    chunks: deque[list[EpisodeItem]] = field(default_factory=deque)
    reported: set[int] = field(default_factory=set)  # episodes of the oldest chunk with an event
    last_env_id: str | None = None


def take_chunk(queue: deque[list[EpisodeItem]], last_env_id: str | None, running: set[str]) -> list[EpisodeItem]:
    """The next chunk for a worker: of the task it has envs for, else of a task no other worker
    is running, else the first. Building a simulator can cost more than an episode."""
    for wanted in (lambda c: c[0].env_id == last_env_id, lambda c: c[0].env_id not in running):
        for index, chunk in enumerate(queue):
            if wanted(chunk):
                del queue[index]
                return chunk
    return queue.popleft()


class LocalExecutor:
    """Worker processes on this machine (spawned: no simulator/GL state crosses a fork)."""

    def __init__(self, workers: int):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        self._ctx = mp.get_context("spawn")

    def _start(self, config: RunConfig) -> _Worker:
        parent, child = self._ctx.Pipe()
        process = self._ctx.Process(target=_worker_main, args=(child, config), daemon=True)
        process.start()
        child.close()
        return _Worker(process, parent)

    def _assign(self, pool: list[_Worker], queue: deque[list[EpisodeItem]], config: RunConfig) -> None:
        """Give every idle worker a chunk, then each a chunk ahead while the queue still holds
        one per worker (near the end a chunk waiting behind another would idle a worker)."""
        for depth in range(1, PIPELINE_DEPTH + 1):
            for index, worker in enumerate(pool):
                if not queue or len(worker.chunks) >= depth or (depth > 1 and len(queue) < len(pool)):
                    continue
                if not worker.chunks and not worker.process.is_alive():
                    worker = pool[index] = self._start(config)
                running = {c[0].env_id for w in pool if w is not worker for c in w.chunks}
                chunk = take_chunk(queue, worker.last_env_id, running)
                try:
                    worker.conn.send(chunk)
                except (BrokenPipeError, OSError):
                    # It died since it was last seen alive (a chunk ahead goes to a worker that
                    # may be dying in its current one): the chunk never reached it.
                    queue.appendleft(chunk)
                    if not worker.chunks:  # nothing running to report its death: replace it
                        pool[index] = self._start(config)  # (it gets work on the next call)
                    continue  # else its death is seen by run()'s wait(), and handled there
                worker.chunks.append(chunk)
                worker.last_env_id = chunk[0].env_id

    def run(self, queue: deque[list[EpisodeItem]], config: RunConfig, on_event: OnEvent) -> None:
        pool = [self._start(config) for _ in range(min(self.workers, len(queue)))]
        try:
            while queue or any(w.chunks for w in pool):
                self._assign(pool, queue, config)
                busy = [w for w in pool if w.chunks]
                if not busy:  # every send failed and the workers were replaced: assign again
                    continue
                ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy])
                for worker in busy:
                    if worker.conn in ready or worker.process.sentinel in ready:
                        self._drain(worker, on_event)
                        if worker.chunks and not worker.process.is_alive():
                            self._drain(worker, on_event)  # events sent just before it died
                            self._crashed(worker, queue, on_event)
                            pool[pool.index(worker)] = self._start(config)
        finally:
            for worker in pool:
                try:
                    worker.conn.send(None)
                except (BrokenPipeError, OSError):
                    pass
            for worker in pool:
                worker.process.join(timeout=10)
                if worker.process.is_alive():
                    worker.process.kill()

    @staticmethod
    def _drain(worker: _Worker, on_event: OnEvent) -> None:
        while worker.chunks and worker.conn.poll():
            try:
                kind, payload = worker.conn.recv()
            except (EOFError, OSError):
                return
            if kind == "chunk_done":
                worker.chunks.popleft()
                worker.reported = set()
                continue
            item_episode = payload["episode"] if kind == "record" else payload[0].episode
            worker.reported.add(item_episode)
            on_event((kind, payload))

    @staticmethod
    def _crashed(worker: _Worker, queue: deque[list[EpisodeItem]], on_event: OnEvent) -> None:
        """The oldest chunk's episodes without an event failed; the chunks behind it never
        started, so they go back to the queue's front as they were (no attempt spent)."""
        code = worker.process.exitcode
        running = worker.chunks.popleft()
        queue.extendleft(reversed(worker.chunks))
        worker.chunks.clear()
        for item in running:
            if item.episode not in worker.reported:
                on_event(("failed", (item, f"worker process died (exit code {code}) while running this episode")))


class RayExecutor:
    """The same chunks on Ray actors (one ``ChunkRunner`` each, so envs are reused as locally):
    a user with a cluster runs the same command across nodes. A dead actor is replaced and its
    chunk's episodes fail (and are retried) as with a dead local worker."""

    def __init__(self, workers: int, address: str | None = None):
        from gea_envs._deps import require

        self.ray = require("ray", "ray", "The Ray executor")
        self.workers = workers
        self.address = address

    def run(self, queue: deque[list[EpisodeItem]], config: RunConfig, on_event: OnEvent) -> None:
        ray = self.ray
        started_here = not ray.is_initialized()
        if started_here:
            ray.init(address=self.address, num_cpus=None if self.address else self.workers,
                     include_dashboard=False, log_to_driver=False, logging_level="ERROR")
        actor_cls = ray.remote(num_cpus=1, max_restarts=0)(_RayChunkRunner)
        actors = [actor_cls.remote(config) for _ in range(min(self.workers, len(queue)))]
        last_env: dict[int, str | None] = {i: None for i in range(len(actors))}
        pending: dict[Any, tuple[int, list[EpisodeItem]]] = {}
        try:
            while queue or pending:
                idle = [i for i in range(len(actors)) if i not in {a for a, _ in pending.values()}]
                for index in idle:
                    if not queue:
                        break
                    running = {c[0].env_id for _, c in pending.values()}
                    chunk = take_chunk(queue, last_env[index], running)
                    last_env[index] = chunk[0].env_id
                    pending[actors[index].run.remote(chunk)] = (index, chunk)
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    index, chunk = pending.pop(ref)
                    try:
                        events = ray.get(ref)
                    except Exception as err:  # noqa: BLE001 - the actor's process died
                        events = [("failed", (item, f"ray worker failed: {type(err).__name__}: {err}"))
                                  for item in chunk]
                        actors[index], last_env[index] = actor_cls.remote(config), None
                    for event in events:
                        on_event(event)
        finally:
            for actor in actors:
                ray.kill(actor)
            if started_here:
                ray.shutdown()


class _RayChunkRunner:
    def __init__(self, config: RunConfig):
        _limit_threads()
        self.runner = ChunkRunner(config)
        _limit_torch_threads()

    def run(self, chunk: list[EpisodeItem]) -> list[Event]:
        return list(self.runner.run(chunk))


def execute(
    items: list[EpisodeItem],
    config: RunConfig,
    executor: LocalExecutor | RayExecutor,
    batch_size: int,
    on_record: Callable[[EpisodeRecord], None],
) -> None:
    """Run ``items``; every item ends as exactly one record (``ok``, or ``error`` after a retry)."""
    queue: deque[list[EpisodeItem]] = deque(make_chunks(items, batch_size))

    def on_event(event: Event) -> None:
        kind, payload = event
        if kind == "record":
            on_record(EpisodeRecord(**payload))
            return
        item, message = payload
        if item.attempts < MAX_ATTEMPTS:
            queue.append([EpisodeItem(**{**asdict(item), "attempts": item.attempts + 1})])
            return
        on_record(EpisodeRecord(
            benchmark=item.benchmark, task=item.task, split=item.split, episode=item.episode, seed=item.seed,
            status="error", attempts=item.attempts, error=message.strip()[-2000:],
        ))

    executor.run(queue, config, on_event)
