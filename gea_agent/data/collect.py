"""``gea-collect``: record successful expert episodes of a benchmark as GEA Parquet shards.

Usage::

    gea-collect --benchmark babyai --tasks GoToRedBall OpenDoorColor --split train --episodes 100 \\
        --out data/babyai-train [--workers 2] [--expert expert] [--seed 0] [--render-size 128]

Every attempt ``i`` of a task runs the expert from ``reset(seed=episode_seed(seed, benchmark,
task, i))`` (the leaderboard's seed function), so the episodes depend on ``(seed, benchmark,
task, i)`` alone, not on the number of workers or on interruptions. The dataset of a task is its
first ``--episodes`` *successful* attempts in attempt order; failed attempts are skipped (and
listed in the shard footers) until that many succeed or ``--max-attempts`` attempts were made.
With ``--keep-failures`` the failed attempts that ran to their end are recorded too, with their
rewards, in a second shard per chunk, ``data/<task>/failures-<start>-<stop>.parquet`` (same
columns; ``is_terminal`` false throughout; footer entries ``success: false``): offline RL's
successes-and-failures data (docs/rl.md, "Offline arms"). Readers of the dataset (gea-sft, the
span sampler) read ``attempts-*`` shards only, so they see the successes, as without the flag.
With ``--random-action-prob P`` the expert is perturbed (DART-style, :func:`run_attempt`): a random
other action runs at a fraction P of the steps while the expert's action is what the dataset records.
Attempts run in chunks; each chunk becomes one shard, written atomically, so after ``kill -9``
a rerun of the same command keeps every complete shard and runs only what is missing. A rerun
with more episodes or more tasks appends. Exit status: 0 when every task has its episodes,
1 when some task ran out of attempts (or a chunk kept failing), 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib
import json
import math
import os
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gea_api.cli import DefaultsHelpFormatter
from gea_api.datasets.native import (
    DATA_DIR,
    FORMAT,
    MANIFEST,
    SCHEMA,
    RecordedEpisode,
    encode_png,
    list_shards,
    read_footer,
    read_manifest,
    shard_name,
    write_shard,
)
from gea_api.pool import EnvCache, Event, JobFailed, WorkerPool
from gea_api.provenance import identity_changes, provenance
from gea_api.seeding import episode_seed
from gea_envs.benchmarks import BenchmarksConfigError, load_benchmarks
from gea_envs.core import as_render_size
from gea_envs.registry import active_benchmarks, register_benchmarks

GENERATOR = "gea-collect/1"
# Fields of a task's embodiment spec that say what its actions mean: a resumed collection must
# record actions in the same space (ManiSkill's pd_joint_delta_pos steps must not join a
# pd_joint_pos dataset). The spec is known once the env is built, so each chunk checks it there.
ACTION_IDENTITY = ("action_type", "action_dim", "action_low", "action_high", "control")


class DatasetMismatch(RuntimeError):
    """The env would record episodes unlike the ones already in the dataset directory."""


@dataclass(frozen=True)
class ChunkJob:
    """Attempts ``[start, stop)`` of one task: what a worker needs (picklable)."""

    benchmark: str
    task: str
    split: str
    start: int
    stop: int
    run_seed: int
    out_dir: str
    render_size: tuple[int, int]
    max_steps: int | None
    expert: str
    benchmarks_file: str
    action_identity: dict[str, Any] | None = None  # ACTION_IDENTITY of the task's recorded spec, if any
    keep_failures: bool = False  # also write the failed attempts' episodes (failures-<start>-<stop>.parquet)
    random_action_prob: float = 0.0  # DART-style perturbation: see perturbed_action
    learner: str | None = None  # DAgger: the agent that acts at the perturbed steps instead (see run_attempt)


def action_identity(spec: dict[str, Any]) -> dict[str, Any]:
    return {key: spec.get(key) for key in ACTION_IDENTITY}


# -- inside a worker ---------------------------------------------------------------------------
MAX_CACHED_ENVS = 2
# (env, expert) of the last two tasks this process ran (a pool worker, or this process with --workers 1).
_ENVS: EnvCache[tuple[Any, Any]] = EnvCache(MAX_CACHED_ENVS, close=lambda pair: pair[0].close())


class AgentExpert:
    """A leaderboard agent (e.g. ``sb3:DIR``, an RL expert) driving one env as its expert.

    The agent protocol wants ``reset`` before each episode; a new ``episode_id`` of the env
    says one began.
    """

    def __init__(self, env: Any, agent: Any):
        self.env, self.agent, self._episode = env, agent, None

    def act(self, obs: dict[str, Any]) -> Any:
        from gea_envs import spec_of

        base = self.env.unwrapped
        if base.episode_id != self._episode:
            self.agent.reset(0, spec_of(self.env), self.env, base.sim_seed)
            self._episode = base.episode_id
        return self.agent.act([obs], [0])[0]


def make_expert_for(env: Any, expert: str) -> Any:
    """``"expert"``: the domain's scripted expert; a leaderboard agent scheme such as
    ``"sb3:DIR"``: that agent; ``"module:callable"``: ``callable(env)``."""
    from gea_api.agents import known_agents, make_agent

    if expert == "expert":
        from gea_envs import make_expert

        return make_expert(env)
    module, _, attr = expert.partition(":")
    if module in known_agents() and module not in ("expert", "random"):
        return AgentExpert(env, make_agent(expert))
    if not attr:
        raise ValueError(f"--expert must be 'expert', an agent such as 'sb3:DIR', or 'module:callable', "
                         f"got {expert!r}")
    return getattr(importlib.import_module(module), attr)(env)


def _env_key(job: ChunkJob) -> str:
    env_id = load_benchmarks(job.benchmarks_file).benchmark(job.benchmark).env_id(job.task)
    return f"{env_id}@{job.split}@{job.render_size}@{job.expert}@{job.learner}@{job.benchmarks_file}"


def _env_for(job: ChunkJob) -> tuple[Any, Any, Any]:
    """The job's (env, expert, learner or None), cached per task."""
    def build() -> tuple[Any, Any, Any]:
        import gymnasium as gym

        from gea_envs import register_benchmarks

        env_id = load_benchmarks(job.benchmarks_file).benchmark(job.benchmark).env_id(job.task)
        if env_id not in gym.registry:
            register_benchmarks(load_benchmarks(job.benchmarks_file))
        kwargs: dict[str, Any] = {"split": job.split, "render_size": job.render_size}
        if job.max_steps is not None:
            kwargs["max_episode_steps"] = job.max_steps
        env = gym.make(env_id, **kwargs)
        learner = None if job.learner is None else make_expert_for(env, job.learner)
        return env, make_expert_for(env, job.expert), learner

    return _ENVS.get(_env_key(job), build)


