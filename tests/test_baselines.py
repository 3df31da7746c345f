"""SB3 baselines: adapters, training through the adapter, resume, and evaluation via the leaderboard."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="the baselines extra: pip install -e '.[baselines]'")

import gea_envs  # noqa: E402
from gea_agent.baselines.adapters import (  # noqa: E402
    DiscreteTextActionWrapper,
    ObservationConfig,
    adapt_env,
    encode_instruction,
)
from gea_agent.baselines.train import main as baselines  # noqa: E402
from leaderboard.agents import UnknownAgentError, make_agent  # noqa: E402
from leaderboard.cli import main as leaderboard  # noqa: E402
from leaderboard.results import read_records  # noqa: E402

FAST = ["--n-envs", "2", "--render-size", "40", "--no-progress"]


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sb3") / "ppo-GoToRedBall"
    assert baselines(["train", "--benchmark", "babyai", "--task", "GoToRedBall", "--algo", "ppo",
                      "--timesteps", "256", "--out", str(out), *FAST]) == 0
    return out


def test_instruction_encoding_is_a_stable_bag_of_words():
    a = encode_instruction("go to the red ball")
    assert a.dtype == np.float32 and a.shape == (64,) and a.sum() == 5
    np.testing.assert_array_equal(a, encode_instruction("Ball red the to GO!"))
    assert not np.array_equal(a, encode_instruction("go to the blue ball"))


def test_text_actions_become_discrete_and_back():
    env = DiscreteTextActionWrapper(gym.make("gea/BabyAI-GoToRedBall-v0"))
    assert env.action_space == gym.spaces.Discrete(7)
    assert env.action(2) == "move forward"
    env.close()


@pytest.mark.parametrize("with_instruction", [False, True])
def test_adapted_env_passes_sb3s_env_checker(with_instruction):
    from stable_baselines3.common.env_checker import check_env

    env = adapt_env(gym.make("gea/BabyAI-GoToRedBall-v0", render_size=40),
                    ObservationConfig(with_instruction=with_instruction))
    check_env(env, warn=False)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    env.close()


def test_ppo_trains_saves_and_runs_in_the_leaderboard(ppo_run, tmp_path):
    config = json.loads((ppo_run / "config.json").read_text())
    assert config["algo"] == "ppo" and config["policy"] == "CnnPolicy" and config["render_size"] == 40
    assert (ppo_run / "model.zip").is_file()
    assert list((ppo_run / "logs").rglob("progress.csv"))
    out = tmp_path / "eval"
    # The leaderboard renders at the benchmark's size (128); the agent resizes to the policy's 40.
    assert leaderboard(["run", "--agent", f"sb3:{ppo_run}", "--benchmarks", "babyai", "--tasks", "GoToRedBall",
                        "--episodes", "2", "--out", str(out), "--no-progress", "--video-episodes", "0"]) == 0
    records = read_records(out / "episodes.jsonl")
    assert len(records) == 2 and all(r.status == "ok" and r.length > 0 for r in records)
    training = json.loads((out / "manifest.json").read_text())["training"]
    assert training.startswith("PPO on RGB 40 px, 256 env steps (2 envs)")


def test_sb3_agent_is_deterministic_and_text_valued(ppo_run):
    agent = make_agent(f"sb3:{ppo_run}")
    env = gym.make("gea/BabyAI-GoToRedBall-v0", split="test")
    obs, _ = env.reset(seed=3)
    agent.reset(0, gea_envs.spec_of(env), env, seed=3)
    agent.reset(1, gea_envs.spec_of(env), env, seed=3)
    first, second = agent.act([obs, obs], [0, 1])
    assert first == second and first in gea_envs.spec_of(env).text_actions
    env.close()


def test_sampling_sb3_agent_is_seeded_per_episode(ppo_run):
    agent = make_agent(f"sb3:{ppo_run},sample")
    env = gym.make("gea/BabyAI-GoToRedBall-v0", split="test")
    obs, _ = env.reset(seed=3)
    runs = []
    for seed in (5, 5, 6):
        agent.reset(0, gea_envs.spec_of(env), env, seed=seed)
        runs.append([agent.act([obs], [0])[0] for _ in range(30)])
    assert runs[0] == runs[1] and runs[0] != runs[2]  # the untrained policy is near uniform
    assert set(runs[0]) <= set(gea_envs.spec_of(env).text_actions) and len(set(runs[0])) > 2
    with pytest.raises(UnknownAgentError, match="known: sample"):
        make_agent(f"sb3:{ppo_run},greedy")
    env.close()


def test_sb3_agent_refuses_a_task_it_was_not_trained_on(ppo_run):
    agent = make_agent(f"sb3:{ppo_run}")
    env = gym.make("gea/BabyAI-Pickup-v0")
    with pytest.raises(ValueError, match="trained on babyai"):
        agent.reset(0, gea_envs.spec_of(env), env, seed=0)
    env.close()


def test_sb3_agent_spec_without_a_training_dir_is_a_clear_error(tmp_path):
    with pytest.raises(UnknownAgentError, match="not an SB3 training directory"):
        make_agent(f"sb3:{tmp_path}")


def test_multi_task_policy_sees_the_instruction(tmp_path):
    out = tmp_path / "multi"
    assert baselines(["train", "--benchmark", "babyai", "--task", "GoToRedBall", "--task", "GoToObj",
                      "--timesteps", "128", "--out", str(out), *FAST]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["policy"] == "MultiInputPolicy" and config["observation"]["with_instruction"]
    agent = make_agent(f"sb3:{out}")
    env = gym.make("gea/BabyAI-GoToObj-v0")
    obs, _ = env.reset(seed=0)
    agent.reset(0, gea_envs.spec_of(env), env, seed=0)
    assert agent.act([obs], [0])[0] in gea_envs.spec_of(env).text_actions
    env.close()


def test_dqn_trains_on_text_actions(tmp_path):
    out = tmp_path / "dqn"
    assert baselines(["train", "--benchmark", "babyai", "--task", "GoToRedBall", "--algo", "dqn",
                      "--timesteps", "200", "--render-size", "40", "--no-progress", "--out", str(out)]) == 0
    assert (out / "model.zip").is_file() and (out / "replay.pkl").is_file()


def test_a_longer_budget_resumes_from_the_checkpoint(ppo_run, tmp_path, capsys):
    from stable_baselines3 import PPO

    out = tmp_path / "resume"
    common = ["train", "--benchmark", "babyai", "--task", "GoToRedBall", "--out", str(out), *FAST]
    # One PPO rollout is n_steps (128) x n_envs (2) = 256 steps.
    assert baselines([*common, "--timesteps", "256"]) == 0
    assert baselines([*common, "--timesteps", "512"]) == 0
    assert "resuming" in capsys.readouterr().err
    assert PPO.load(out / "model.zip").num_timesteps == 512
    assert sorted(p.name for p in (out / "logs").iterdir()) == ["from_step_000000000", "from_step_000000256"]


def test_training_killed_part_way_resumes_from_its_last_checkpoint(tmp_path):
    from stable_baselines3 import PPO

    out = tmp_path / "killed"
    base = [sys.executable, "-m", "gea_agent.baselines.train", "train", "--benchmark", "babyai", "--task",
            "GoToRedBall", "--checkpoint-every", "128", "--out", str(out), *FAST]
    proc = subprocess.Popen([*base, "--timesteps", "100000"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "checkpoint.zip").exists():
        time.sleep(0.2)
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert (out / "checkpoint.zip").exists() and not (out / "model.zip").exists()
    steps_at_kill = PPO.load(out / "checkpoint.zip").num_timesteps
    assert steps_at_kill >= 128
    target = steps_at_kill + 256
    resumed = subprocess.run([*base, "--timesteps", str(target)], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f"resuming {out} at step {steps_at_kill}" in resumed.stderr
    assert PPO.load(out / "model.zip").num_timesteps >= target


def test_changed_options_on_an_existing_run_are_refused(ppo_run, capsys):
    assert baselines(["train", "--benchmark", "babyai", "--task", "GoToRedBall", "--algo", "ppo", "--seed", "9",
                      "--timesteps", "256", "--out", str(ppo_run), *FAST]) == 2
    assert "holds a different training run" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--benchmark", "babyai", "--task", "GoToRedBall", "--algo", "sac"], "SAC needs continuous actions"),
    (["--benchmark", "metaworld", "--task", "reach", "--algo", "dqn"], "DQN needs discrete actions"),
    (["--benchmark", "babyia", "--task", "GoToRedBall"], "unknown benchmark 'babyia'"),
    (["--benchmark", "babyai", "--task", "GoToMars"], "unknown task 'GoToMars'"),
    (["--benchmark", "babyai", "--task", "GoToRedBall", "--timesteps", "0"], "--timesteps must be positive"),
])
def test_bad_training_requests_are_clear_errors(argv, message, tmp_path, capsys):
    assert baselines(["train", *argv, "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow
def test_sac_trains_on_meta_world_pixels(tmp_path):
    out = tmp_path / "sac"
    assert baselines(["train", "--benchmark", "metaworld", "--task", "reach", "--algo", "sac", "--timesteps", "300",
                      "--render-size", "48", "--no-progress", "--out", str(out)]) == 0
    agent = make_agent(f"sb3:{out}")
    env = gym.make("gea/MetaWorld-reach-v0")
    obs, _ = env.reset(seed=0)
    agent.reset(0, gea_envs.spec_of(env), env, seed=0)
    action = agent.act([obs], [0])[0]
    assert action.shape == (4,) and np.all(np.abs(action) <= 1)
    env.close()


def test_policy_kwargs_name_a_feature_extractor():
    from gea_agent.baselines.networks import PatchCNN, resolve_policy_kwargs

    kwargs = resolve_policy_kwargs({"features_extractor": "patch_cnn", "features_extractor_kwargs": {"patch": 7},
                                    "net_arch": [64]})
    assert kwargs == {"features_extractor_class": PatchCNN, "features_extractor_kwargs": {"patch": 7},
                      "net_arch": [64]}
    with pytest.raises(ValueError, match="unknown features_extractor 'resnet'"):
        resolve_policy_kwargs({"features_extractor": "resnet"})


def test_patch_cnn_embeds_one_grid_cell_per_patch():
    import torch

    from gea_agent.baselines.networks import PatchCNN

    space = gym.spaces.Box(0, 255, shape=(3, 56, 56), dtype=np.uint8)
    net = PatchCNN(space, features_dim=32, patch=7)
    assert net.cnn[0](torch.zeros(1, 3, 56, 56)).shape[-2:] == (8, 8)
    assert net(torch.zeros(2, 3, 56, 56)).shape == (2, 32)
    normed = PatchCNN(space, features_dim=32, patch=7, layer_norm=True)
    embedding = normed.cnn[1](normed.cnn[0](torch.rand(2, 3, 56, 56)))
    # One normalisation over each frame's 32 x 8 x 8 patch embeddings (LayerNorm starts as identity affine).
    assert torch.allclose(embedding.mean(dim=(1, 2, 3)), torch.zeros(2), atol=1e-5)
    assert torch.allclose(embedding.std(dim=(1, 2, 3), unbiased=False), torch.ones(2), atol=1e-3)


# -- privileged-state experts (dm-control has no scripted expert) ---------------------------------
@pytest.fixture(scope="module")
def sac_state_run(tmp_path_factory):
    pytest.importorskip("dm_control", reason="needs the dmc extra")
    root = tmp_path_factory.mktemp("sac-state")
    hyperparams = root / "sac.yml"
    # A few gradient updates, not a trained expert: the plumbing is under test.
    hyperparams.write_text("dmc-state:\n  default: {render_size: 16, learning_starts: 100, batch_size: 32,"
                           " buffer_size: 1000, policy_kwargs: {net_arch: [32, 32]}}\n")
    out = root / "sac-cartpole"
    assert baselines(["train", "--benchmark", "dmc", "--task", "cartpole-swingup", "--algo", "sac", "--observation",
                      "state", "--timesteps", "300", "--hyperparams", str(hyperparams), "--no-progress",
                      "--out", str(out)]) == 0
    return out


def test_state_policy_is_an_mlp_on_the_privileged_state(sac_state_run):
    from stable_baselines3 import SAC

    config = json.loads((sac_state_run / "config.json").read_text())
    assert config["policy"] == "MlpPolicy" and config["observation"]["source"] == "state"
    model = SAC.load(sac_state_run / "model.zip")
    env = gym.make("gea/DMC-cartpole-swingup-v0", split="test")
    obs, _ = env.reset(seed=5)
    state = gea_envs.privileged_state(env)
    assert model.observation_space.shape == state.shape == (5,)  # cart position, pole cos/sin, velocities
    agent = make_agent(f"sb3:{sac_state_run}")
    agent.reset(0, gea_envs.spec_of(env), env, seed=5)
    # The agent reads the state from the env handle, not the frame: equal to SB3's own prediction.
    np.testing.assert_allclose(agent.act([obs], [0])[0], model.predict(state, deterministic=True)[0], rtol=1e-6)
    env.close()


def test_gea_collect_records_pixel_episodes_labelled_by_the_state_expert(sac_state_run, tmp_path):
    from gea_agent.data.collect import make_expert_for, run_attempt

    env = gym.make("gea/DMC-cartpole-swingup-v0", split="train", render_size=24, max_episode_steps=30)
    expert = make_expert_for(env, f"sb3:{sac_state_run}")
    first = run_attempt(env, expert, attempt=0, seed=11)
    again = run_attempt(env, expert, attempt=1, seed=11)
    assert len(first.actions) == 30 and np.stack(first.frames).shape == (31, 24, 24, 3)
    np.testing.assert_array_equal(np.stack(first.actions), np.stack(again.actions))  # reset per episode
    env.close()


def test_domains_without_a_state_say_so():
    env = gym.make("gea/Procgen-bigfish-v0")
    with pytest.raises(gea_envs.ExpertUnavailableError, match="procgen exposes no privileged state"):
        gea_envs.privileged_state(env)
    env.close()


def _shipped_entries():
    import yaml

    from gea_agent.baselines.train import ALGOS, HYPERPARAMS_DIR

    for algo in ALGOS:
        for key in yaml.safe_load((HYPERPARAMS_DIR / f"{algo}.yml").read_text()):
            yield algo, key


@pytest.mark.parametrize("algo, key", list(_shipped_entries()))
def test_every_shipped_hyperparameter_entry_builds_a_training_config(algo, key):
    import argparse

    from gea_agent.baselines.train import build_config

    benchmark, _, source = key.partition("-")
    args = argparse.Namespace(benchmark=benchmark, task=[gea_envs.list_tasks(benchmark)[0]], algo=algo,
                              split="train", hyperparams=None, observation=source or "rgb", timesteps=None,
                              n_envs=None, render_size=None, seed=0)
    config = build_config(args)
    assert config.timesteps > 0 and config.n_envs >= 1 and config.render_size > 0
    assert not set(config.algo_kwargs) & {"n_envs", "n_timesteps", "frame_stack", "render_size", "policy"}
    getattr(__import__("stable_baselines3"), algo.upper())  # the algorithm exists
    if source == "state":
        assert config.policy == "MlpPolicy"


def test_ppo_trains_on_procgen_with_its_shipped_hyperparameters(tmp_path):
    pytest.importorskip("procgen", reason="needs the procgen extra")
    out = tmp_path / "coinrun"
    assert baselines(["train", "--benchmark", "procgen", "--task", "coinrun", "--timesteps", "512", "--n-envs", "2",
                      "--no-progress", "--out", str(out)]) == 0
    agent = make_agent(f"sb3:{out}")
    env = gym.make("gea/Procgen-coinrun-v0", split="test")
    obs, _ = env.reset(seed=0)
    agent.reset(0, gea_envs.spec_of(env), env, seed=0)
    assert agent.act([obs], [0])[0] in gea_envs.spec_of(env).text_actions
    env.close()


def test_the_committed_sac_expert_swings_up_the_pole_on_a_test_episode():
    pytest.importorskip("dm_control", reason="needs the dmc extra")
    agent = make_agent("sb3:dmc-cartpole-swingup-sac-state")  # shipped in gea_agent/checkpoints
    env = gym.make("gea/DMC-cartpole-swingup-v0", split="test", render_size=16)
    obs, info = env.reset(seed=123)
    agent.reset(0, gea_envs.spec_of(env), env, seed=123)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act([obs], [0])[0])
        done = terminated or truncated
    # docs/baselines.md: returns 816-817 on the 10 leaderboard test episodes; success is >= 750.
    assert info["success"] and info["episode_return"] > 780
    env.close()


def test_the_committed_ppo_specialist_solves_most_test_episodes_sampled():
    """sb3:babyai-GoToRedBallNoDists-ppo,sample (README: 96% on 100 test episodes; random 30%) on
    the leaderboard's first 10 test episodes: a feature-extractor refactor once broke this checkpoint."""
    from leaderboard.runner import episode_seed

    agent = make_agent("sb3:babyai-GoToRedBallNoDists-ppo,sample")  # shipped in gea_agent/checkpoints
    env = gym.make("gea/BabyAI-GoToRedBallNoDists-v0", split="test")
    successes = 0
    for index in range(10):
        seed = episode_seed(0, "babyai", "GoToRedBallNoDists", index)
        obs, info = env.reset(seed=seed)
        agent.reset(0, gea_envs.spec_of(env), env, seed=seed)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(agent.act([obs], [0])[0])
            done = terminated or truncated
        successes += bool(info["success"])
    env.close()
    assert successes >= 8, f"{successes}/10 test episodes solved"  # 9/10 when written; random solves ~3
