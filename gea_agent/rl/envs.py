"""``gea-rl``'s environments: one pool of envs, in the trainer's process or in worker processes.

**Resume by replay.** An env's live state cannot always be pickled (a Miniworld home holds its
pyglet/GL modules and contexts), so a checkpoint keeps, per env, only what rebuilds it: the
seed of the episode in progress and the actions taken since its reset (:class:`EpisodeRecord`).
Restoring makes a fresh env, resets it with that seed and replays the actions, then checks that
the observation it ends on equals the one saved beside the record, bit for bit. Every GEA env
draws its episode from the reset seed alone (``GEAEnv.reset``: the sim seed comes from it) and
steps deterministically, so the replayed env is the interrupted one; an env that is not
deterministic fails that check with an error naming it instead of resuming inexactly.

**Workers.** :class:`ProcessEnvPool` runs the same envs in ``workers`` processes (``spawn``: a
forked child would inherit the trainer's torch threads and any GL context), each stepping its
share of the slots in order; results come back in slot order, so at a fixed seed a run gives the
same rollouts as :class:`EnvPool` in process (the envs are the same objects, only elsewhere).
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from gea_envs.core import Action, EmbodimentSpec

StepResult = tuple[dict[str, Any], float, bool, bool, dict[str, Any]]


@dataclass
class EpisodeRecord:
    """What rebuilds an env's state: its episode's reset seed and every action since the reset."""

    seed: int
    actions: list[Action] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"seed": self.seed, "actions": list(self.actions)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EpisodeRecord:
        return cls(int(data["seed"]), list(data["actions"]))


def make_env(env_id: str, split: str, render_size: int | None, options: dict[str, Any] | None = None) -> gym.Env:
    """``gym.make(env_id)`` on ``split``; ``options``: more keyword arguments of the env (e.g. a dense reward)."""
    import gea_envs  # noqa: F401  (registers gea/*; also sets Miniworld's headless rendering before pyglet loads)

    kwargs: dict[str, Any] = {"split": split, **(options or {})}
    if render_size is not None:
        kwargs["render_size"] = render_size
    try:
        return gym.make(env_id, **kwargs)
    except TypeError as err:
        if options and "unexpected keyword argument" in str(err):
            raise ValueError(f"{env_id} does not take the env option(s) {sorted(options)}: {err}") from err
        raise


def same_observation(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(np.asarray(a[k]), np.asarray(b[k])) for k in a)


class _Envs:
    """Envs with their episode records: the part both pools share (a worker process holds one)."""

    def __init__(self, env_ids: Sequence[str], split: str, render_size: int | None,
                 options: dict[str, Any] | None = None):
        self.env_ids = list(env_ids)
        self.envs = [make_env(env_id, split, render_size, options) for env_id in self.env_ids]
        self.records: list[EpisodeRecord | None] = [None] * len(self.envs)

    def specs(self) -> list[EmbodimentSpec]:
        import gea_envs

        return [gea_envs.spec_of(env) for env in self.envs]

    def reset(self, index: int, seed: int) -> dict[str, Any]:
        obs, _ = self.envs[index].reset(seed=seed)
        self.records[index] = EpisodeRecord(seed)
        return obs

    def step(self, index: int, action: Action) -> StepResult:
        record = self.records[index]
        if record is None:
            raise RuntimeError(f"env {index} ({self.env_ids[index]}) stepped before its first reset")
        obs, reward, terminated, truncated, info = self.envs[index].step(action)
        record.actions.append(action)
        return obs, float(reward), bool(terminated), bool(truncated), info

    def privileged_states(self) -> list[np.ndarray]:
        """Each env's :func:`gea_envs.privileged_state` now (for a critic's input; agents never read it)."""
        import gea_envs

        return [np.asarray(gea_envs.privileged_state(env), dtype=np.float32) for env in self.envs]

    def restore(self, index: int, record: EpisodeRecord, expected: dict[str, Any]) -> None:
        """Reset with the record's seed, replay its actions, and check the observation is the saved one."""
        obs = self.reset(index, record.seed)
        for step, action in enumerate(record.actions):
            obs, _, terminated, truncated, _ = self.step(index, action)
            if (terminated or truncated) and step < len(record.actions) - 1:
                raise ValueError(f"replaying {self.env_ids[index]} (seed {record.seed}) ended its episode at step "
                                 f"{step + 1} of {len(record.actions)}: the env is not deterministic")
        if not same_observation(obs, expected):
            raise ValueError(f"replaying {self.env_ids[index]} (seed {record.seed}, {len(record.actions)} actions) "
                             "did not reproduce the saved observation: the env is not deterministic given its reset "
                             "seed and actions, so this run cannot resume exactly")

    def close(self) -> None:
        for env in self.envs:
            env.close()


