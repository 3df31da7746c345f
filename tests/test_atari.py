"""Atari on the common interface: Dopamine settings, text actions from the ALE's meanings, seeds."""

from __future__ import annotations

import importlib.util
import sys

import gymnasium as gym
import numpy as np
import pytest

import gea_envs
from gea_envs import ExpertUnavailableError, InvalidActionError, MissingDependencyError, TextActionSpace, spec_of

pytest.importorskip("ale_py", reason="needs the atari extra")
from env_checks import strict_check_env

from gea_envs.domains import atari as atari_domain  # noqa: E402
from gea_envs.domains.atari import GAMES, action_text  # noqa: E402

PONG = "gea/Atari-Pong-v0"
BENCH = gea_envs.benchmark_config("atari")
TRAIN, TEST = BENCH.splits["train"], BENCH.splits["test"]



def play(env: gym.Env, actions: list[str]) -> list[np.ndarray]:
    return [env.step(a)[0]["rgb"] for a in actions]


# -- registration and benchmarks.yaml ---------------------------------------------------------
def test_the_papers_44_games_with_human_normaliser_constants():
    assert set(BENCH.tasks) == set(GAMES) and len(GAMES) == 44
    assert BENCH.normalizer == "abs_human" and BENCH.score == "normalized"
    assert (BENCH.tasks["Pong"].random_score, BENCH.tasks["Pong"].reference_score) == (-20.7, 14.6)
    assert (BENCH.tasks["Breakout"].random_score, BENCH.tasks["Breakout"].reference_score) == (1.7, 30.5)
    assert all(t.reference_score > t.random_score for t in BENCH.tasks.values())
    assert BENCH.paper_score == 32.7 and {p.method for p in BENCH.prior_work} == {"Gato", "MGDT (offline RL)"}


def test_time_limit_is_27000_agent_steps():
    assert BENCH.max_steps == 27000 == atari_domain.MAX_FRAMES_PER_EPISODE // atari_domain.FRAME_SKIP
    assert gym.spec(PONG).max_episode_steps == 27000


def test_check_env_passes_on_pong():
    strict_check_env(PONG)


@pytest.mark.slow
@pytest.mark.parametrize("game", sorted(GAMES))
def test_check_env_passes_on_every_game(game):
    strict_check_env(f"gea/Atari-{game}-v0")


# -- observations -----------------------------------------------------------------------------
def test_observation_is_84x84_rgb_and_the_game_instruction(make_env):
    env = make_env(PONG)
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space
    assert obs["rgb"].shape == (84, 84, 3) and obs["rgb"].dtype == np.uint8
    assert obs["instruction"].startswith("Play Pong: ")
    assert len(np.unique(obs["rgb"].reshape(-1, 3), axis=0)) > 2  # a real screen


def test_render_size_is_honoured(make_env):
    env = make_env(PONG, render_size=(105, 80))
    obs, _ = env.reset(seed=0)
    assert obs["rgb"].shape == (105, 80, 3) and obs in env.observation_space


def test_frame_is_the_max_of_the_last_two_emulator_frames(make_env):
    env = make_env("gea/Atari-SpaceInvaders-v0", render_size=(210, 160))  # native size: no resize
    env.reset(seed=0)
    base = env.unwrapped
    for _ in range(5):
        obs, *_ = env.step("fire")
    np.testing.assert_array_equal(obs["rgb"], np.maximum(base._screens[0], base._screens[1]))
    assert np.array_equal(base._screens[1], base.ale.getScreenRGB())


# -- actions ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "meaning, text",
    [("NOOP", "noop"), ("FIRE", "fire"), ("UPRIGHT", "up right"), ("DOWNLEFTFIRE", "down left fire")],
)
def test_ale_meanings_become_lowercase_words(meaning, text):
    assert action_text(meaning) == text


def test_unknown_meaning_is_a_clear_error():
    with pytest.raises(ValueError, match="cannot parse ALE action meaning 'JUMP'"):
        action_text("JUMP")


