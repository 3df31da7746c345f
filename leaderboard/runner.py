"""Run an agent on benchmark episodes: plan, execute in isolated workers, record, resume.

Every episode has a seed derived from (run seed, benchmark, task, episode index) alone, so the
same command yields the same episodes whatever the number of workers or the executor. Episodes
are grouped in chunks of ``batch_size`` episodes of one task; a worker runs a chunk's envs in
lockstep so the agent acts on a batch. A failed episode (exception, or a worker process that
died) is retried once, then recorded with ``status: "error"``; it is never dropped.
"""

from __future__ import annotations

import functools
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym

from gea_api.pool import EnvCache, JobFailed, WorkerPool, limit_threads, limit_torch_threads, take_job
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
        self._envs: EnvCache[list[gym.Env]] = EnvCache(self.MAX_CACHED_TASKS, close=_close_envs)

    def _envs_for(self, env_id: str, split: str, count: int) -> list[gym.Env]:
        envs = self._envs.get(f"{env_id}@{split}", list)
        kwargs: dict[str, Any] = {"split": split, "invalid_action": self.config.invalid_action}
        if self.config.max_steps is not None:
            kwargs["max_episode_steps"] = self.config.max_steps
        if self.config.render_size is not None:
            kwargs["render_size"] = self.config.render_size
        while len(envs) < count:
            envs.append(gym.make(env_id, **kwargs))
        return envs[:count]  # a smaller chunk (a retry, the last of a task) leaves the rest cached

    def run(self, chunk: list[EpisodeItem]) -> Iterator[Event]:
        try:
            envs = self._envs_for(chunk[0].env_id, chunk[0].split, len(chunk))
        except Exception:  # noqa: BLE001 - the env could not be built: every episode failed
            self._envs.discard(f"{chunk[0].env_id}@{chunk[0].split}")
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
                        end=episode_end(success, truncated, info),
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
        self._envs.close()


def episode_end(success: bool, truncated: bool, info: dict[str, Any]) -> str:
    """Why an episode stopped, for the record's ``end``: a success, the time limit, the failure the
    env names in ``info["failure"]`` (Home's wrong pick or collisions), or any other termination."""
    if success:
        return "success"
    failure = info.get("failure")
    if isinstance(failure, str) and failure:
        return failure
    return "time_limit" if truncated else "terminated"


def _close_envs(envs: list[gym.Env]) -> None:
    for env in envs:
        env.close()


# -- executors ---------------------------------------------------------------------------------
OnEvent = Callable[[Event], None]


# Chunks sent to a worker ahead of the one it runs. With one, the worker starts its next episode
# while the main process records (fsyncs) the last one and picks the next chunk; without, it
# waited for that round trip after every episode (~5 ms an fsync: a tenth of a short episode).
PIPELINE_DEPTH = 2


def chunk_env_id(chunk: list[EpisodeItem]) -> str:
    """What a worker builds for a chunk (building a simulator can cost more than an episode)."""
    return chunk[0].env_id


class LocalExecutor:
    """Worker processes on this machine: a :class:`gea_api.pool.WorkerPool` of ``ChunkRunner``s."""

    def __init__(self, workers: int):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers

    def run(self, queue: deque[list[EpisodeItem]], config: RunConfig, on_event: OnEvent) -> None:
        def on_failed(failure: JobFailed[list[EpisodeItem]]) -> None:
            """The chunk's episodes without an event failed (an episode's own failure is an event)."""
            reported = {payload["episode"] if kind == "record" else payload[0].episode
                        for kind, payload in failure.events}
            why = failure.error or f"worker process died (exit code {failure.exitcode}) while running this episode"
            for item in failure.job:
                if item.episode not in reported:
                    on_event(("failed", (item, why)))

        pool = WorkerPool(self.workers, functools.partial(ChunkRunner, config), pipeline_depth=PIPELINE_DEPTH)
        pool.run(queue, chunk_env_id, lambda chunk, event: on_event(event), on_failed)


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
                    chunk = take_job(queue, last_env[index], running, chunk_env_id)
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
        limit_threads()
        self.runner = ChunkRunner(config)
        limit_torch_threads()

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