class EnvPool:
    """Every slot's env in this process (the reference the worker pool must match)."""

    def __init__(self, env_ids: Sequence[str], split: str = "train", render_size: int | None = None,
                 options: dict[str, Any] | None = None):
        self._envs = _Envs(env_ids, split, render_size, options)

    def __len__(self) -> int:
        return len(self._envs.envs)

    def specs(self) -> list[EmbodimentSpec]:
        return self._envs.specs()

    def reset(self, seeds: dict[int, int]) -> dict[int, dict[str, Any]]:
        """Start a new episode in each slot of ``seeds`` (slot -> reset seed); their first observations."""
        return {slot: self._envs.reset(slot, seed) for slot, seed in seeds.items()}

    def step(self, actions: Sequence[Action]) -> list[StepResult]:
        """One action per slot, in slot order; no automatic reset (the trainer draws the next seed)."""
        if len(actions) != len(self):
            raise ValueError(f"{len(actions)} actions for {len(self)} envs")
        return [self._envs.step(slot, action) for slot, action in enumerate(actions)]

    def records(self) -> list[dict[str, Any]]:
        return [_record_dict(r, slot) for slot, r in enumerate(self._envs.records)]

    def privileged_states(self) -> list[np.ndarray]:
        return self._envs.privileged_states()

    def restore(self, records: Sequence[dict[str, Any]], observations: Sequence[dict[str, Any]]) -> None:
        _check_lengths(records, observations, len(self))
        for slot, (record, obs) in enumerate(zip(records, observations, strict=True)):
            self._envs.restore(slot, EpisodeRecord.from_dict(record), obs)

    def close(self) -> None:
        self._envs.close()


def _record_dict(record: EpisodeRecord | None, slot: int) -> dict[str, Any]:
    if record is None:
        raise RuntimeError(f"env {slot} has no episode to record (never reset)")
    return record.to_dict()


def _check_lengths(records: Sequence[Any], observations: Sequence[Any], count: int) -> None:
    if not len(records) == len(observations) == count:
        raise ValueError(f"the checkpoint holds {len(records)} env records and {len(observations)} observations "
                         f"for {count} envs")


def _handle(held: dict[str, _Envs], command: str, payload: Any, build: tuple[Any, ...]) -> Any:
    """One pool command, run in the worker on its envs (``held["envs"]`` once "make" built them)."""
    if command == "make":
        held["envs"] = _Envs(*build)
        return held["envs"].specs()
    if "envs" not in held:
        raise RuntimeError("the worker's envs were not built")
    envs = held["envs"]
    if command == "reset":
        return {index: envs.reset(index, seed) for index, seed in payload.items()}
    if command == "step":
        return [envs.step(index, action) for index, action in enumerate(payload)]
    if command == "records":
        return [_record_dict(r, index) for index, r in enumerate(envs.records)]
    if command == "privileged":
        return envs.privileged_states()
    if command == "restore":
        for index, (record, obs) in enumerate(zip(*payload, strict=True)):
            envs.restore(index, EpisodeRecord.from_dict(record), obs)
        return None
    if command == "close":
        return envs.close()
    raise ValueError(f"unknown command {command!r}")


