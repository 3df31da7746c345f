"""Closed-loop check of the tokenizer: does the expert still solve tasks through encode -> decode?

The scripted expert acts as usual, but the env receives ``decode(encode(action))`` (the action
an agent that predicted the expert's tokens exactly would send). Raw and tokenized runs use the
same episode seeds (``episode_seed(seed, benchmark, task, i)``), so they start from the same states.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from gea_agent.tokenizer.tokenizer import ActionTokenizer


class TokenizedExpert:
    """Wraps an expert: its continuous action goes through the tokenizer before reaching the env."""

    def __init__(self, expert: Any, tokenizer: ActionTokenizer, dataset: str, action_dim: int):
        self.expert, self.tokenizer, self.dataset, self.action_dim = expert, tokenizer, dataset, action_dim
        self.codes: list[np.ndarray] = []

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        action = np.asarray(self.expert.act(obs), np.float32)
        codes = self.tokenizer.encode(action, self.dataset)
        self.codes.append(codes)
        return self.tokenizer.decode(codes, self.dataset, self.action_dim)


def closed_loop(tokenizer: ActionTokenizer, benchmark: str, tasks: Sequence[str], episodes: int, split: str = "test",
                seed: int = 0, render_size: int = 32, dataset: str | None = None, log: Any = None,
                expert: str = "expert") -> dict[str, Any]:
    """Success of the raw and of the tokenized expert on the same episodes, per task and overall.

    ``expert`` is ``gea-collect --expert``'s: ``"expert"`` (the domain's scripted expert) or
    ``"module:callable"`` (e.g. ``gea_envs.domains.home.expert:VisualServoExpert``), so the check
    runs on the expert whose data the tokenizer will carry."""
    import gymnasium as gym

    import gea_envs
    from gea_agent.data.collect import make_expert_for
    from gea_api.seeding import episode_seed

    bench = gea_envs.benchmark_config(benchmark)
    result: dict[str, Any] = {"raw": {"tasks": {}}, "tokenized": {"tasks": {}}}
    for task in tasks:
        env = gym.make(bench.env_id(task), split=split, render_size=render_size)
        try:
            spec = gea_envs.spec_of(env)
            for mode in ("raw", "tokenized"):
                policy = make_expert_for(env, expert)
                if mode == "tokenized":
                    policy = TokenizedExpert(policy, tokenizer, dataset or tokenizer.dataset_key(spec), spec.action_dim)
                outcomes = []
                for index in range(episodes):
                    start = time.perf_counter()
                    obs, _ = env.reset(seed=episode_seed(seed, benchmark, task, index))
                    done, steps, info = False, 0, {"success": False}
                    while not done:
                        obs, _, terminated, truncated, info = env.step(policy.act(obs))
                        steps += 1
                        done = terminated or truncated
                    outcomes.append(dict(success=bool(info["success"]), steps=steps,
                                         seconds=round(time.perf_counter() - start, 2)))
                result[mode]["tasks"][task] = outcomes
                if log is not None:
                    log(f"{task} {mode}: {sum(o['success'] for o in outcomes)}/{episodes} "
                        f"(steps {[o['steps'] for o in outcomes]})")
        finally:
            env.close()
    for mode in ("raw", "tokenized"):
        flat = [o for outcomes in result[mode]["tasks"].values() for o in outcomes]
        result[mode]["success_rate"] = float(np.mean([o["success"] for o in flat]))
        result[mode]["episodes"] = len(flat)
        result[mode]["mean_steps"] = float(np.mean([o["steps"] for o in flat]))
    return result
