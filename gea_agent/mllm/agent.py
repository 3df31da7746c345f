"""``--agent gea:PATH``: a GEA checkpoint acting through the leaderboard's agent protocol.

``PATH`` is a checkpoint directory written by ``gea-sft`` (or :meth:`GEAModel.save`), or the name
of a checkpoint shipped in :mod:`gea_agent.checkpoints` (``gea:tiny``). Options
after the path, comma-separated: ``gea:PATH,temperature=0.7`` samples (seeded per episode)
instead of greedy decoding. The instruction is read from the episode's first observation.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import torch

from gea_agent.checkpoints import resolve_checkpoint
from gea_agent.mllm.model import GEAModel
from gea_agent.mllm.policy import GEAPolicy
from gea_envs import EmbodimentSpec
from gea_envs.core import Action


def parse_agent_arg(arg: str) -> tuple[str, dict[str, float]]:
    path, *options = arg.split(",")
    parsed = {}
    for option in options:
        key, sep, value = option.partition("=")
        if key != "temperature" or not sep:
            raise ValueError(f"unknown GEA agent option {option!r}; known: temperature=FLOAT")
        parsed[key] = float(value)
    return str(resolve_checkpoint("gea", path)), parsed


def describe(arg: str) -> str:
    """A checkpoint's training budget in words, for the leaderboard's tables.

    A ``gea-rl`` output (``OUT/model``) has ``rl_run.json``: its env steps, PPO updates, wall
    time and tasks, then the budget of the checkpoint it started from (recorded at training
    time). A ``gea-iql`` output has ``iql_run.json``: updates, episodes, then the starting budget.
    Otherwise gea-sft's ``run.json``: SFT updates x spans, backbone, data, wall time (and, for a
    ``gea-sft --init`` fine-tune, the budget of the checkpoint it started from).
    """
    import json
    from pathlib import Path

    root = Path(parse_agent_arg(arg)[0])
    if (root / "rl_run.json").is_file():
        rl = json.loads((root / "rl_run.json").read_text())
        duration = _duration(float(rl["wall_s"]))
        tasks = ", ".join(env_id.removeprefix("gea/").removesuffix("-v0") for env_id in rl["env_ids"])
        loss = f"PPO + {rl['sft_coef']:g} SFT" if rl.get("sft_coef") else "PPO"
        if rl.get("temperature", 1.0) != 1.0:  # the policy it trained samples at that temperature
            loss += f", sampled at T={rl['temperature']:g}"
        if rl.get("env_options"):  # a training-only reward term such as BabyAI's progress_reward
            loss += ", envs with " + ", ".join(f"{k}={v}" for k, v in rl["env_options"].items())
        return (f"RL ({loss}) {rl['env_steps']:,} env steps, {rl['updates']:,} updates, {duration}, on {tasks} "
                f"({rl['split']}); from {rl.get('init_training') or 'a checkpoint whose budget is not stated'}")
    if (root / "iql_run.json").is_file():
        iql = json.loads((root / "iql_run.json").read_text())
        tasks = ", ".join(iql["tasks"])
        start = iql.get("init_training") or "a checkpoint whose budget is not stated"
        return (f"offline RL (IQL) {iql['updates']:,} updates x {iql['batch_size']} on {iql['episodes']:,} episodes "
                f"({iql['successes']:,} successes, {iql['failures']:,} failures) of {tasks}, "
                f"{_duration(iql['wall_s'])}; from {start}")
    run = json.loads((root / "run.json").read_text())["config"]
    info = json.loads((root / "gea.json").read_text()).get("info", {})
    trained_on = info.get("trained_on", [])
    log = (root / "train_log.jsonl").read_text().splitlines() if (root / "train_log.jsonl").exists() else []
    elapsed = json.loads(log[-1]).get("elapsed_s") if log else None
    spans = f"{run['steps']:,} updates x {run['batch_size'] * run['grad_accum']} spans"
    wall = f", {elapsed / 60:.0f} min" if elapsed else ""
    if run.get("init"):  # gea-sft --init: a fine-tune on whatever data it was given (e.g. Success SFT)
        data = " + ".join(run["data"])
        return (f"SFT fine-tune {spans} on {data}{wall}; "
                f"from {info.get('init_training') or 'a checkpoint whose budget is not stated'}")
    return f"SFT {spans}, {run['backbone']} backbone, on {' + '.join(trained_on) or 'its'} expert data{wall}"


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


class GEAAgent:
    def __init__(self, arg: str | None):
        if not arg:
            raise ValueError("the gea agent needs a checkpoint: --agent gea:PATH or a shipped name (gea:tiny)")
        path, options = parse_agent_arg(arg)
        torch.set_num_threads(1)  # one thread per worker process: 2 threads were 5-15x slower under load
        self.policy = GEAPolicy(GEAModel.load(path), temperature=options.get("temperature", 0.0))
        self._pending: dict[int, tuple[EmbodimentSpec, int]] = {}

    def reset(self, slot: int, spec: EmbodimentSpec, env: gym.Env, seed: int) -> None:
        self.policy.constraint(spec)  # fail at reset, not mid-episode, for an embodiment the model lacks
        self._pending[slot] = (spec, seed)

    def act(self, observations: Sequence[dict[str, Any]], slots: Sequence[int]) -> list[Action]:
        for obs, slot in zip(observations, slots, strict=True):
            if slot in self._pending:
                spec, seed = self._pending.pop(slot)
                self.policy.start(slot, spec, obs["instruction"], seed)
        return self.policy.act(slots, [obs["rgb"] for obs in observations])