def _worker(conn: Any, env_ids: list[str], split: str, render_size: int | None,
            options: dict[str, Any] | None = None) -> None:
    """A worker process: its envs answer the pool's commands until "close" (errors go back as text)."""
    import traceback

    held: dict[str, _Envs] = {}
    while True:
        command, payload = conn.recv()
        try:
            conn.send(("ok", _handle(held, command, payload, (env_ids, split, render_size, options))))
        except Exception:  # the trainer raises it, with the worker's traceback; the worker goes on
            conn.send(("error", traceback.format_exc()))
        if command == "close":
            return


class ProcessEnvPool:
    """The slots' envs spread over ``workers`` processes (slot ``s`` in worker ``s % workers``)."""

    def __init__(self, env_ids: Sequence[str], split: str = "train", render_size: int | None = None,
                 workers: int = 2, options: dict[str, Any] | None = None):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.count = len(env_ids)
        self.workers = min(workers, self.count)
        self.owned = [list(range(w, self.count, self.workers)) for w in range(self.workers)]
        context = mp.get_context("spawn")
        self.pipes, self.processes = [], []
        for slots in self.owned:
            parent, child = context.Pipe()
            process = context.Process(target=_worker, daemon=True,
                                      args=(child, [env_ids[s] for s in slots], split, render_size, options))
            process.start()
            child.close()
            self.pipes.append(parent)
            self.processes.append(process)
        self._specs = self._gather(self._send_all("make", [None] * self.workers))

    def __len__(self) -> int:
        return self.count

    def _send_all(self, command: str, payloads: Sequence[Any]) -> list[Any]:
        for pipe, payload in zip(self.pipes, payloads, strict=True):
            pipe.send((command, payload))
        answers = []
        for worker, pipe in enumerate(self.pipes):
            status, answer = pipe.recv()
            if status != "ok":
                raise RuntimeError(f"env worker {worker} failed:\n{answer}")
            answers.append(answer)
        return answers

    def _gather(self, per_worker: Sequence[Sequence[Any]]) -> list[Any]:
        """Per-worker lists (in each worker's slot order) back into one list in slot order."""
        out: list[Any] = [None] * self.count
        for slots, items in zip(self.owned, per_worker, strict=True):
            for slot, item in zip(slots, items, strict=True):
                out[slot] = item
        return out

    def specs(self) -> list[EmbodimentSpec]:
        return list(self._specs)

    def reset(self, seeds: dict[int, int]) -> dict[int, dict[str, Any]]:
        payloads = [{i: seeds[s] for i, s in enumerate(slots) if s in seeds} for slots in self.owned]
        answers = self._send_all("reset", payloads)
        return {slots[i]: obs for slots, answer in zip(self.owned, answers, strict=True) for i, obs in answer.items()}

    def step(self, actions: Sequence[Action]) -> list[StepResult]:
        if len(actions) != self.count:
            raise ValueError(f"{len(actions)} actions for {self.count} envs")
        return self._gather(self._send_all("step", [[actions[s] for s in slots] for slots in self.owned]))

    def records(self) -> list[dict[str, Any]]:
        return self._gather(self._send_all("records", [None] * self.workers))

    def privileged_states(self) -> list[np.ndarray]:
        return self._gather(self._send_all("privileged", [None] * self.workers))

    def restore(self, records: Sequence[dict[str, Any]], observations: Sequence[dict[str, Any]]) -> None:
        _check_lengths(records, observations, self.count)
        self._send_all("restore", [([records[s] for s in slots], [observations[s] for s in slots])
                                   for slots in self.owned])

    def close(self) -> None:
        try:
            self._send_all("close", [None] * self.workers)
        finally:
            for process in self.processes:
                process.join(timeout=10)


def make_pool(env_ids: Sequence[str], split: str, render_size: int | None, workers: int,
              options: dict[str, Any] | None = None) -> EnvPool | ProcessEnvPool:
    """``workers`` 0: every env in this process; otherwise that many worker processes."""
    if workers < 0:
        raise ValueError(f"env_workers must be >= 0, got {workers}")
    if workers == 0:
        return EnvPool(env_ids, split, render_size, options)
    return ProcessEnvPool(env_ids, split, render_size, workers, options)
