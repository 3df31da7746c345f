"""ManiSkill 3 on the common interface: camera frames, relative / absolute joint actions, seeds, the planner expert.

SAPIEN renders through Vulkan (Mesa >= 25 lavapipe without a GPU: scripts/install-system-deps.sh).
The first env of a process takes ~10 s (renderer start-up) and RGB steps run at ~10-15/s on CPU,
so the default tests share one PushCube env and run one short expert episode; the sweeps over
every task are marked slow.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import gea_envs
from gea_envs import EmbodimentSpec, InvalidActionError, spec_of

pytest.importorskip("mani_skill", reason="needs the maniskill extra")
pytest.importorskip("mplib", reason="needs the maniskill extra")
from env_checks import strict_check_env
from vulkan import NO_VULKAN, skip_without_vulkan  # noqa: E402

from gea_envs.domains import maniskill as ms  # noqa: E402

PUSH = "gea/ManiSkill-PushCube-v0"
BENCH = gea_envs.benchmark_config("maniskill")
TRAIN, TEST = BENCH.splits["train"], BENCH.splits["test"]

# Per-task floor of the slow expert sweep (5 test-split episodes per task, default 0.8). The
# planner itself fails on part of PegInsertionSide and PlugCharger (7/10 and 2-4/10 on test seeds
# with the leaderboard); the sweep's main check is that every replay ends as its plan did.
KNOWN_EXPERT_SHORTFALLS: dict[str, float] = {"PegInsertionSide": 0.2, "PlugCharger": 0.2}


def make_or_skip(make, env_id: str, **kwargs) -> gym.Env:
    """Build a ManiSkill env; without Vulkan skip, naming the extra's set-up (so CI=true fails)."""
    with skip_without_vulkan():
        return make(env_id, **kwargs)


@pytest.fixture(scope="module")
def push(make_module_env) -> gym.Env:
    """One shared PushCube env (test split, rgb_array render mode); every test resets it itself."""
    return make_or_skip(make_module_env, PUSH, render_mode="rgb_array")


@pytest.fixture(scope="module")
def push_abs(make_module_env) -> gym.Env:
    """A PushCube env in the absolute pd_joint_pos mode (test split)."""
    return make_or_skip(make_module_env, PUSH, control_mode="pd_joint_pos")


def test_tasks_match_benchmarks_yaml():
    assert list(BENCH.tasks) == list(ms.TASKS)
    assert list(ms.TASKS) == ["StackCube", "PegInsertionSide", "PlugCharger", "PushCube", "PickCube"]
    assert len({t.instruction for t in ms.TASKS.values()}) == 5
    assert gym.spec(PUSH).max_episode_steps == 200


def test_check_env_passes_on_push_cube(push):
    strict_check_env(push)


@pytest.mark.slow
@pytest.mark.parametrize("task", list(ms.TASKS))
def test_check_env_passes_on_every_task(make_env, task):
    strict_check_env(make_or_skip(make_env, f"gea/ManiSkill-{task}-v0", render_mode="rgb_array"))


# -- observations -----------------------------------------------------------------------------
def test_observation_is_the_base_camera_image_and_the_instruction(push):
    obs, _ = push.reset(seed=0)
    assert obs in push.observation_space
    assert obs["rgb"].shape == (128, 128, 3) and obs["rgb"].dtype == np.uint8
    assert obs["rgb"].std() > 10  # a rendered scene, not a black buffer
    assert obs["instruction"] == ms.TASKS["PushCube"].instruction == "push the blue cube onto the red and white target"
    np.testing.assert_array_equal(push.render(), obs["rgb"])


def test_render_size_is_rendered_natively(make_env):
    env = make_or_skip(make_env, PUSH, render_size=(48, 64))
    obs, _ = env.reset(seed=0)
    assert obs["rgb"].shape == (48, 64, 3) and obs in env.observation_space


def test_moving_the_arm_changes_the_frame(push):
    obs0, _ = push.reset(seed=0)
    action = np.full(8, 0.5, dtype=np.float32)  # every arm joint +0.05 rad a step
    for _ in range(5):
        obs, *_ = push.step(action)
    assert not np.array_equal(obs0["rgb"], obs["rgb"])


# -- spec and actions -------------------------------------------------------------------------
def test_spec_is_the_panda_in_relative_joint_mode_by_default(push, push_abs):
    spec = spec_of(push)
    assert isinstance(spec, EmbodimentSpec) and EmbodimentSpec.from_dict(spec.to_dict()) == spec
    assert (spec.benchmark, spec.task, spec.embodiment) == ("maniskill", "PushCube", "Franka Panda arm")
    assert (spec.action_type, spec.action_dim, spec.action_low, spec.action_high) == ("continuous", 8, -1.0, 1.0)
    assert "pd_joint_delta_pos" in spec.control and "base_camera" in spec.camera
    assert push.unwrapped.sim.control_mode == "pd_joint_delta_pos"
    assert "pd_joint_pos" in spec_of(push_abs).control and push_abs.unwrapped.sim.control_mode == "pd_joint_pos"