def perturbed_action(spec: Any, expert_action: Any, rng: Any) -> Any:
    """An action the env executes instead of the expert's: another text action, uniformly, or a
    uniform vector within the action bounds."""
    import numpy as np

    if spec.action_type == "text":
        others = [a for a in spec.text_actions if a != expert_action]
        return others[int(rng.integers(len(others)))]
    return rng.uniform(spec.action_low, spec.action_high, size=spec.action_dim).astype(np.float32)


def run_attempt(env: Any, expert: Any, attempt: int, seed: int, random_action_prob: float = 0.0,
                learner: Any = None) -> RecordedEpisode:
    """One expert episode from ``reset(seed=seed)``: every observation, action and reward.

    With ``random_action_prob`` p > 0 the env executes, with probability p at each step, a random
    action instead of the expert's (noise injection into the demonstrator, as in DART, Laskey et
    al. 2017), while the episode records the **expert's** action as the label of that observation:
    the data then shows what the expert does in the states a slightly wrong policy reaches (its
    own mistakes), which clean demonstrations never visit. The perturbed steps are listed in the
    shard footer; their recorded action is not the one that produced the next frame.

    With a ``learner`` (an object with ``act(obs)``, e.g. a trained policy) the perturbed steps execute
    *its* action instead of a random one: the mixture policy of DAgger (Ross et al. 2011) with
    beta = 1 - p, so the data holds the expert's labels on the states the learner itself drives into
    (its loops), not near the expert's path. The learner sees every observation (a policy with a frame
    history keeps it); steps where it agreed with the expert are not listed as perturbed.
    """
    import numpy as np

    from gea_envs import spec_of

    rng = np.random.default_rng([seed, 0xDA27]) if random_action_prob > 0 else None
    spec = spec_of(env) if rng is not None and learner is None else None
    obs, info = env.reset(seed=seed)
    episode = RecordedEpisode(episode=attempt, seed=seed, sim_seed=info.get("sim_seed"),
                              instruction=obs["instruction"], frames=[obs["rgb"]], actions=[], rewards=[],
                              success=False)
    done = False
    while not done:
        action = expert.act(obs)
        executed = action
        learner_action = None if learner is None else learner.act(obs)
        if rng is not None and rng.random() < random_action_prob:
            executed = perturbed_action(spec, action, rng) if learner is None else learner_action
            if not _same_action(executed, action):
                episode.perturbed_steps.append(len(episode.actions))
        obs, reward, terminated, truncated, info = env.step(executed)
        episode.actions.append(np.array(action, dtype=np.float32) if not isinstance(action, str) else action)
        episode.rewards.append(float(reward))
        episode.frames.append(obs["rgb"])
        done = terminated or truncated
    episode.success = bool(info.get("success", False))
    return episode


