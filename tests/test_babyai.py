"""BabyAI on the common interface: observations, text actions, seeding, splits and the bot expert."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import gea_envs
from gea_envs import EmbodimentSpec, InvalidActionError, TextActionSpace, spec_of
from gea_envs.domains.babyai import TEXT_ACTIONS

GOTO = "gea/BabyAI-GoToRedBall-v0"
SPLITS = gea_envs.benchmark_config("babyai").splits  # the declared seed ranges

# Levels where minigrid's BabyAIBot is known to fall short of 95% on our test seeds. None so far:
# a measured sweep (20 test-split episodes per level) gave 100% on all 17 levels.
KNOWN_BOT_FAILURES: dict[str, float] = {}


# -- observations -----------------------------------------------------------------------------
def test_observation_is_in_observation_space(make_env):
    env = make_env(GOTO)
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space
    obs, *_ = env.step("move forward")
    assert obs in env.observation_space


def test_observation_has_rgb_and_instruction(make_env):
    obs, _ = make_env(GOTO).reset(seed=0)
    assert set(obs) == {"rgb", "instruction"}
    assert obs["rgb"].dtype == np.uint8 and obs["rgb"].shape == (128, 128, 3)
    assert isinstance(obs["instruction"], str)
    assert obs["instruction"] == "go to the red ball"


@pytest.mark.parametrize("render_size, shape", [(64, (64, 64, 3)), ((48, 80), (48, 80, 3))])
def test_rgb_shape_follows_render_size(make_env, render_size, shape):
    env = make_env(GOTO, render_size=render_size)
    obs, _ = env.reset(seed=0)
    assert obs["rgb"].shape == shape
    assert env.observation_space["rgb"].shape == shape
    assert obs in env.observation_space


def test_bad_render_size_is_a_clear_error():
    with pytest.raises(ValueError, match=r"render_size must be a positive int or \(height, width\), got \(64, 64, 3\)"):
        gym.make(GOTO, render_size=(64, 64, 3))


def test_instruction_is_the_level_mission(make_env):
    env = make_env("gea/BabyAI-OpenDoorColor-v0")
    obs, _ = env.reset(seed=0)
    assert obs["instruction"] == env.unwrapped.level.mission
    assert obs["instruction"].startswith("open the ")


def test_render_returns_the_observation_frame(make_env):
    env = make_env(GOTO, render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(env.render(), obs["rgb"])
    obs, *_ = env.step("turn left")
    np.testing.assert_array_equal(env.render(), obs["rgb"])


def test_render_returns_a_copy(make_env):
    env = make_env(GOTO, render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    env.render()[:] = 0
    np.testing.assert_array_equal(env.render(), obs["rgb"])


def test_frame_changes_when_the_agent_turns(make_env):
    env = make_env(GOTO)
    obs0, _ = env.reset(seed=0)
    obs1, *_ = env.step("turn left")
    assert not np.array_equal(obs0["rgb"], obs1["rgb"])


# -- spec and action space --------------------------------------------------------------------
def test_spec_of_gives_the_text_embodiment(make_env):
    spec = spec_of(make_env(GOTO))
    assert isinstance(spec, EmbodimentSpec)
    assert (spec.benchmark, spec.task, spec.simulator) == ("babyai", "GoToRedBall", "BabyAI")
    assert (spec.action_type, spec.control, spec.action_dim) == ("text", "discrete", None)
    assert spec.text_actions == TEXT_ACTIONS
    assert spec.domain == "navigation" and spec.camera == "top-down view of the whole grid"
    assert all(getattr(spec, f) for f in ("embodiment", "agent_description", "actions_description"))


def test_spec_round_trips_through_dict(make_env):
    spec = spec_of(make_env(GOTO))
    assert EmbodimentSpec.from_dict(spec.to_dict()) == spec


def test_action_space_is_the_text_vocabulary(make_env):
    env = make_env(GOTO)
    assert isinstance(env.action_space, TextActionSpace)
    assert env.action_space.actions == TEXT_ACTIONS


def test_text_actions_map_to_minigrid_actions():
    from minigrid.core.actions import Actions

    names = {"turn left": "left", "turn right": "right", "move forward": "forward", "pick up": "pickup"}
    assert [Actions[names.get(text, text)].value for text in TEXT_ACTIONS] == list(range(len(Actions)))


def test_random_text_actions_run_to_the_time_limit(make_env):
    env = make_env(GOTO)
    env.action_space.seed(0)
    env.reset(seed=0)
    limit = env.unwrapped.level.max_steps
    for steps in range(1, limit + 1):  # noqa: B007 (read after the loop)
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert info["invalid_action"] is False
        if terminated or truncated:
            break
    assert terminated or (truncated and steps == limit)


# -- action errors ----------------------------------------------------------------------------
def test_invalid_text_action_raises_listing_valid_actions(make_env):
    env = make_env(GOTO)
    env.reset(seed=0)
    with pytest.raises(InvalidActionError) as err:
        env.step("jump")
    message = str(err.value)
    assert "invalid text action 'jump'" in message
    assert f"valid actions: {list(TEXT_ACTIONS)}" in message


def test_integer_action_is_rejected_asking_for_text(make_env):
    env = make_env(GOTO)
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match=r"expected a text action \(str\), got int 2; valid actions"):
        env.step(2)


def test_invalid_action_noop_leaves_the_frame_unchanged(make_env):
    env = make_env(GOTO, invalid_action="noop")
    obs0, _ = env.reset(seed=0)
    obs1, reward, terminated, truncated, info = env.step("jump")
    assert info["invalid_action"] is True and info["success"] is False
    assert (reward, terminated, truncated) == (0.0, False, False)
    np.testing.assert_array_equal(obs1["rgb"], obs0["rgb"])
    assert obs1["instruction"] == obs0["instruction"]


def test_invalid_action_noop_then_valid_action_steps_normally(make_env):
    env = make_env(GOTO, invalid_action="noop")
    obs0, _ = env.reset(seed=0)
    env.step("jump")
    obs, _, _, _, info = env.step("turn left")
    assert info["invalid_action"] is False
    assert not np.array_equal(obs["rgb"], obs0["rgb"])


def test_invalid_action_noop_counts_against_the_time_limit(make_env):
    env = make_env(GOTO, invalid_action="noop")
    env.reset(seed=0)
    limit = env.unwrapped.level.max_steps
    truncations = [env.step("jump")[3] for _ in range(limit)]
    assert truncations == [False] * (limit - 1) + [True]


def test_text_action_is_case_and_whitespace_insensitive(make_env):
    env_a, env_b = make_env(GOTO), make_env(GOTO)
    env_a.reset(seed=0)
    env_b.reset(seed=0)
    obs_a, *_, info_a = env_a.step("  Move Forward ")
    obs_b, *_ = env_b.step("move forward")
    assert info_a["invalid_action"] is False
    np.testing.assert_array_equal(obs_a["rgb"], obs_b["rgb"])


# -- seeding and splits -----------------------------------------------------------------------
def test_same_seed_gives_identical_first_observation(make_env):
    env_a, env_b = make_env(GOTO), make_env(GOTO)
    obs_a, info_a = env_a.reset(seed=7)
    obs_b, info_b = env_b.reset(seed=7)
    np.testing.assert_array_equal(obs_a["rgb"], obs_b["rgb"])
    assert obs_a["instruction"] == obs_b["instruction"]
    assert info_a["sim_seed"] == info_b["sim_seed"]


def test_reset_with_same_seed_repeats_the_episode(make_env):
    env = make_env("gea/BabyAI-GoToLocalS8N7-v0")
    obs_a, _ = env.reset(seed=3)
    env.step("move forward")
    obs_b, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs_a["rgb"], obs_b["rgb"])
    assert obs_a["instruction"] == obs_b["instruction"]


def test_same_seed_gives_identical_expert_trajectory(make_env, run_expert):
    env_id = "gea/BabyAI-GoToLocalS8N7-v0"
    a = run_expert(make_env(env_id), seed=5)
    b = run_expert(make_env(env_id), seed=5)
    assert a["actions"] and a["actions"] == b["actions"]
    assert a["rewards"] == b["rewards"]
    np.testing.assert_array_equal(a["first_obs"]["rgb"], b["first_obs"]["rgb"])


def test_different_seeds_give_different_first_observations(make_env):
    env = make_env("gea/BabyAI-GoToLocalS8N7-v0")
    frames = [env.reset(seed=s)[0]["rgb"] for s in range(4)]
    assert all(not np.array_equal(frames[i], frames[j]) for i in range(4) for j in range(i + 1, 4))


def test_different_seeds_give_different_instructions(make_env):
    env = make_env("gea/BabyAI-GoToLocalS8N7-v0")
    assert len({env.reset(seed=s)[0]["instruction"] for s in range(8)}) > 1


def test_declared_train_and_test_ranges_are_disjoint():
    assert not SPLITS["train"].overlaps(SPLITS["test"])


@pytest.mark.parametrize("split", ["train", "test"])
def test_sim_seed_stays_in_the_declared_split_range(make_env, split):
    env = make_env(GOTO, split=split)
    low, high = SPLITS[split].start, SPLITS[split].stop
    seeds = [env.reset(seed=s)[1]["sim_seed"] for s in (0, 1, 12345, 2**31 + 5)]
    seeds += [env.reset()[1]["sim_seed"] for _ in range(5)]
    assert all(low <= s < high for s in seeds), seeds
    assert env.reset(seed=3)[1]["sim_seed"] == low + 3


def test_train_and_test_splits_give_different_episodes_for_the_same_seed(make_env):
    train, test = make_env(GOTO, split="train"), make_env(GOTO, split="test")
    obs_train, info_train = train.reset(seed=0)
    obs_test, info_test = test.reset(seed=0)
    assert info_train["sim_seed"] != info_test["sim_seed"]
    assert not np.array_equal(obs_train["rgb"], obs_test["rgb"])


def test_unseeded_reset_after_seeded_reset_is_reproducible(make_env):
    env_a, env_b = make_env(GOTO), make_env(GOTO)
    env_a.reset(seed=11)
    env_b.reset(seed=11)
    assert env_a.reset()[1]["sim_seed"] == env_b.reset()[1]["sim_seed"]


# -- expert -----------------------------------------------------------------------------------
@pytest.mark.parametrize("task", ["GoToRedBall", "OpenDoorColor", "PickupLoc"])
def test_bot_solves_a_few_episodes(make_env, run_expert, task):
    env = make_env(f"gea/BabyAI-{task}-v0")
    results = [run_expert(env, seed=s) for s in range(3)]
    assert all(r["success"] for r in results), [len(r["actions"]) for r in results]
    assert all(r["rewards"][-1] > 0 for r in results)


def test_expert_emits_valid_text_actions(make_env):
    env = make_env("gea/BabyAI-OpenDoorColor-v0")
    expert = gea_envs.make_expert(env)
    obs, _ = env.reset(seed=1)
    for _ in range(5):
        action = expert.act(obs)
        assert action in TEXT_ACTIONS
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break


def test_expert_follows_the_env_across_resets(make_env):
    env = make_env("gea/BabyAI-GoToObj-v0")
    expert = gea_envs.make_expert(env)
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(expert.act(obs))
            done = terminated or truncated
        assert info["success"], seed


@pytest.mark.slow
@pytest.mark.parametrize("task", gea_envs.list_tasks("babyai"))
def test_bot_solves_every_level(make_env, run_expert, task):
    env = make_env(f"gea/BabyAI-{task}-v0")
    episodes = 20
    rate = sum(run_expert(env, seed=s)["success"] for s in range(episodes)) / episodes
    print(f"BabyAI {task}: expert success {rate:.2f} over {episodes} test episodes")
    assert rate >= KNOWN_BOT_FAILURES.get(task, 0.95), f"{task}: bot success {rate:.2f}"


# -- privileged state (a critic's input, never an agent's) ------------------------------------
@pytest.mark.parametrize("task", ["GoToLocalS8N7", "GoToRedBlueBall", "PickupDist", "PickupLoc", "OpenDoorColor"])
def test_privileged_actions_to_go_is_the_bots_episode_length(make_env, task):
    # The bot takes shortest paths in these one-room levels (OpenDoorColor: walls to the doors), so the
    # search's count at reset is a lower bound of its episode length and equal to it on most seeds.
    env = make_env(f"gea/BabyAI-{task}-v0")
    expert, level = gea_envs.make_expert(env), env.unwrapped.level
    equal = 0
    for seed in range(12):
        obs, _ = env.reset(seed=seed)
        state = gea_envs.privileged_state(env)
        assert state.dtype == np.float32 and state.shape == (4,) and state[1] == 0.0 and state[2] == 1.0
        predicted, steps, done = round(float(state[0]) * level.max_steps), 0, False
        while not done:
            obs, _, terminated, truncated, info = env.step(expert.act(obs))
            steps, done = steps + 1, terminated or truncated
            if not done:
                assert gea_envs.privileged_state(env)[1] == pytest.approx(steps / level.max_steps)
        assert info["success"] and predicted <= steps
        equal += predicted == steps
    assert equal >= 8, equal


def test_privileged_actions_to_go_falls_by_one_per_step_on_a_shortest_path(make_env):
    env = make_env("gea/BabyAI-GoToLocalS8N7-v0")
    expert, level = gea_envs.make_expert(env), env.unwrapped.level
    obs, _ = env.reset(seed=0)
    to_go = [round(float(gea_envs.privileged_state(env)[0]) * level.max_steps)]
    for _ in range(to_go[0] - 1):
        obs, *_ = env.step(expert.act(obs))
        to_go.append(round(float(gea_envs.privileged_state(env)[0]) * level.max_steps))
    assert to_go == list(range(to_go[0], 0, -1))
    env.step("turn left")  # off the path: one more action to go (turning back), not fewer
    assert round(float(gea_envs.privileged_state(env)[0]) * level.max_steps) == 2


def test_progress_reward_is_a_potential_difference_that_sums_to_the_start_distance(make_env):
    # Telescoping: whatever the path, an episode's progress terms add up to progress_reward x the
    # actions to go at reset (the potential is 0 once the mission is done). Default: minigrid's reward.
    dense, sparse = make_env("gea/BabyAI-PickupDist-v0", progress_reward=0.1), make_env("gea/BabyAI-PickupDist-v0")
    expert = gea_envs.make_expert(dense)
    for seed in range(4):
        obs, _ = dense.reset(seed=seed)
        sparse.reset(seed=seed)
        level = dense.unwrapped.level
        start = round(float(gea_envs.privileged_state(dense)[0]) * level.max_steps)
        totals, first = [0.0, 0.0], True
        while True:
            action = "turn left" if first else expert.act(obs)  # off the bot's path first, then the bot
            obs, reward, terminated, truncated, info = dense.step(action)
            _, plain, *_ = sparse.step(action)
            totals = [totals[0] + reward, totals[1] + plain]
            if first:  # one step's term: 0.1 x the change in actions to go
                after = round(float(gea_envs.privileged_state(dense)[0]) * level.max_steps)
                assert reward == pytest.approx(0.1 * (start - after)) and plain == 0.0
            first = False
            if terminated or truncated:
                break
        assert info["success"] and totals[0] - totals[1] == pytest.approx(0.1 * start)
