"""Procgen on the common interface: one level per episode, text button combos, level splits."""

from __future__ import annotations

import importlib.util
import sys

import gymnasium as gym
import numpy as np
import pytest

import gea_envs
from gea_envs import ExpertUnavailableError, InvalidActionError, MissingDependencyError, TextActionSpace, spec_of

pytest.importorskip("procgen", reason="needs the procgen extra")
pytest.importorskip("gym3", reason="needs the procgen extra")
pytest.importorskip("shimmy", reason="needs the procgen extra")
from env_checks import strict_check_env

from gea_envs.domains import procgen as procgen_domain  # noqa: E402
from gea_envs.domains.procgen import GAMES, TEXT_ACTIONS  # noqa: E402

COINRUN = "gea/Procgen-coinrun-v0"
BENCH = gea_envs.benchmark_config("procgen")
TRAIN, TEST = BENCH.splits["train"], BENCH.splits["test"]



# -- registration and benchmarks.yaml ---------------------------------------------------------
def test_all_16_games_are_registered_with_normaliser_constants():
    assert set(BENCH.tasks) == set(GAMES) and len(GAMES) == 16
    assert BENCH.score == "normalized" and BENCH.normalizer == "minmax" and "Cobbe" in BENCH.normalizer_source
    assert (BENCH.tasks["coinrun"].random_score, BENCH.tasks["coinrun"].reference_score) == (5.0, 10.0)
    assert (BENCH.tasks["fruitbot"].random_score, BENCH.tasks["fruitbot"].reference_score) == (-1.5, 32.4)
    assert BENCH.paper_score == 44.0 and BENCH.episodes == 50
    assert all(f"gea/Procgen-{game}-v0" in gym.registry for game in GAMES)


def test_train_levels_are_the_standard_200_and_test_levels_disjoint():
    assert (TRAIN.start, TRAIN.stop) == (0, 200)
    assert not TRAIN.overlaps(TEST)


def test_check_env_passes_on_coinrun():
    strict_check_env(COINRUN)


@pytest.mark.slow
@pytest.mark.parametrize("game", sorted(GAMES))
def test_check_env_passes_on_every_game(game):
    strict_check_env(f"gea/Procgen-{game}-v0")


# -- observations -----------------------------------------------------------------------------
def test_observation_is_64x64_rgb_and_the_game_instruction(make_env):
    env = make_env(COINRUN)
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space
    assert obs["rgb"].shape == (64, 64, 3) and obs["rgb"].dtype == np.uint8
    assert obs["instruction"].startswith("Play CoinRun: ") and "coin" in obs["instruction"]
    assert obs["rgb"].std() > 5  # a real game frame


@pytest.mark.parametrize("size", [32, 96, (48, 80)])
def test_render_size_is_honoured(make_env, size):
    env = make_env(COINRUN, render_size=size)
    obs, _ = env.reset(seed=0)
    expected = (size, size, 3) if isinstance(size, int) else (*size, 3)
    assert obs["rgb"].shape == expected and obs in env.observation_space
    obs, *_ = env.step("right")
    assert obs["rgb"].shape == expected


def test_every_game_has_a_distinct_instruction():
    instructions = {procgen_domain.instruction_for(game) for game in GAMES}
    assert len(instructions) == 16
    assert all(set(text) <= set(gea_envs.core.INSTRUCTION_CHARSET) for text in instructions)


# -- actions ----------------------------------------------------------------------------------
def test_vocabulary_is_the_15_button_combos(make_env):
    env = make_env(COINRUN)
    assert isinstance(env.action_space, TextActionSpace) and env.action_space.n == 15
    assert env.action_space.actions == TEXT_ACTIONS
    assert {"left", "right", "up", "down", "noop", "fire", "down left", "up right"} <= set(TEXT_ACTIONS)
    spec = spec_of(env)
    assert (spec.action_type, spec.simulator, spec.text_actions) == ("text", "Procgen", TEXT_ACTIONS)


def test_vocabulary_follows_procgens_action_order():
    from procgen import ProcgenGym3Env

    combos = ProcgenGym3Env(num=1, env_name="coinrun").get_combos()
    assert [tuple(c) for c in combos] == list(procgen_domain.COMBOS)
    names = {"LEFT": "left", "RIGHT": "right", "UP": "up", "DOWN": "down", "D": "fire"}
    for combo, text in zip(procgen_domain.COMBOS, TEXT_ACTIONS, strict=True):
        if not combo:
            assert text == "noop"
        elif len(combo) == 1 and combo[0] in names:
            assert text == names[combo[0]]
        elif len(combo) == 2:
            assert set(text.split()) == {names[k] for k in combo}
        else:
            assert text == f"button {combo[0].lower()}"


def test_invalid_action_raises_listing_the_vocabulary(make_env):
    env = make_env(COINRUN)
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match=r"invalid text action 'jump'; valid actions: \['down left'"):
        env.step("jump")
    with pytest.raises(InvalidActionError, match="expected a text action"):
        env.step(3)


