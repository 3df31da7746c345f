"""gea-rl learns: PPO on gea:generalist raises its reward on a one-step colour bandit it partly solves.

The unit tests of tests/test_rl.py check PPO's arithmetic, resume and scoring; none of them fails if the
update pushes the policy the wrong way or not at all. Here the generalist starts at part of the reward (it
says "pick up" on red and green frames alike) and must learn to say "turn right" on red (tests/fixture_bandit.py).
"""

from __future__ import annotations

import csv

import pytest

pytest.importorskip("peft", reason="needs the agent extra: pip install -e '.[agent]'")
pytest.importorskip("minigrid", reason="needs the babyai extra")

import gymnasium as gym  # noqa: E402
import torch  # noqa: E402
from fixture_bandit import PAYS, register_bandit  # noqa: E402

import gea_envs  # noqa: E402
from gea_agent.rl.actor import all_text_actions_log_probs  # noqa: E402
from gea_agent.rl.train import RLConfig, load_actor, train  # noqa: E402


def paying_probability(config: RLConfig, env_id: str, seeds: range) -> float:
    """Mean probability of the paying action over episodes, under ``config.init``'s policy."""
    actor = load_actor(config)
    env = gym.make(env_id)
    probabilities = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        actor.start(0, gea_envs.spec_of(env), obs["instruction"], 0, seed)
        sample = actor.act([0], [obs["rgb"]]).samples[0]
        actions = list(sample.constraint.sequences)
        probs = all_text_actions_log_probs(actor, sample).exp()
        probabilities.append(float(probs[actions.index(PAYS[env.unwrapped.colour])]))
    return sum(probabilities) / len(probabilities)


def test_ppo_lifts_the_generalist_from_part_to_all_of_a_colour_bandits_reward(tmp_path):
    torch.set_num_threads(1)
    babyai = gea_envs.spec_of(gym.make("gea/BabyAI-GoToRedBallNoDists-v0", render_size=32))
    env_id = register_bandit(babyai)
    config = RLConfig(init="generalist", out=str(tmp_path / "run"), env_ids=[env_id], envs_per_task=4,
                      render_size=32, updates=12, rollout=8, minibatches=2, lr=2e-3, lora_r=4, lora_alpha=8,
                      lora_dropout=0.0, value_hidden=16, seed=0)
    before = paying_probability(config, env_id, range(1000, 1020))
    model = train(config, log=lambda *a: None)
    with (tmp_path / "run" / "log.csv").open() as f:
        success = [float(row["success"]) for row in csv.DictReader(f)]
    after = paying_probability(RLConfig(**{**vars(config), "init": str(model)}), env_id, range(1000, 1020))
    assert 0.3 < before < 0.8  # the generalist partly solves it (fixture_bandit: 0.70)
    assert sum(success[:2]) / 2 < 0.8
    assert sum(success[-3:]) / 3 > 0.9  # the sampled policy earns nearly all of it on the train seeds
    assert after > 0.9  # and the merged checkpoint, on test seeds