def _same_action(a: Any, b: Any) -> bool:
    import numpy as np

    if isinstance(a, str) or isinstance(b, str):
        return a == b
    return bool(np.array_equal(np.asarray(a, dtype=np.float32), np.asarray(b, dtype=np.float32)))


def run_chunk(job: ChunkJob) -> dict[str, Any]:
    """Run attempts ``[start, stop)`` and write their shard; return its footer."""
    from gea_envs import spec_of

    env, expert, learner = _env_for(job)
    if job.action_identity is not None:
        now = action_identity(spec_of(env).to_dict())
        if now != job.action_identity:
            changed = ", ".join(f"{k}: {job.action_identity[k]!r} there, {now[k]!r} now"
                                for k in ACTION_IDENTITY if now[k] != job.action_identity[k])
            raise DatasetMismatch(f"{job.out_dir} holds {job.task} episodes in another action space ({changed}); "
                                  "use another --out")
    attempts = []
    for attempt in range(job.start, job.stop):
        seed = episode_seed(job.run_seed, job.benchmark, job.task, attempt)
        try:
            attempts.append(run_attempt(env, expert, attempt, seed, job.random_action_prob, learner))
        except Exception:  # noqa: BLE001 - a failed attempt is skipped like an unsuccessful one
            attempts.append(RecordedEpisode(attempt, seed, None, "", [], [], [], False,
                                            error=traceback.format_exc(limit=3).strip()[-1000:]))
            _ENVS.discard(_env_key(job))  # rebuild the env: its state is unknown
            env, expert, learner = _env_for(job)
    path = Path(job.out_dir) / DATA_DIR / job.task / shard_name(job.start, job.stop)
    if job.keep_failures:  # first: a chunk whose attempts shard exists is complete, its failures with it
        write_failures(path.with_name(failures_name(job.start, job.stop)), spec_of(env), attempts)
    return write_shard(path, spec_of(env), attempts, job.start, job.stop)


def failures_name(start: int, stop: int) -> str:
    """The failed attempts' shard beside ``attempts-<start>-<stop>.parquet`` (``--keep-failures``)."""
    return shard_name(start, stop).replace("attempts-", "failures-", 1)