def test_vocabulary_is_the_games_minimal_action_set(make_env):
    env = make_env(PONG)
    assert isinstance(env.action_space, TextActionSpace)
    assert env.action_space.actions == ("noop", "fire", "right", "left", "right fire", "left fire")
    assert spec_of(env).text_actions == env.action_space.actions
    assert make_env("gea/Atari-Freeway-v0").action_space.actions == ("noop", "up", "down")
    assert make_env("gea/Atari-MsPacman-v0").action_space.n == 9
    assert make_env("gea/Atari-Seaquest-v0").action_space.n == 18


def test_invalid_action_raises_listing_the_vocabulary(make_env):
    env = make_env("gea/Atari-Freeway-v0")
    env.reset(seed=0)
    message = r"invalid text action 'left'; valid actions: \['noop', 'up', 'down'\]"
    with pytest.raises(InvalidActionError, match=message):
        env.step("left")


def test_invalid_action_in_noop_mode_leaves_the_game_as_it_was(make_env):
    env = make_env(PONG, invalid_action="noop")
    obs0, _ = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step("jump")
    assert info["invalid_action"] and (reward, terminated, truncated) == (0.0, False, False)
    np.testing.assert_array_equal(obs["rgb"], obs0["rgb"])


def test_success_is_reaching_the_human_score(make_env):
    env = make_env(PONG)
    env.reset(seed=0)
    assert env.unwrapped.human_score == 14.6
    assert env.step("noop")[4]["success"] is False
    env.unwrapped.human_score = -21.0  # any return reaches it
    assert env.step("noop")[4]["success"] is True


# -- seeding and splits -----------------------------------------------------------------------
def test_same_seed_gives_the_same_episode(make_env):
    env_a, env_b = make_env("gea/Atari-Breakout-v0"), make_env("gea/Atari-Breakout-v0")
    obs_a, info_a = env_a.reset(seed=3)
    obs_b, info_b = env_b.reset(seed=3)
    assert info_a["sim_seed"] == info_b["sim_seed"] == TEST.start + 3
    np.testing.assert_array_equal(obs_a["rgb"], obs_b["rgb"])
    assert obs_a["instruction"] == obs_b["instruction"]
    actions = [["noop", "fire", "right", "left"][i % 4] for i in range(150)]
    for frame_a, frame_b in zip(play(env_a, actions), play(env_b, actions), strict=True):
        np.testing.assert_array_equal(frame_a, frame_b)


def test_different_seeds_change_the_sticky_actions_not_the_first_frame(make_env):
    # Atari is deterministic apart from sticky actions: a new seed is a new draw of the action
    # repeats (the paper's in-distribution protocol), so first frames agree and trajectories don't.
    env = make_env("gea/Atari-Breakout-v0")
    actions = [["fire", "right", "left", "noop"][i % 4] for i in range(150)]
    firsts, trajectories = [], []
    for seed in (0, 1):
        firsts.append(env.reset(seed=seed)[0]["rgb"])
        trajectories.append(np.stack(play(env, actions)))
    np.testing.assert_array_equal(firsts[0], firsts[1])
    assert not np.array_equal(trajectories[0], trajectories[1])


@pytest.mark.parametrize("split", ["train", "test"])
def test_sim_seeds_stay_in_the_split(make_env, split):
    env = make_env(PONG, split=split)
    bounds = BENCH.splits[split]
    seeds = [env.reset(seed=s)[1]["sim_seed"] for s in (0, 1, 2**31 + 5)] + [env.reset()[1]["sim_seed"]]
    assert all(bounds.start <= s < bounds.stop for s in seeds), seeds
    assert not TRAIN.overlaps(TEST)


# -- expert and dependencies ------------------------------------------------------------------
def test_no_scripted_expert_names_the_sb3_plan(make_env):
    with pytest.raises(ExpertUnavailableError, match="SB3"):
        gea_envs.make_expert(make_env(PONG))


def test_missing_ale_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ale_py", None)
    spec = importlib.util.spec_from_file_location("_atari_probe", atari_domain.__file__)
    module = importlib.util.module_from_spec(spec)
    with pytest.raises(MissingDependencyError, match=r"pip install -e '\.\[atari\]'"):
        spec.loader.exec_module(module)


@pytest.mark.slow
def test_every_games_vocabulary_parses():
    for game in GAMES:
        env = gym.make(f"gea/Atari-{game}-v0", split="test")
        try:
            actions = env.action_space.actions
            assert actions[0] == "noop" and len(set(actions)) == len(actions), game
        finally:
            env.close()
