"""highway-env on the common interface: meta-action text / vector actions, seeds, success, experts.

Steps cost 10-70 ms (the autopilot expert simulates ahead, ~0.2 s a decision), so the default
tests keep to short episodes; the per-task expert sweeps are marked slow.
"""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest

import gea_envs
from gea_envs import InvalidActionError, MissingDependencyError, TextActionSpace, spec_of

pytest.importorskip("highway_env", reason="needs the highway extra")
from env_checks import strict_check_env

from gea_envs.domains import highway as highway_domain  # noqa: E402
from gea_envs.domains.highway import TASKS  # noqa: E402
from gea_envs.domains.highway_parking import PRE_GOAL, SAMPLE, dubins_csc, inside_walls, plan_parking_path  # noqa: E402

HIGHWAY = "gea/Highway-highway-fast-v0"
ROUNDABOUT = "gea/Highway-roundabout-v0"
BENCH = gea_envs.benchmark_config("highway")
TRAIN, TEST = BENCH.splits["train"], BENCH.splits["test"]
META = ("change lane left", "idle", "change lane right", "faster", "slower")

# Measured expert success on test seeds 0-19 (racetrack: 0-4, 1500-step episodes), see
# docs/domains.md: highway-fast, merge, roundabout 20/20, intersection 17/20 (one crash, two
# misses of the 13 s limit while yielding), racetrack 5/5, parking 20/20. The slow sweep checks these floors.
EXPERT_FLOORS = {"highway-fast": 0.95, "merge": 0.95, "roundabout": 0.95, "intersection": 0.8, "racetrack": 0.8,
                 "parking": 0.9}



def test_tasks_match_benchmarks_yaml():
    assert set(BENCH.tasks) == set(TASKS) == {
        "highway-fast", "merge", "roundabout", "intersection", "racetrack", "parking",
    }


@pytest.mark.parametrize("task", ["highway-fast", "parking"])
def test_check_env_passes_on_a_text_and_a_vector_task(task):
    strict_check_env(f"gea/Highway-{task}-v0")


@pytest.mark.slow
@pytest.mark.parametrize("task", sorted(TASKS))
def test_check_env_passes_on_every_task(task):
    strict_check_env(f"gea/Highway-{task}-v0")


# -- observations -----------------------------------------------------------------------------
def test_observation_is_a_drawn_top_down_view(make_env):
    env = make_env(HIGHWAY)
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space and obs["rgb"].shape == (128, 128, 3)
    # highway-env draws nothing under SDL's dummy driver unless the viewer is re-enabled.
    assert len(np.unique(obs["rgb"].reshape(-1, 3), axis=0)) > 3
    assert "highway" in obs["instruction"]


@pytest.mark.parametrize("size", [64, (96, 160)])
def test_render_size_is_drawn_natively(make_env, size):
    env = make_env(ROUNDABOUT, render_size=size)
    obs, _ = env.reset(seed=0)
    expected = (size, size, 3) if isinstance(size, int) else (*size, 3)
    assert obs["rgb"].shape == expected
    assert env.unwrapped.sim.config["screen_width"] == expected[1]


def test_every_task_has_an_instruction_and_a_success_definition():
    assert all(len(instruction) > 20 and len(success) > 10 for _, instruction, success in TASKS.values())


# -- actions ----------------------------------------------------------------------------------
@pytest.mark.parametrize("task", ["highway-fast", "merge", "roundabout"])
def test_meta_action_vocabulary(make_env, task):
    env = make_env(f"gea/Highway-{task}-v0")
    assert isinstance(env.action_space, TextActionSpace) and env.action_space.actions == META
    assert spec_of(env).action_type == "text"


def test_intersection_has_longitudinal_actions_only(make_env):
    assert make_env("gea/Highway-intersection-v0").action_space.actions == ("slower", "idle", "faster")


@pytest.mark.parametrize("task, dim", [("racetrack", 1), ("parking", 2)])
def test_continuous_tasks_take_vectors(make_env, task, dim):
    env = make_env(f"gea/Highway-{task}-v0")
    spec = spec_of(env)
    assert (spec.action_type, spec.action_dim) == ("continuous", dim)
    assert env.action_space.shape == (dim,)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(dim, dtype=np.float32))
    assert info["invalid_action"] is False
    message = rf"highway takes a float vector of shape \({dim},\), got shape \(3,\)"
    with pytest.raises(InvalidActionError, match=message):
        env.step(np.zeros(3))
    with pytest.raises(InvalidActionError, match="finite"):
        env.step(np.full(dim, np.nan))


def test_invalid_text_action_raises(make_env):
    env = make_env(HIGHWAY)
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match=r"invalid text action 'brake'; valid actions: \['change lane left'"):
        env.step("brake")