def test_unknown_control_mode_is_a_clear_error(make_env):
    with pytest.raises(ValueError, match=r"control_mode 'pd_ee_delta_pose' is not supported"):
        make_env(PUSH, control_mode="pd_ee_delta_pose")


def test_relative_action_moves_each_joint_by_a_tenth_of_a_radian_per_unit(push):
    push.reset(seed=0)
    robot = push.unwrapped.sim.agent.robot
    before = robot.get_qpos()[0, :7].cpu().numpy()
    target = push.unwrapped.sim.agent.controller.controllers["arm"]
    action = np.array([0.5, -0.5, 0.0, 1.0, 0.0, -1.0, 0.2, 1.0], dtype=np.float32)
    push.step(action)
    drive = target._target_qpos[0].cpu().numpy()
    np.testing.assert_allclose(drive - before, 0.1 * action[:7], atol=1e-6)
    np.testing.assert_array_equal(push.unwrapped.scale.to_sim(action), action)  # ManiSkill scales it itself


def test_joint_scale_is_4_radians_per_unit_clipped_to_the_joint_limits(push_abs):
    scale = push_abs.unwrapped.scale
    space = push_abs.unwrapped.sim.action_space
    np.testing.assert_array_equal(scale.to_sim(-np.ones(8, dtype=np.float32)), space.low)
    np.testing.assert_array_equal(scale.to_sim(np.ones(8, dtype=np.float32)), space.high)
    action = np.array([0.25, -0.1, 0.0, -0.5, 0.0, 0.5, 0.2, -1.0], dtype=np.float32)
    expected = np.array([1.0, -0.4, 0.0, -2.0, 0.0, 2.0, 0.8, -1.0], dtype=np.float32)
    np.testing.assert_array_equal(scale.to_sim(action), expected)


def test_joint_scale_round_trips_joint_targets_bit_for_bit(push_abs):
    # The expert's recorded targets must reach the simulator unchanged (insertions are chaotic).
    scale = push_abs.unwrapped.scale
    space = push_abs.unwrapped.sim.action_space
    targets = np.random.default_rng(0).uniform(space.low, space.high, size=(1000, 8)).astype(np.float32)
    for target in targets:
        np.testing.assert_array_equal(scale.to_sim(scale.to_agent(target)), target)


@pytest.mark.parametrize("action", [np.zeros(7), np.zeros((1, 8)), 0.5])
def test_wrong_action_shape_raises(push, action):
    push.reset(seed=0)
    with pytest.raises(InvalidActionError, match=r"maniskill takes a float vector of shape \(8,\)"):
        push.step(action)


def test_non_finite_action_raises(push):
    push.reset(seed=0)
    with pytest.raises(InvalidActionError, match="finite"):
        push.step(np.full(8, np.nan, dtype=np.float32))


# -- seeding and splits -----------------------------------------------------------------------
def test_same_seed_repeats_the_episode_and_seeds_differ(push):
    frames = [push.reset(seed=s)[0]["rgb"] for s in (3, 4, 3)]
    np.testing.assert_array_equal(frames[0], frames[2])
    assert not np.array_equal(frames[0], frames[1])


def test_split_sim_seeds_stay_in_their_disjoint_ranges(make_env, push):
    assert push.reset(seed=3)[1]["sim_seed"] == TEST.start + 3
    train = make_or_skip(make_env, PUSH, split="train")
    seeds = [train.reset(seed=s)[1]["sim_seed"] for s in (0, 2**31 + 5)] + [train.reset()[1]["sim_seed"]]
    assert all(TRAIN.start <= s < TRAIN.stop for s in seeds), seeds
    assert not TRAIN.overlaps(TEST)
    assert not np.allclose(train.reset(seed=0)[0]["rgb"], push.reset(seed=0)[0]["rgb"])


def test_missing_vulkan_is_a_clear_error(monkeypatch):
    def no_device(*args, **kwargs):
        raise RuntimeError('Failed to find a supported physical device "cpu"')

    monkeypatch.setattr(ms.gym, "make", no_device)
    with pytest.raises(RuntimeError, match=rf"{NO_VULKAN}.*scripts/install-system-deps\.sh"):
        ms.make_maniskill_sim("PushCube-v1", "rgb")


