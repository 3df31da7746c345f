"""Miniworld home (HomePick / HomePlace / HomeNav): houses and splits, the robot, rewards, experts, headless rendering.

A reset builds a new house (~0.3 s) and a 128x128 frame takes a few ms on a CPU, so the default
run checks a sample of ids and a few expert episodes; every id and the full expert sweeps are
marked slow.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import gea_envs
from gea_envs import EmbodimentSpec, InvalidActionError, spec_of

# Import through the domain: it sets pyglet headless before miniworld loads pyglet.window.
pytest.importorskip("gea_envs.domains.home.world", reason="needs the home extra")

from env_checks import strict_check_env  # noqa: E402

from gea_envs.domains.home.catalog import OBJECTS, RECEPTACLES  # noqa: E402
from gea_envs.domains.home.env import HomeEnv, home_spec  # noqa: E402
from gea_envs.domains.home.expert import SEARCH_TURNS, VisualServoExpert, visible_target  # noqa: E402
from gea_envs.domains.home.house import NavGrid, generate_house  # noqa: E402
from gea_envs.domains.home.langr import langr_spec  # noqa: E402
from gea_envs.domains.home.sim import MAX_FORWARD, MAX_TURN  # noqa: E402

BENCHMARKS = ("home_pick", "home_place", "home_nav")
PICK, PLACE, NAV = "gea/HomePick-red-ball-v0", "gea/HomePlace-table-v0", "gea/HomeNav-sofa-v0"
REPO = Path(__file__).resolve().parent.parent
# Expert success floor on the test split (the issue asks for >= 95%); docs/home.md has the sweep.
EXPERT_FLOOR = 0.95


def signature(seed: int) -> tuple:
    """What a house is: rooms (type, extent, textures), doorways and furniture footprints."""
    layout = generate_house(seed)
    rooms = tuple((r.name, round(r.rect.x1, 3), round(r.rect.z1, 3), r.floor, r.wall) for r in layout.rooms)
    furniture = tuple((n, round(r.rect.x0, 3), round(r.rect.z0, 3)) for n, r in sorted(layout.receptacles.items()))
    doors = tuple((d.a, d.b, round(d.lo, 3)) for d in layout.doorways)
    return rooms, furniture, doors


EXPERTS = {"planner": gea_envs.make_expert, "visual": VisualServoExpert}


def run(env: gym.Env, seed: int, expert: str = "planner") -> dict:
    expert = EXPERTS[expert](env)
    obs, info = env.reset(seed=seed)
    first = obs
    rewards, dists, done = [], [env.unwrapped.distance_to_goal()], False
    while not done:
        obs, reward, terminated, truncated, info = env.step(expert.act(obs))
        rewards.append(float(reward))
        dists.append(info["distance_to_goal"])
        done = terminated or truncated
    return {"first": first, "rewards": rewards, "dists": dists, "info": info, "sim_seed": env.unwrapped.sim_seed}


@pytest.fixture(scope="module")
def pick(make_module_env) -> gym.Env:
    return make_module_env(PICK, render_mode="rgb_array")


@pytest.fixture(scope="module")
def place(make_module_env) -> gym.Env:
    return make_module_env(PLACE)


@pytest.fixture(scope="module")
def nav(make_module_env) -> gym.Env:
    return make_module_env(NAV)


# -- registration -------------------------------------------------------------------------------
def test_the_three_benchmarks_are_registered_with_the_papers_numbers():
    assert len(gea_envs.list_tasks("home_pick")) == 20 == len(OBJECTS)
    assert len(gea_envs.list_tasks("home_place")) == 10 == len(gea_envs.list_tasks("home_nav")) == len(RECEPTACLES)
    paper = {b: gea_envs.benchmark_config(b).paper_score for b in BENCHMARKS}
    assert paper == {"home_pick": 82.5, "home_place": 93.5, "home_nav": 62.5}
    for env_id in (PICK, PLACE, NAV):
        assert gym.spec(env_id).max_episode_steps == 300


def test_unknown_tasks_and_splits_are_errors_that_list_the_valid_ones():
    with pytest.raises(ValueError, match="known: .*'red-ball'"):
        HomeEnv("red-balll", split="test", benchmark="home_pick", render_size=16,
                splits={"train": [0, 10], "test": [10, 20]})
    with pytest.raises(ValueError, match="known splits"):
        gym.make(PICK, split="validation")
    with pytest.raises(ValueError, match="home_nav"):
        HomeEnv("sofa", split="test", benchmark="home_sofa", render_size=16, splits={"test": [0, 1]})


@pytest.mark.parametrize("env_id", [PICK, PLACE, NAV])
def test_check_env_passes(env_id: str):
    strict_check_env(env_id)


@pytest.mark.slow
@pytest.mark.parametrize("env_id", [i for b in BENCHMARKS for i in gea_envs.list_env_ids(b)])
def test_check_env_passes_on_every_id(env_id: str):
    strict_check_env(env_id)


# -- houses and splits -----------------------------------------------------------------------------
def test_train_and_test_houses_come_from_disjoint_seed_ranges():
    train, test = (gea_envs.benchmark_config("home_pick").splits[k] for k in ("train", "test"))
    assert not train.overlaps(test)
    env = HomeEnv("red-ball", split="train", benchmark="home_pick", render_size=32,
                  splits={"train": [train.start, train.stop], "test": [test.start, test.stop]})
    test_env = HomeEnv("red-ball", split="test", benchmark="home_pick", render_size=32,
                       splits={"train": [train.start, train.stop], "test": [test.start, test.stop]})
    try:
        seeds = {"train": [], "test": []}
        for s in range(3):
            for name, e in (("train", env), ("test", test_env)):
                _, info = e.reset(seed=s)
                assert e.layout.seed == info["sim_seed"]  # the episode seed is the house's layout seed
                seeds[name].append(info["sim_seed"])
        assert all(train.start <= s < train.stop for s in seeds["train"])
        assert all(test.start <= s < test.stop for s in seeds["test"])
        houses = {name: {signature(s) for s in ss} for name, ss in seeds.items()}
        assert len(houses["train"]) == len(houses["test"]) == 3 and not houses["train"] & houses["test"]
    finally:
        env.close()
        test_env.close()


def test_houses_are_deterministic_multi_room_and_hold_every_receptacle():
    assert signature(12345) == signature(12345)
    sizes = set()
    for seed in range(12):
        layout = generate_house(seed)
        sizes.add(len(layout.rooms))
        assert 4 <= len(layout.rooms) <= 6 and len(layout.doorways) >= len(layout.rooms) - 1
        assert set(layout.receptacles) == set(RECEPTACLES)
        rooms = {r.name for r in layout.rooms}
        assert {"kitchen", "living room", "bedroom", "office"} <= rooms and len(rooms) == len(layout.rooms)
        for rec in layout.receptacles.values():  # furniture stays inside its own room
            room = layout.rooms[rec.room].rect
            assert room.x0 <= rec.rect.x0 <= rec.rect.x1 <= room.x1
            assert room.z0 <= rec.rect.z0 <= rec.rect.z1 <= room.z1
        NavGrid(layout).check_reachable()
    assert sizes == {4, 5, 6}


def test_geodesic_distance_goes_round_walls():
    layout = generate_house(7)
    grid = NavGrid(layout)
    rec = layout.receptacles["bed"]
    field = grid.distance_field(grid.goal_cost_rect(rec.rect, 0.85, rec.room))
    pos = grid.free_positions()
    values = field[grid.cells[:, 0], grid.cells[:, 1]]
    straight = np.array([rec.rect.distance(x, z) for x, z in pos])
    assert np.isfinite(values).all()  # one connected free space
    assert np.all(values >= straight - 1e-6)  # never shorter than the straight line
    other_rooms = np.array([layout.room_of(x, z) not in (rec.room, None) for x, z in pos])
    assert np.mean(values[other_rooms] - straight[other_rooms]) > 0.5  # through a doorway, not a wall


# -- observation, spec, robot ---------------------------------------------------------------------
def test_observation_is_a_128px_head_camera_frame_and_the_instruction(pick):
    obs, _ = pick.reset(seed=0)
    assert obs in pick.observation_space
    assert obs["rgb"].shape == (128, 128, 3) and obs["rgb"].dtype == np.uint8 and obs["rgb"].std() > 10
    assert "red ball" in obs["instruction"]
    np.testing.assert_array_equal(pick.render(), obs["rgb"])
    frames = [pick.reset(seed=s)[0]["rgb"] for s in (1, 2)]
    assert np.abs(frames[0].astype(int) - frames[1]).mean() > 5  # another house looks different


def test_spec_is_the_3dim_base_velocity_and_grasp_embodiment(nav, pick):
    for env in (nav, pick):
        spec = spec_of(env)
        assert EmbodimentSpec.from_dict(spec.to_dict()) == spec
        assert (spec.action_type, spec.action_dim) == ("continuous", 3)
        assert "Miniworld" in spec.simulator and "Habitat" in spec.simulator and "head camera" in spec.camera
    assert "stop" in spec_of(nav).actions_description and "grasp" in spec_of(pick).actions_description


def test_base_motion_turns_then_drives_and_walls_block_it(nav):
    nav.reset(seed=3)
    sim = nav.unwrapped.sim
    x, z, heading = sim.pose
    nav.step(np.array([0.0, 0.5, 0.0], dtype=np.float32))
    assert math.isclose(sim.pose[2], heading + 0.5 * MAX_TURN, abs_tol=1e-6)
    for _ in range(200):  # drive until something blocks the base
        x, z, _ = sim.pose
        _, _, terminated, _, info = nav.step(np.array([1.0, 0.0, 0.0], dtype=np.float32))
        if math.hypot(sim.pose[0] - x, sim.pose[1] - z) < 1e-9:
            break
        assert math.isclose(math.hypot(sim.pose[0] - x, sim.pose[1] - z), MAX_FORWARD, rel_tol=1e-6)
    assert info["collisions"] >= 1 and not sim.collides(*sim.pose[:2])
    with pytest.raises(InvalidActionError, match=r"shape \(3,\)"):
        nav.step(np.zeros(2))
    with pytest.raises(InvalidActionError, match="finite"):
        nav.step(np.array([np.nan, 0, 0]))


def test_the_collision_raster_agrees_with_the_exact_geometry(nav):
    nav.reset(seed=5)
    sim = nav.unwrapped.sim
    b = nav.unwrapped.layout.bounds
    points = np.random.default_rng(0).uniform([b.x0, b.z0], [b.x1, b.z1], size=(2000, 2))
    fast = [sim.collides(x, z) for x, z in points]
    assert fast == [sim.collides_exact(x, z) for x, z in points] and 0.1 < np.mean(fast) < 0.9


def test_excessive_collisions_end_the_episode_in_failure(nav):
    nav.reset(seed=4)
    for _ in range(300):
        _, _, terminated, _, info = nav.step(np.array([1.0, 0.0, 0.0], dtype=np.float32))
        if terminated:
            break
    assert terminated and not info["success"] and info["failure"] == "collisions" and info["collisions"] == 51


def test_same_seed_same_episode_regardless_of_history(make_env):
    a, b = make_env(PICK), make_env(PICK)
    a.reset(seed=9)
    a.step(np.array([1.0, 1.0, 0.0], dtype=np.float32))
    ra, rb = run(a, 5), run(b, 5)
    np.testing.assert_array_equal(ra["first"]["rgb"], rb["first"]["rgb"])
    assert ra["first"]["instruction"] == rb["first"]["instruction"] and ra["rewards"] == rb["rewards"]


# -- task outcomes ---------------------------------------------------------------------------------
def test_picking_a_wrong_object_fails(pick):
    pick.reset(seed=2)
    env = pick.unwrapped
    sim = env.sim
    wrong = next(o for o in sim.objects if o.index != env.target_index and sim.accessible(o.index))
    ox, oz = sim.object_xz(wrong.index)
    rec = sim.receptacle(wrong.where)
    fx, fz = rec.front
    x, z = rec.rect.nearest(ox, oz)
    sim.set_pose(x + fx * 0.6, z + fz * 0.6, math.atan2(-(oz - (z + fz * 0.6)), ox - (x + fx * 0.6)))
    _, reward, terminated, _, info = pick.step(np.array([0.0, 0.0, 1.0], dtype=np.float32))
    assert terminated and not info["success"] and info["failure"] == "wrong_pick" and reward < 0


def test_releasing_onto_the_floor_fails(place):
    place.reset(seed=1)
    sim = place.unwrapped.sim
    room = place.unwrapped.layout.rooms[0].rect
    sim.set_pose(*room.center, 0.0)
    # The premise, asserted rather than skipped: seed 1's first room faces no furniture from its centre.
    assert sim.receptacle_in_view() is None, "pick a pose that faces no furniture for this test"
    _, _, terminated, _, info = place.step(np.array([0.0, 0.0, -1.0], dtype=np.float32))
    assert terminated and not info["success"] and info["failure"] == "dropped" and info["held"] is None


def test_nav_success_is_judged_on_the_stop_signal(nav):
    nav.reset(seed=0)
    _, _, terminated, _, info = nav.step(np.array([0.0, 0.0, 1.0], dtype=np.float32))  # stop far away
    assert terminated and not info["success"] and info["failure"] == "stopped_away_from_goal"


@pytest.mark.parametrize("env_id", [PICK, PLACE, NAV])
def test_expert_solves_test_episodes_and_the_dense_reward_rises_along_it(make_env, env_id: str):
    env = make_env(env_id)
    for seed in (0, 1):
        result = run(env, seed, "planner")
        assert result["info"]["success"], (env_id, seed, result["info"])
        shaped = np.cumsum(result["rewards"][:-1])  # without the final step's success bonus
        dists = np.array(result["dists"])
        assert dists[-1] <= dists[0] and result["info"]["collisions"] == 0
        if len(shaped) >= 4:  # the distance term dominates the slack: the return keeps rising
            assert shaped[-1] > 0 and np.all(np.diff(dists[:-1]) <= 0.05)
        assert result["rewards"][-1] >= 9.9  # Habitat's success reward (10) on the last step, less the slack


@pytest.mark.parametrize("env_id", [PICK, PLACE, NAV])
def test_visual_servo_expert_solves_test_episodes_without_collisions(make_env, env_id: str):
    env = make_env(env_id)
    for seed in (0, 1, 2):
        result = run(env, seed, "visual")
        assert result["info"]["success"] and result["info"]["collisions"] == 0, (env_id, seed, result["info"])


def test_visual_servo_expert_searches_by_turning_left_while_the_target_is_out_of_view(make_env):
    """Out of view, its action must not depend on where the (unseen) target is: always the same turn."""
    env = make_env(PICK)
    expert = VisualServoExpert(env)
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        if visible_target(env.unwrapped) is None:
            break
    else:
        pytest.fail("no test episode of 40 starts with the object out of view")
    left = np.array([0.0, 1.0, 0.0], dtype=np.float32)
    for turn in range(SEARCH_TURNS):
        if visible_target(env.unwrapped) is not None:
            break
        action = expert.act(obs)
        assert np.array_equal(action, left), (turn, action)
        obs, *_ = env.step(action)
    assert turn > 0  # it did search: the first step's object was out of view


@pytest.mark.slow
@pytest.mark.parametrize("expert", sorted(EXPERTS))
@pytest.mark.parametrize("benchmark", BENCHMARKS)
def test_expert_success_on_the_test_split(benchmark: str, expert: str):
    """The numbers in docs/home.md: 5 test episodes per task, for each expert."""
    wins = total = 0
    for task in gea_envs.list_tasks(benchmark):
        env = gym.make(gea_envs.env_id(benchmark, task), split="test")
        try:
            for seed in range(5):
                wins += run(env, seed, expert)["info"]["success"]
                total += 1
        finally:
            env.close()
    assert wins / total >= EXPERT_FLOOR, f"{benchmark} ({expert}): {wins}/{total}"


# -- headless rendering ----------------------------------------------------------------------------
def test_renders_headless_without_a_display():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    code = ("import gymnasium as gym, gea_envs, pyglet; e = gym.make('gea/HomeNav-bed-v0', split='test', "
            "render_size=48); o, _ = e.reset(seed=0); assert pyglet.options['headless']; "
            "print(o['rgb'].shape, int(o['rgb'].std() > 10))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("(48, 48, 3) 1")


# -- datasets ----------------------------------------------------------------------------------------
def replay(env_id: str, seed: int, render_size: int) -> dict:
    """An independent expert rollout: every frame (the first and the final included) and action."""
    env = gym.make(env_id, split="train", render_size=render_size)
    try:
        expert = gea_envs.make_expert(env)
        obs, info = env.reset(seed=seed)
        frames, actions, rewards, done = [obs["rgb"]], [], [], False
        while not done:
            action = expert.act(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            frames.append(obs["rgb"])
            actions.append(action)
            rewards.append(reward)
            done = terminated or truncated
        return {"frames": np.stack(frames), "rewards": np.float32(rewards),
                "actions": actions if isinstance(actions[0], str) else np.stack(actions),
                "instruction": obs["instruction"], "success": info["success"]}
    finally:
        env.close()


@pytest.mark.parametrize("benchmark,task", [("home_pick", "red-ball"), ("home_place", "table"), ("home_nav", "sofa"),
                                            ("langr", "train")])
def test_gea_collect_episodes_load_back_through_the_sft_loader_identical_to_a_replay(tmp_path, benchmark, task):
    pytest.importorskip("pyarrow", reason="needs the agent extra")
    from gea_agent.data import open_source
    from gea_agent.data.collect import main as collect
    from leaderboard.runner import episode_seed

    out = tmp_path / benchmark
    assert collect(["--out", str(out), "--quiet", "--benchmark", benchmark, "--tasks", task, "--split", "train",
                    "--episodes", "2", "--render-size", "32"]) == 0
    source = open_source(out)
    assert len(source) == 2
    for index in range(2):
        ep = source[index]
        assert ep.seed == episode_seed(0, benchmark, task, ep.episode) and ep.success
        assert ep.spec == (langr_spec(task) if benchmark == "langr" else home_spec(benchmark, task))
        want = replay(gea_envs.env_id(benchmark, task), ep.seed, 32)
        assert ep.instruction == want["instruction"] and want["success"]
        np.testing.assert_array_equal(ep.frames, want["frames"])
        if ep.is_text:
            assert list(ep.actions) == want["actions"]  # LangR: skill texts
        else:
            np.testing.assert_array_equal(ep.actions, want["actions"])
        np.testing.assert_allclose(ep.rewards, want["rewards"], rtol=1e-6)


def test_the_shipped_generalists_tokenizer_carries_the_visual_servo_expert_on_home_pick():
    """gea:generalist learned HomePick from VisualServoExpert's actions through its tokenizer: that expert,
    its actions passed through encode -> decode, still picks the object up."""
    pytest.importorskip("torch", reason="needs the agent extra: pip install -e '.[agent]'")
    from gea_agent.checkpoints import resolve_checkpoint
    from gea_agent.tokenizer import ActionTokenizer
    from gea_agent.tokenizer.evaluate import closed_loop

    tokenizer = ActionTokenizer.load(resolve_checkpoint("gea", "generalist") / "action_tokenizer")
    result = closed_loop(tokenizer, "home_pick", ["red-ball", "blue-key"], episodes=2, split="test",
                         expert="gea_envs.domains.home.expert:VisualServoExpert")
    assert result["raw"]["success_rate"] == 1.0 and result["tokenized"]["success_rate"] == 1.0, result
