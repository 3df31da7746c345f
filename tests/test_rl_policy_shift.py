"""benchmarks/gea_rl_policy_shift.py classes each BabyAI action by what it does to the shortest path."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("peft", reason="needs the agent extra: pip install -e '.[agent]'")
pytest.importorskip("minigrid", reason="needs the babyai extra")

import gea_envs  # noqa: E402

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "gea_rl_policy_shift.py"


def load_script():
    spec = importlib.util.spec_from_file_location("gea_rl_policy_shift", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_state_has_a_progress_action_and_taking_it_leaves_one_action_fewer_to_go():
    script = load_script()
    from gea_agent.rl.envs import make_env

    env = make_env("gea/BabyAI-GoToLocalS8N7-v0", "train", 64)
    actions = list(gea_envs.spec_of(env).text_actions)
    rng = np.random.default_rng(0)
    checked = 0
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(15):
            before = float(gea_envs.privileged_state(env)[0])
            kinds = [script.classify(env, action, before) for action in actions]
            assert float(gea_envs.privileged_state(env)[0]) == before  # classing steps copies, not the env
            assert 0 in kinds, (seed, kinds)  # the first move of a shortest path is always there
            _, _, terminated, truncated, info = env.step(actions[kinds.index(0)])
            if terminated or truncated:
                assert info.get("success")
                break
            # one action fewer to go (the state holds actions to go / max_steps)
            assert float(gea_envs.privileged_state(env)[0]) == pytest.approx(before - 1 / env.unwrapped.level.max_steps)
            checked += 1
            # then a random action, so the states are not only those of a shortest path
            _, _, terminated, truncated, _ = env.step(actions[int(rng.integers(3))])
            if terminated or truncated:
                break
    env.close()
    assert checked >= 10