def test_invalid_action_in_noop_mode_spends_the_simulators_clock(make_env):
    env = make_env(ROUNDABOUT, invalid_action="noop")  # 11 policy steps
    obs0, _ = env.reset(seed=0)
    results = [env.step("brake") for _ in range(11)]
    assert [r[3] for r in results] == [False] * 10 + [True]
    assert all(r[4]["invalid_action"] for r in results)
    np.testing.assert_array_equal(results[-1][0]["rgb"], obs0["rgb"])


# -- seeding and splits -----------------------------------------------------------------------
def test_same_seed_gives_the_same_scene_and_episode(make_env):
    env_a, env_b = make_env(HIGHWAY), make_env(HIGHWAY)
    obs_a, info_a = env_a.reset(seed=5)
    obs_b, info_b = env_b.reset(seed=5)
    assert info_a["sim_seed"] == info_b["sim_seed"] == TEST.start + 5
    np.testing.assert_array_equal(obs_a["rgb"], obs_b["rgb"])
    assert obs_a["instruction"] == obs_b["instruction"]
    for action in ["faster", "idle", "change lane right", "idle"]:
        step_a, step_b = env_a.step(action), env_b.step(action)
        np.testing.assert_array_equal(step_a[0]["rgb"], step_b[0]["rgb"])
        assert step_a[1] == step_b[1]


def test_different_seeds_give_different_scenes(make_env):
    env = make_env(HIGHWAY)
    frames = [env.reset(seed=s)[0]["rgb"] for s in range(3)]
    assert all(not np.array_equal(frames[i], frames[j]) for i in range(3) for j in range(i + 1, 3))


@pytest.mark.parametrize("split", ["train", "test"])
def test_sim_seeds_stay_in_the_split(make_env, split):
    env = make_env("gea/Highway-parking-v0", split=split)
    bounds = BENCH.splits[split]
    seeds = [env.reset(seed=s)[1]["sim_seed"] for s in (0, 1, 2**31 + 5)] + [env.reset()[1]["sim_seed"]]
    assert all(bounds.start <= s < bounds.stop for s in seeds), seeds
    assert not TRAIN.overlaps(TEST)


# -- success ----------------------------------------------------------------------------------
def test_a_crash_is_no_success(make_env):
    env = make_env(HIGHWAY)
    env.reset(seed=0)
    done = False
    while not done:  # flooring it in one lane rear-ends someone on these seeds
        _, _, terminated, truncated, info = env.step("faster")
        done = terminated or truncated
        assert info["success"] is False or not info["crashed"]
    assert info["success"] == (truncated and not info["crashed"])


def test_standing_still_in_the_roundabout_is_no_success(make_env):
    env = make_env(ROUNDABOUT)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step("slower")
        done = terminated or truncated
    assert truncated and not info["crashed"] and info["distance"] < highway_domain.ROUNDABOUT_MIN_DISTANCE
    assert info["success"] is False


# -- experts ----------------------------------------------------------------------------------
@pytest.mark.parametrize("task, seeds", [("roundabout", (0, 1)), ("merge", (0, 1)), ("intersection", (0,))])
def test_autopilot_solves_test_episodes(make_env, run_expert, task, seeds):
    env = make_env(f"gea/Highway-{task}-v0")
    for seed in seeds:
        result = run_expert(env, seed=seed)
        assert result["success"], (task, seed, result["actions"])
        assert all(a in env.action_space.actions for a in result["actions"])


def test_autopilot_does_not_disturb_the_simulation(make_env):
    # The expert simulates ahead in copies; the real episode must not notice.
    env_a, env_b = make_env(HIGHWAY), make_env(HIGHWAY)
    expert = gea_envs.make_expert(env_a)
    obs_a, _ = env_a.reset(seed=2)
    env_b.reset(seed=2)
    for _ in range(4):
        action = expert.act(obs_a)
        obs_a, *_ = env_a.step(action)
        obs_b, *_ = env_b.step(action)
        np.testing.assert_array_equal(obs_a["rgb"], obs_b["rgb"])


def test_racetrack_expert_keeps_the_car_on_the_track(make_env):
    env = make_env("gea/Highway-racetrack-v0")
    expert = gea_envs.make_expert(env)
    obs, _ = env.reset(seed=0)
    for _ in range(150):
        action = expert.act(obs)
        assert action in env.action_space
        obs, _, terminated, truncated, info = env.step(action)
        assert not terminated and not info["crashed"]