def write_failures(path: Path, spec: Any, attempts: list[RecordedEpisode]) -> dict[str, Any]:
    """The failed attempts of a chunk that ran to their end, in the episode format's columns, atomically.

    Row ``t < T``: observation, action, reward; row ``T``: the final observation (``is_last``).
    ``is_terminal`` is false on every row (no episode here succeeded). The footer lists the episodes
    as the attempts shard's does (row offsets, lengths, seeds, returns), each ``success: false``.
    Attempts that raised (no frames) are only in the attempts shard's footer.
    """
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns: dict[str, list[Any]] = {name: [] for name in SCHEMA.names}
    index = []
    text = spec.action_type == "text"
    for ep in attempts:
        if ep.success or ep.error is not None or not ep.frames:
            continue
        length = len(ep.actions)
        index.append(dict(episode=ep.episode, seed=ep.seed, sim_seed=ep.sim_seed, length=length,
                          row_offset=len(columns["step"]), instruction=ep.instruction, success=False,
                          episode_return=float(np.sum(ep.rewards, dtype=np.float64))))
        for step in range(length + 1):
            last = step == length
            action = None if last else ep.actions[step]
            row = dict(task=spec.task, episode=ep.episode, step=step, instruction=ep.instruction,
                       frame=encode_png(ep.frames[step]),
                       action=None if (last or text) else np.asarray(action, dtype=np.float32).tolist(),
                       action_text=action if (text and not last) else None,
                       reward=None if last else float(ep.rewards[step]), is_first=step == 0, is_last=last,
                       is_terminal=False)
            for name, value in row.items():
                columns[name].append(value)
    footer = {"format": FORMAT, "task": spec.task, "spec": spec.to_dict(), "episodes": index, "failures": True}
    table = pa.table(columns, schema=SCHEMA).replace_schema_metadata({"gea": json.dumps(footer, sort_keys=True)})
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return footer


class ChunkCollector:
    """A pool worker's :class:`gea_api.pool.JobRunner`: each chunk job ends as one ``("shard", footer)``
    event (its shard is written), or ``("mismatch", message)`` when the env's action space is not
    the dataset's (no retry can help: the coordinator stops)."""

    def __init__(self, benchmarks_file: str):
        os.environ.setdefault("MUJOCO_GL", "egl")
        register_benchmarks(benchmarks_file)  # a spawned worker registers the coordinator's file, given explicitly

    def run(self, job: ChunkJob) -> Iterator[Event]:
        try:
            footer = run_chunk(job)
        except DatasetMismatch as err:
            yield ("mismatch", str(err))
            return
        yield ("shard", footer)

    def close(self) -> None:
        _ENVS.close()


# -- the coordinator ---------------------------------------------------------------------------
@dataclass
class TaskState:
    task: str
    target: int
    max_attempts: int
    done: dict[int, dict[str, Any]] = field(default_factory=dict)  # chunk start -> footer
    in_flight: dict[int, int] = field(default_factory=dict)  # chunk start -> stop
    failures: dict[int, int] = field(default_factory=dict)  # attempt -> times it failed alone

    def prefix(self) -> tuple[int, list[dict[str, Any]], int]:
        """(covered, successes, failed) of the contiguous complete chunks from attempt 0."""
        covered, successes, failed = 0, [], 0
        while covered in self.done:
            footer = self.done[covered]
            successes.extend(footer["episodes"])
            failed += sum(not a["success"] for a in footer["attempts"])
            covered = footer["stop"]
        return covered, successes, failed

    def satisfied(self) -> bool:
        covered, successes, _ = self.prefix()
        return len(successes) >= self.target or covered >= self.max_attempts

    def next_chunk(self, chunk_size: int) -> tuple[int, int] | None:
        """The next attempts to run, or None while what is done or running should be enough."""
        if self.satisfied():
            return None
        attempts = sum(f["stop"] - f["start"] for f in self.done.values())
        wins = sum(len(f["episodes"]) for f in self.done.values())
        rate = max(0.05, (wins + 1) / (attempts + 1))
        # Walk the chunks that will be contiguous once the running ones finish.
        position, expected = 0, 0.0
        while True:
            if position in self.done:
                expected += len(self.done[position]["episodes"])
                position = self.done[position]["stop"]
            elif position in self.in_flight:
                expected += rate * (self.in_flight[position] - position)
                position = self.in_flight[position]
            else:
                break
        if expected >= self.target or position >= self.max_attempts:
            return None
        later = [s for s in list(self.done) + list(self.in_flight) if s > position]
        size = min(chunk_size, max(1, math.ceil((self.target - expected) / rate)))
        stop = min(position + size, self.max_attempts, *later) if later else min(position + size, self.max_attempts)
        return position, stop