def test_invalid_action_in_noop_mode_counts_against_the_games_time_limit(make_env):
    env = make_env("gea/Procgen-maze-v0", invalid_action="noop")  # maze: 500 steps
    obs0, _ = env.reset(seed=0)
    results = [env.step("jump") for _ in range(500)]
    assert all(r[4]["invalid_action"] for r in results)
    assert [r[3] for r in results] == [False] * 499 + [True]
    np.testing.assert_array_equal(results[-1][0]["rgb"], obs0["rgb"])


def test_episode_is_truncated_at_the_time_limit(make_env):
    env = make_env(COINRUN)
    env.reset(seed=0)
    for steps in range(1, 1001):  # noqa: B007 (read after the loop)
        _, _, terminated, truncated, info = env.step("noop")  # standing still never ends coinrun
        if terminated or truncated:
            break
    assert (steps, terminated, truncated, info["success"]) == (1000, False, True, False)


def test_success_is_the_level_complete_flag(make_env):
    # Seeded random play completes some easy CoinRun levels; success comes with the goal reward.
    env = make_env(COINRUN, split="train")
    rng = np.random.default_rng(0)
    outcomes = []
    for level in range(12):
        env.reset(seed=level)
        done, episode_return = False, 0.0
        while not done:
            _, reward, terminated, truncated, info = env.step(TEXT_ACTIONS[int(rng.integers(15))])
            episode_return += reward
            done = terminated or truncated
        outcomes.append((info["success"], terminated, episode_return))
    assert any(success for success, _, _ in outcomes)
    for success, terminated, episode_return in outcomes:
        assert success == (episode_return == 10.0)
        assert terminated or not success


# -- seeding and splits -----------------------------------------------------------------------
def test_same_seed_gives_the_same_level_and_trajectory(make_env):
    env_a, env_b = make_env(COINRUN), make_env(COINRUN)
    obs_a, info_a = env_a.reset(seed=7)
    obs_b, info_b = env_b.reset(seed=7)
    assert info_a["sim_seed"] == info_b["sim_seed"] == TEST.start + 7
    np.testing.assert_array_equal(obs_a["rgb"], obs_b["rgb"])
    assert obs_a["instruction"] == obs_b["instruction"]
    rng = np.random.default_rng(1)
    for _ in range(50):
        action = TEXT_ACTIONS[int(rng.integers(15))]
        step_a, step_b = env_a.step(action), env_b.step(action)
        np.testing.assert_array_equal(step_a[0]["rgb"], step_b[0]["rgb"])
        assert step_a[1:4] == step_b[1:4]


def test_reset_with_the_same_seed_repeats_the_level(make_env):
    env = make_env("gea/Procgen-maze-v0")
    first, _ = env.reset(seed=3)
    for _ in range(5):
        env.step("right")
    again, _ = env.reset(seed=3)
    np.testing.assert_array_equal(first["rgb"], again["rgb"])


def test_different_seeds_give_different_levels(make_env):
    env = make_env("gea/Procgen-maze-v0")
    frames = [env.reset(seed=s)[0]["rgb"] for s in range(4)]
    assert all(not np.array_equal(frames[i], frames[j]) for i in range(4) for j in range(i + 1, 4))


@pytest.mark.parametrize("split", ["train", "test"])
def test_levels_stay_in_the_split(make_env, split):
    env = make_env(COINRUN, split=split)
    bounds = BENCH.splits[split]
    seeds = [env.reset(seed=s)[1]["sim_seed"] for s in (0, 1, 199, 200, 2**31 - 1)]
    seeds += [env.reset()[1]["sim_seed"] for _ in range(5)]
    assert all(bounds.start <= s < bounds.stop for s in seeds), seeds
    assert env.reset(seed=3)[1]["sim_seed"] == bounds.start + 3


def test_train_seed_wraps_into_the_200_training_levels(make_env):
    env = make_env(COINRUN, split="train")
    assert env.reset(seed=205)[1]["sim_seed"] == 5
    frame_205 = env.reset(seed=205)[0]["rgb"]
    np.testing.assert_array_equal(frame_205, env.reset(seed=5)[0]["rgb"])


def test_train_and_test_give_different_levels_for_the_same_seed(make_env):
    train, test = make_env(COINRUN, split="train"), make_env(COINRUN, split="test")
    assert not np.array_equal(train.reset(seed=0)[0]["rgb"], test.reset(seed=0)[0]["rgb"])


# -- expert and dependencies ------------------------------------------------------------------
def test_no_scripted_expert_names_the_sb3_plan(make_env):
    env = make_env(COINRUN)
    with pytest.raises(ExpertUnavailableError, match="SB3 PPO"):
        gea_envs.make_expert(env)


def test_missing_procgen_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "procgen", None)  # "import procgen" now fails
    spec = importlib.util.spec_from_file_location("_procgen_probe", procgen_domain.__file__)
    module = importlib.util.module_from_spec(spec)
    with pytest.raises(MissingDependencyError, match=r"pip install -e '\.\[procgen\]'"):
        spec.loader.exec_module(module)