@pytest.mark.parametrize("turns", [(1, 1), (1, -1), (-1, 1), (-1, -1)])
def test_dubins_path_ends_at_the_end_pose(turns):
    start, end = np.array([0.0, 0.0]), np.array([30.0, 10.0])
    path = dubins_csc(start, 2.5, end, np.pi / 2, turns)
    assert path is not None
    points, length = path
    np.testing.assert_allclose(points[-1], end, atol=1e-6)
    # The path arrives heading along the end pose's heading, with its points ~SAMPLE apart.
    last = points[-1] - points[-2]
    assert np.arctan2(last[1], last[0]) == pytest.approx(np.pi / 2, abs=0.05)
    steps = np.linalg.norm(np.diff(np.concatenate([start[None], points]), axis=0), axis=1)
    assert steps.max() <= SAMPLE + 1e-6
    assert steps.sum() == pytest.approx(length, rel=0.01)


def test_inner_dubins_tangent_needs_apart_circles():
    # Turning back on the spot: the start's left circle and the end's right one overlap, no LSR exists.
    assert dubins_csc(np.zeros(2), 0.0, np.array([0.5, 0.0]), np.pi, (1, -1)) is None


def test_parking_plan_keeps_off_the_walls():
    # From (20, -5) facing the right wall, the shortest Dubins path (RSL, 55 m) swings out past the
    # wall; the plan takes the shortest one inside (LSL, 63 m).
    start, goal = np.array([20.0, -5.0]), np.array([22.0, 14.0])
    pre_goal = goal - np.array([0.0, PRE_GOAL])
    shortest, _ = dubins_csc(start, 0.0, pre_goal, np.pi / 2, (-1, 1))
    assert not inside_walls(shortest)
    path = plan_parking_path(start, 0.0, goal, np.pi / 2)
    at_goal = int(np.argmin(np.linalg.norm(path - goal, axis=1)))
    assert np.linalg.norm(path[at_goal] - goal) < SAMPLE
    # Up to the goal (the episode ends there on success; the path runs on only for the lookahead).
    assert inside_walls(path[:at_goal + 1])


def test_parking_expert_parks_test_episodes(make_env, run_expert):
    env = make_env("gea/Highway-parking-v0")
    for seed in (0, 1):
        result = run_expert(env, seed=seed)
        assert result["success"], seed
        assert all(a.shape == (2,) and a in env.action_space for a in result["actions"])
        # highway-env ends a parking episode on success: well before its 500-step limit.
        assert len(result["actions"]) < 150


def test_parking_expert_replans_after_the_car_is_moved(make_env):
    env = make_env("gea/Highway-parking-v0")
    expert = gea_envs.make_expert(env)
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        obs, *_ = env.step(expert.act(obs))
    car = env.unwrapped.sim.vehicle
    car.position = car.position + np.array([0.0, 6.0])  # off the planned path by more than 3 m
    action = expert.act(obs)
    np.testing.assert_array_equal(expert.path[0], car.position)  # the new plan starts where the car is
    obs, _, terminated, truncated, info = env.step(action)
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
    assert info["success"]


def test_gea_collect_records_parking_with_its_expert(tmp_path):
    from gea_agent.data import load_episodes
    from gea_agent.data.collect import main as collect

    out = tmp_path / "parking"
    assert collect(["--benchmark", "highway", "--tasks", "parking", "--episodes", "1", "--render-size", "32",
                    "--out", str(out), "--quiet"]) == 0
    (episode,) = load_episodes(out)
    assert episode.success and episode.task == "parking" and not episode.is_text
    assert episode.actions.shape == (episode.length, 2)


def test_expert_before_reset_is_a_clear_error():
    env = gea_envs.make("gea/Highway-merge-v0", split="test").unwrapped
    try:
        with pytest.raises(RuntimeError, match="reset the env before asking the expert"):
            gea_envs.make_expert(env).act({})
    finally:
        env.close()


@pytest.mark.slow
@pytest.mark.parametrize("task", sorted(EXPERT_FLOORS))
def test_expert_success_on_the_test_split(make_env, run_expert, task):
    env = make_env(f"gea/Highway-{task}-v0")
    episodes = 20 if task != "racetrack" else 5
    rate = sum(run_expert(env, seed=s)["success"] for s in range(episodes)) / episodes
    print(f"Highway {task}: expert success {rate:.2f} over {episodes} test episodes")
    assert rate >= EXPERT_FLOORS[task], f"{task}: expert success {rate:.2f}"


def test_missing_highway_env_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "highway_env", None)
    spec = importlib.util.spec_from_file_location("_highway_probe", highway_domain.__file__)
    module = importlib.util.module_from_spec(spec)
    with pytest.raises(MissingDependencyError, match=r"pip install -e '\.\[highway\]'"):
        spec.loader.exec_module(module)