def build_manifest(identity: dict[str, Any], states: dict[str, TaskState], previous: dict[str, Any],
                   extra: dict[str, Any]) -> dict[str, Any]:
    tasks = dict(previous.get("tasks", {}))
    for name, state in states.items():
        covered, successes, failed = state.prefix()
        chosen = successes[: state.target]
        spec = next((f["spec"] for f in state.done.values() if f["spec"]), tasks.get(name, {}).get("spec"))
        tasks[name] = dict(
            target=state.target, episodes=len(chosen), complete=len(chosen) >= state.target, attempts=covered,
            failed=failed, steps=sum(e["length"] for e in chosen), max_attempts=state.max_attempts, spec=spec,
            seeds=[dict(episode=e["episode"], seed=e["seed"], sim_seed=e["sim_seed"], length=e["length"])
                   for e in chosen],
        )
    return {**identity, "generator": GENERATOR, **extra, "tasks": dict(sorted(tasks.items())),
            "total_episodes": sum(t["episodes"] for t in tasks.values())}


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True))
    os.replace(tmp, path)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="gea-collect", description=__doc__.split("\n\n")[0],
                                     formatter_class=DefaultsHelpFormatter)
    parser.add_argument("--benchmarks-file", help="benchmarks YAML (default: the packaged gea_envs/benchmarks.yaml)")
    parser.add_argument("--benchmark", required=True, help="benchmark key in benchmarks.yaml (babyai, metaworld)")
    parser.add_argument("--tasks", nargs="+", help="task names (default: every task of the benchmark)")
    parser.add_argument("--split", default="train", help="split to collect from (default: train)")
    parser.add_argument("--episodes", type=int, required=True, help="successful episodes per task")
    parser.add_argument("--out", required=True, help="dataset directory (created; an existing one is resumed)")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (1 = run in this process)")
    parser.add_argument("--expert", default="expert",
                        help="'expert' (the domain's scripted expert), a leaderboard agent such as sb3:DIR "
                             "(an RL expert), or module:callable")
    parser.add_argument("--seed", type=int, default=0, help="run seed; episode seeds derive from it (default 0)")
    parser.add_argument("--render-size", type=int, help="frame size (default: the benchmark's render_size)")
    parser.add_argument("--max-steps", type=int, help="episode time limit (default: the benchmark's)")
    parser.add_argument("--max-attempts", type=int, help="attempts per task before giving up (default 4N+16)")
    parser.add_argument("--chunk-size", type=int, default=16, help="attempts per shard at most (default 16)")
    parser.add_argument("--keep-failures", action="store_true",
                        help="also record the failed attempts (with their rewards) in failures-*.parquet shards, "
                             "for offline RL; readers of the dataset still see the successes only")
    parser.add_argument("--random-action-prob", type=float, default=0.0,
                        help="at each step, with this probability, execute a random action instead of the expert's "
                             "while recording the expert's as the label (DART-style noise injection: the data covers "
                             "the states a policy's own mistakes lead to); 0 = clean demonstrations")
    parser.add_argument("--learner", metavar="AGENT",
                        help="DAgger: a leaderboard agent (e.g. gea:DIR) whose action the env executes at each step "
                             "with probability --learner-prob, the expert's action recorded as the label; only the "
                             "episodes that still succeed are kept")
    parser.add_argument("--learner-prob", type=float, default=0.5,
                        help="with --learner: the probability a step executes the learner's action (1 - DAgger's beta)")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    for name in ("episodes", "workers", "chunk_size"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    if not 0.0 <= args.random_action_prob < 1.0:
        parser.error(f"--random-action-prob must be in [0, 1), got {args.random_action_prob}")
    if args.learner is not None:
        if args.random_action_prob > 0:
            parser.error("--learner replaces the random actions of --random-action-prob; give one of them")
        if not 0.0 < args.learner_prob <= 1.0:
            parser.error(f"--learner-prob must be in (0, 1], got {args.learner_prob}")
        args.random_action_prob = args.learner_prob
    if args.random_action_prob > 0 and args.keep_failures:
        parser.error("--keep-failures records offline-RL transitions, whose actions must be the executed ones; "
                     "it cannot be combined with --random-action-prob or --learner")
    return args


def main(argv: list[str] | None = None) -> int:
    previous = active_benchmarks()
    try:
        return _collect(parse_args(argv), argv)
    finally:
        if active_benchmarks() is not previous:  # --benchmarks-file: an in-process caller keeps its ids
            register_benchmarks(previous)


def _collect(args: argparse.Namespace, argv: list[str] | None) -> int:
    log = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr, flush=True))
    try:
        benchmarks = load_benchmarks(args.benchmarks_file)
        register_benchmarks(benchmarks)  # for --workers 1, which runs in this process
        bench = benchmarks.benchmark(args.benchmark)
        bench.check_split(args.split)
        tasks = args.tasks or list(bench.tasks)
        for task in tasks:
            bench.task(task)
    except (KeyError, BenchmarksConfigError) as err:
        print(f"gea-collect: {err.args[0]}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    render_size = as_render_size(args.render_size or bench.render_size)
    # The dataset's resume identity (gea_api.provenance): a rerun into the same directory must agree on it.
    identity = dict(format=FORMAT, benchmark=bench.key, split=args.split, seed=args.seed, expert=args.expert,
                    render_size=list(render_size), max_steps=args.max_steps or bench.max_steps,
                    keep_failures=args.keep_failures, random_action_prob=args.random_action_prob,
                    learner=args.learner)
    previous = read_manifest(out) or {}
    if previous:  # a dataset from before --keep-failures (--random-action-prob, --learner) kept none (was clean)
        previous.setdefault("keep_failures", False)
        previous.setdefault("random_action_prob", 0.0)
        previous.setdefault("learner", None)
    changes = identity_changes(previous, identity)
    if changes:
        details = ", ".join(f"{c.key}: {c.recorded!r} there, {c.asked!r} asked" for c in changes)
        print(f"gea-collect: {out} holds a different dataset ({details}); use another --out", file=sys.stderr)
        return 2
    max_attempts = args.max_attempts or 4 * args.episodes + 16
    states: dict[str, TaskState] = {}
    shards = list_shards(out)
    for task in tasks:
        old_target = previous.get("tasks", {}).get(task, {}).get("target", 0)
        state = TaskState(task, max(args.episodes, old_target), max(max_attempts, args.episodes))
        for start, _stop, path in shards.get(task, []):
            state.done[start] = read_footer(path)
        states[task] = state
    extra = dict(benchmarks_file=str(benchmarks.path), benchmarks_sha256=benchmarks.sha256, **provenance(),
                 command=["gea-collect", *sys.argv[1:]] if argv is None else ["gea-collect", *argv])
    previous = build_manifest(identity, states, previous, extra)
    write_json_atomic(out / MANIFEST, previous)

    def job_for(state: TaskState, start: int, stop: int) -> ChunkJob:
        recorded = next((f["spec"] for f in state.done.values() if f["spec"]), None)
        return ChunkJob(bench.key, state.task, args.split, start, stop, args.seed, str(out), render_size,
                        args.max_steps, args.expert, str(benchmarks.path),
                        None if recorded is None else action_identity(recorded), args.keep_failures,
                        args.random_action_prob, args.learner)

    def on_done(state: TaskState, footer: dict[str, Any], t0: float) -> None:
        state.in_flight.pop(footer["start"], None)
        state.done[footer["start"]] = footer
        nonlocal previous
        manifest = build_manifest(identity, states, previous, extra)
        write_json_atomic(out / MANIFEST, manifest)
        previous = manifest
        info = manifest["tasks"][state.task]
        log(f"{state.task}: attempts {footer['start']}-{footer['stop'] - 1}: {len(footer['episodes'])} ok; "
            f"{info['episodes']}/{state.target} episodes ({time.perf_counter() - t0:.1f}s)")

    def pending_jobs() -> list[ChunkJob]:
        jobs = []
        for state in states.values():
            chunk = state.next_chunk(args.chunk_size)
            if chunk is not None:
                state.in_flight[chunk[0]] = chunk[1]
                jobs.append(job_for(state, *chunk))
        return jobs

    t0 = time.perf_counter()
    try:
        if args.workers == 1:
            while jobs := pending_jobs():
                for job in jobs:
                    on_done(states[job.task], run_chunk(job), t0)
        else:
            _run_pool(args.workers, str(benchmarks.path), states, pending_jobs, on_done, t0, log)
    except DatasetMismatch as err:
        print(f"gea-collect: {err}", file=sys.stderr)
        return 2
    code = 0
    for state in states.values():
        info = previous["tasks"][state.task]
        if not info["complete"]:
            log(f"gea-collect: {state.task}: only {info['episodes']}/{state.target} successful episodes "
                f"in {info['attempts']} attempts (--max-attempts {state.max_attempts})")
            code = 1
    total = sum(previous["tasks"][t]["episodes"] for t in tasks)
    log(f"gea-collect: {total} episodes of {len(tasks)} tasks in {out} ({time.perf_counter() - t0:.1f}s)")
    return code


def _run_pool(workers: int, benchmarks_file: str, states: dict[str, TaskState],
              pending_jobs: Callable[[], list[ChunkJob]], on_done: Callable[[TaskState, dict[str, Any], float], None],
              t0: float, log: Callable[..., None]) -> None:
    """Chunks on a :class:`gea_api.pool.WorkerPool` (a spawned process and a pipe each, so a death is
    pinned on its chunk). A chunk that failed (its worker died or raised) is rerun one attempt at a
    time; an attempt that fails twice is recorded as a failed attempt, so the task goes on."""
    queue: deque[ChunkJob] = deque()

    def failed(job: ChunkJob, why: str) -> None:
        state = states[job.task]
        if job.stop - job.start > 1:  # find the attempt that fails: rerun the chunk one attempt at a time
            log(f"gea-collect: {job.task}: attempts {job.start}-{job.stop - 1} failed ({why}); rerunning them singly")
            state.in_flight.pop(job.start, None)
            singles = [dataclasses.replace(job, start=a, stop=a + 1) for a in range(job.start, job.stop)]
            for single in singles:
                state.in_flight[single.start] = single.stop
            queue.extendleft(reversed(singles))
            return
        state.failures[job.start] = state.failures.get(job.start, 0) + 1
        if state.failures[job.start] < 2:
            log(f"gea-collect: {job.task}: attempt {job.start} failed ({why}); retrying")
            queue.appendleft(job)
            return
        # Failed twice on its own: a failed attempt like any other, recorded in a shard of its own.
        log(f"gea-collect: {job.task}: attempt {job.start} failed twice ({why}); recorded as failed")
        seed = episode_seed(job.run_seed, job.benchmark, job.task, job.start)
        path = Path(job.out_dir) / DATA_DIR / job.task / shard_name(job.start, job.stop)
        record = RecordedEpisode(job.start, seed, None, "", [], [], [], False, error=why)
        on_done(state, write_shard(path, None, [record], job.start, job.stop, task=job.task), t0)

    def on_event(job: ChunkJob, event: Event) -> None:
        kind, payload = event
        if kind == "mismatch":
            raise DatasetMismatch(payload)
        on_done(states[job.task], payload, t0)

    def on_failed(failure: JobFailed[ChunkJob]) -> None:
        if failure.events:  # its shard was written before the worker died: nothing is missing
            return
        why = (failure.error.strip().splitlines()[-1] if failure.error
               else f"worker process died, exit code {failure.exitcode}")
        failed(failure.job, why)

    pool = WorkerPool(workers, functools.partial(ChunkCollector, benchmarks_file))
    pool.run(queue, lambda job: job.task, on_event, on_failed, refill=pending_jobs)


if __name__ == "__main__":
    sys.exit(main())