# -- expert -----------------------------------------------------------------------------------
def test_expert_solves_push_cube_on_a_test_seed(push, run_expert):
    result = run_expert(push, seed=0)
    assert result["success"], f"no success in {len(result['actions'])} steps"
    assert len(result["actions"]) < 100  # it ends at success, well inside the 200-step limit
    assert all(a in push.action_space for a in result["actions"])
    assert TEST.start <= result["sim_seed"] < TEST.stop


def test_tracking_action_is_the_planned_target_minus_the_joint_position(push):
    expert = gea_envs.make_expert(push)
    obs, _ = push.reset(seed=0)
    for _ in range(10):
        obs, *_ = push.step(expert.act(obs))
    qpos = push.unwrapped.sim.agent.robot.get_qpos()[0, :7].cpu().numpy()
    target = expert.targets[10]  # the plan's pd_joint_pos action of step 10
    action = expert.act(obs)
    np.testing.assert_allclose(action[:7], np.clip((target[:7] - qpos) / 0.1, -1, 1), atol=1e-5)
    assert action[7] == target[7]


def test_tracking_expert_recovers_from_a_displaced_arm(push):
    # The base joint turned 0.25 rad off the plan mid-episode (more than two steps' worth): the
    # tracking expert steers back (clipped steps) and still pushes the cube; the open-loop
    # pd_joint_pos expert refuses any episode it did not drive (below).
    expert = gea_envs.make_expert(push)
    obs, _ = push.reset(seed=0)
    robot = push.unwrapped.sim.agent.robot
    for step in range(200):
        if step == 5:
            qpos = robot.get_qpos().clone()
            qpos[0, 0] += 0.25
            robot.set_qpos(qpos)
        obs, _, terminated, truncated, info = push.step(expert.act(obs))
        if terminated or truncated:
            break
    assert info["success"] and expert.clipped_steps >= 2


def test_open_loop_expert_refuses_an_episode_it_did_not_drive(push_abs):
    expert = gea_envs.make_expert(push_abs)
    obs, _ = push_abs.reset(seed=1)
    push_abs.step(np.zeros(8, dtype=np.float32))  # someone else's action: the open-loop plan no longer holds
    with pytest.raises(RuntimeError, match="open-loop plan"):
        expert.act(obs)


def test_only_the_relative_insertion_experts_replan(make_env):
    # pd_joint_pos keeps the open-loop replay of the reset plan; PushCube tracks its reset plan.
    cases = [("PlugCharger", "pd_joint_pos", False), ("PlugCharger", "pd_joint_delta_pos", True),
             ("PegInsertionSide", "pd_joint_delta_pos", True), ("PushCube", "pd_joint_delta_pos", False)]
    for task, mode, replans in cases:
        env = make_or_skip(make_env, f"gea/ManiSkill-{task}-v0", control_mode=mode, render_size=(16, 16))
        assert gea_envs.make_expert(env).replanning is replans


def test_expert_before_reset_is_a_clear_error(make_env):
    env = make_or_skip(make_env, PUSH)
    with pytest.raises(RuntimeError, match="reset the env before asking the expert"):
        gea_envs.make_expert(env).act({})


@pytest.mark.slow
@pytest.mark.parametrize("control_mode", ms.CONTROL_MODES)
@pytest.mark.parametrize("task", list(ms.TASKS))
def test_expert_replay_reproduces_the_plan_on_every_task(make_env, run_expert, task, control_mode):
    env = make_or_skip(make_env, f"gea/ManiSkill-{task}-v0", control_mode=control_mode)
    expert = gea_envs.make_expert(env)
    episodes, successes = 5, 0
    for seed in range(episodes):
        obs, _ = env.reset(seed=seed)
        steps, done = 0, False
        while not done:
            obs, _, terminated, truncated, info = env.step(expert.act(obs))
            steps, done = steps + 1, terminated or truncated
        # The replay on the rendering env ends exactly as the plan did on the state-only copy.
        # Tracking, while no action was clipped, sets the planned drive targets up to float
        # rounding (q + 0.1 * (q* - q) / 0.1): the same outcome, but the step may differ by 1-2
        # (2 of 20 PushCube seeds in scripts/maniskill_tracking_check.py).
        # A re-planning expert (PlugCharger in pd_joint_delta_pos) has no reset plan to compare with.
        planned = expert.plan_success_step
        if control_mode == "pd_joint_pos" or (expert.clipped_steps == 0 and not expert.replanning):
            assert info["success"] == (planned is not None and planned <= 200), f"{task} seed {seed}"
        if control_mode == "pd_joint_pos":
            assert not info["success"] or steps == planned, f"{task} seed {seed}"
        successes += info["success"]
    rate = successes / episodes
    print(f"ManiSkill {task} ({control_mode}): expert success {rate:.2f} over {episodes} test episodes")
    assert rate >= KNOWN_EXPERT_SHORTFALLS.get(task, 0.8), f"{task}: expert success {rate:.2f}"
