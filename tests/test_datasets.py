"""Episode format and recorder (gea-collect), resume after kill -9, external readers (RLDS, LeRobot)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import gea_envs
from gea_agent.data import (
    DatasetFormatError,
    Episode,
    EpisodeDataset,
    LeRobotSource,
    RLDSSource,
    detect_layout,
    load_episodes,
    open_source,
)
from gea_agent.data.collect import main
from gea_api.datasets.native import encode_png, read_manifest
from leaderboard.runner import episode_seed

TESTS = Path(__file__).parent
REPO = TESTS.parent


def collect(out: Path, *args: str) -> int:
    return main(["--out", str(out), "--quiet", *args])


def replay(env_id: str, seed: int, render_size: int) -> dict:
    """An independent expert rollout from ``reset(seed)``: every frame, action and reward."""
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
        return dict(frames=np.stack(frames), actions=actions, rewards=np.float32(rewards),
                    instruction=obs["instruction"], success=info["success"], sim_seed=env.unwrapped.sim_seed,
                    spec=gea_envs.spec_of(env))
    finally:
        env.close()


def key(ep: Episode) -> tuple:
    actions = tuple(ep.actions) if ep.is_text else ep.actions.tobytes()
    return ep.dataset, ep.task, ep.episode, ep.seed, ep.sim_seed, ep.instruction, actions, ep.frames.tobytes()


# -- recorder and native format ----------------------------------------------------------------
def test_babyai_episodes_load_back_identical_to_a_replay_of_the_expert(tmp_path):
    out = tmp_path / "babyai"
    assert collect(out, "--benchmark", "babyai", "--tasks", "GoToRedBall", "OpenDoorColor", "--episodes", "3",
                   "--render-size", "32") == 0
    episodes = load_episodes(out)
    assert [(e.task, e.episode) for e in episodes] == [(t, i) for t in ("GoToRedBall", "OpenDoorColor")
                                                       for i in range(3)]
    for ep in episodes:
        assert ep.seed == episode_seed(0, "babyai", ep.task, ep.episode)
        want = replay(f"gea/BabyAI-{ep.task}-v0", ep.seed, 32)
        assert ep.has_final_obs and ep.frames.shape == (ep.length + 1, 32, 32, 3) and ep.frames.dtype == np.uint8
        np.testing.assert_array_equal(ep.frames, want["frames"])
        assert ep.actions == want["actions"] and ep.is_text
        np.testing.assert_array_equal(ep.rewards, want["rewards"])
        assert (ep.instruction, ep.sim_seed, ep.success, ep.dataset) == (want["instruction"], want["sim_seed"], True,
                                                                        "babyai")
        assert ep.spec == want["spec"]
    manifest = read_manifest(out)
    assert manifest["format"] == "gea-episodes/1" and manifest["generator"].startswith("gea-collect/")
    assert manifest["total_episodes"] == 6 and manifest["render_size"] == [32, 32]
    info = manifest["tasks"]["GoToRedBall"]
    assert (info["episodes"], info["target"], info["complete"]) == (3, 3, True)
    assert [s["seed"] for s in info["seeds"]] == [e.seed for e in episodes[:3]]
    assert gea_envs.EmbodimentSpec.from_dict(info["spec"]) == episodes[0].spec
    assert info["steps"] == sum(e.length for e in episodes[:3])


def test_metaworld_episode_loads_back_identical_to_a_replay(tmp_path):
    out = tmp_path / "mw"
    assert collect(out, "--benchmark", "metaworld", "--tasks", "reach", "--episodes", "1", "--render-size", "32") == 0
    (ep,) = load_episodes(out)
    want = replay("gea/MetaWorld-reach-v0", ep.seed, 32)
    np.testing.assert_array_equal(ep.frames, want["frames"])
    assert ep.actions.dtype == np.float32 and ep.actions.shape == (ep.length, 4)
    np.testing.assert_array_equal(ep.actions, np.stack(want["actions"]))
    np.testing.assert_array_equal(ep.rewards, want["rewards"])
    assert ep.success and ep.spec.action_dim == 4 and ep.frames.shape[0] == ep.length + 1



# Every other domain with a scripted expert: one short task each (continuous and text actions;
# ManiSkill's planner, PlayTable's IK waypoints, the highway autopilot, MiniWoB's DOM expert).
OTHER_EXPERT_DOMAINS = [
    pytest.param("maniskill", "PushCube", "gea/ManiSkill-PushCube-v0", ("mani_skill", "mplib"), id="maniskill"),
    pytest.param("playtable", "open-drawer", "gea/PlayTable-open-drawer-v0", ("pybullet",), id="playtable"),
    pytest.param("highway", "roundabout", "gea/Highway-roundabout-v0", ("highway_env",), id="highway"),
    pytest.param("miniwob", "click-button", "gea/MiniWoB-click-button-v0", ("miniwob", "selenium"), id="miniwob"),
]


@pytest.mark.parametrize("benchmark, task, env_id, modules", OTHER_EXPERT_DOMAINS)
def test_every_expert_domain_loads_back_identical_to_a_replay(tmp_path, benchmark, task, env_id, modules):
    for module in modules:
        pytest.importorskip(module, reason=f"needs the {benchmark} extra")
    out = tmp_path / benchmark
    assert collect(out, "--benchmark", benchmark, "--tasks", task, "--episodes", "1", "--render-size", "32") == 0
    (ep,) = load_episodes(out)
    want = replay(env_id, ep.seed, 32)
    np.testing.assert_array_equal(ep.frames, want["frames"])
    if ep.is_text:
        assert ep.actions == want["actions"]
    else:
        assert ep.actions.dtype == np.float32 and ep.actions.shape == (ep.length, ep.spec.action_dim)
        np.testing.assert_array_equal(ep.actions, np.stack(want["actions"]))
    np.testing.assert_array_equal(ep.rewards, want["rewards"])
    assert ep.success and ep.spec == want["spec"] and ep.dataset == benchmark

def test_shards_are_one_row_per_step_with_the_final_observation_last(tmp_path):
    out = tmp_path / "b"
    assert collect(out, "--benchmark", "babyai", "--tasks", "GoToObj", "--episodes", "2", "--render-size", "16") == 0
    (shard,) = (out / "data" / "GoToObj").glob("attempts-*.parquet")
    table = pq.read_table(shard)
    episodes = load_episodes(out)
    assert table.num_rows == sum(e.length + 1 for e in episodes)
    rows = table.to_pylist()
    last = [r for r in rows if r["is_last"]]
    assert len(last) == 2 and all(r["action_text"] is None and r["reward"] is None and r["is_terminal"] for r in last)
    assert sum(r["is_first"] for r in rows) == 2 and all(r["action"] is None for r in rows)
    footer = json.loads(pq.read_metadata(shard).metadata[b"gea"])
    assert footer["spec"]["task"] == "GoToObj" and len(footer["attempts"]) >= 2


def test_workers_and_chunking_do_not_change_the_dataset(tmp_path):
    args = ["--benchmark", "babyai", "--tasks", "GoToRedBall", "GoToObj", "OpenRedDoor", "--episodes", "4",
            "--render-size", "16"]
    assert collect(tmp_path / "one", *args) == 0
    assert collect(tmp_path / "two", *args, "--workers", "2", "--chunk-size", "3") == 0
    one, two = load_episodes(tmp_path / "one"), load_episodes(tmp_path / "two")
    assert len(one) == 12 and [key(e) for e in one] == [key(e) for e in two]
    assert len(list((tmp_path / "two" / "data" / "GoToObj").glob("*.parquet"))) == 2  # 3 + 1 attempts


def test_rerun_appends_more_episodes_and_tasks_and_equals_a_direct_run(tmp_path):
    base = ["--benchmark", "babyai", "--render-size", "16"]
    assert collect(tmp_path / "grown", *base, "--tasks", "GoToObj", "--episodes", "2") == 0
    first = (tmp_path / "grown" / "manifest.json").read_text()
    assert collect(tmp_path / "grown", *base, "--tasks", "GoToObj", "--episodes", "2") == 0  # nothing to do
    assert json.loads(first)["tasks"] == read_manifest(tmp_path / "grown")["tasks"]
    assert collect(tmp_path / "grown", *base, "--tasks", "GoToObj", "GoToDoor", "--episodes", "5") == 0
    assert collect(tmp_path / "direct", *base, "--tasks", "GoToObj", "GoToDoor", "--episodes", "5") == 0
    grown, direct = load_episodes(tmp_path / "grown"), load_episodes(tmp_path / "direct")
    assert len(grown) == 10 and [key(e) for e in grown] == [key(e) for e in direct]


def test_resume_after_sigkill_keeps_complete_shards_and_yields_the_uninterrupted_dataset(tmp_path):
    args = [sys.executable, "-m", "gea_agent.data.collect", "--benchmark", "babyai", "--tasks", "GoToRedBall",
            "GoToLocalS8N7", "--episodes", "40", "--render-size", "16", "--chunk-size", "4", "--quiet"]
    killed = tmp_path / "killed"
    proc = subprocess.Popen([*args, "--out", str(killed)], cwd=REPO, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(killed.glob("data/*/attempts-*.parquet"))) < 2:
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    shards_before = len(list(killed.glob("data/*/attempts-*.parquet")))
    manifest = read_manifest(killed)
    assert 2 <= shards_before < 20 and not all(t["complete"] for t in manifest["tasks"].values()), "killed part-way"
    # What a writer cut by the kill leaves behind: a temporary file, which readers and the resume ignore.
    (killed / "data" / "GoToRedBall" / ".attempts-000400-000404.parquet.123.tmp").write_bytes(b"PAR1 half")
    partial = load_episodes(killed)
    assert len({(e.task, e.episode) for e in partial}) == len(partial) < 80
    assert subprocess.run([*args, "--out", str(killed)], cwd=REPO, capture_output=True).returncode == 0
    assert collect(tmp_path / "whole", *args[3:-1]) == 0
    resumed, whole = load_episodes(killed), load_episodes(tmp_path / "whole")
    assert len(resumed) == 80 and len({(e.task, e.episode) for e in resumed}) == 80
    assert [key(e) for e in resumed] == [key(e) for e in whole]
    tasks = read_manifest(killed)["tasks"]
    assert all(t["episodes"] == 40 and t["complete"] for t in tasks.values())


class FlakyExpert:
    """The BabyAI bot, except on simulator seeds divisible by 3: there it turns left until the time limit."""

    def __init__(self, env):
        self.env, self.bot = env, gea_envs.make_expert(env)

    def act(self, obs):
        if self.env.unwrapped.sim_seed % 3 == 0:
            return "turn left"
        return self.bot.act(obs)


class RaisingExpert:
    def __init__(self, env):
        pass

    def act(self, obs):
        raise RuntimeError("expert failed on purpose")


def test_failed_expert_episodes_are_skipped_deterministically(tmp_path):
    args = ["--benchmark", "babyai", "--tasks", "GoToObj", "--episodes", "6", "--render-size", "8",
            "--expert", "test_datasets:FlakyExpert"]
    assert collect(tmp_path / "a", *args) == 0
    assert collect(tmp_path / "b", *args, "--chunk-size", "2") == 0
    episodes = load_episodes(tmp_path / "a")
    seeds = [episode_seed(0, "babyai", "GoToObj", i) % 2**30 for i in range(40)]  # the train split's sim seeds
    good = [i for i, s in enumerate(seeds) if s % 3 != 0][:6]
    assert [e.episode for e in episodes] == good
    assert [key(e) for e in episodes] == [key(e) for e in load_episodes(tmp_path / "b")]
    info = read_manifest(tmp_path / "a")["tasks"]["GoToObj"]
    assert info["failed"] == sum(s % 3 == 0 for s in seeds[: info["attempts"]]) and info["attempts"] >= good[-1] + 1


def test_max_attempts_bounds_a_task_whose_expert_never_succeeds(tmp_path, capsys):
    code = main(["--out", str(tmp_path / "r"), "--benchmark", "babyai", "--tasks", "GoToObj", "--episodes", "3",
                 "--render-size", "8", "--expert", "test_datasets:RaisingExpert", "--max-attempts", "5"])
    assert code == 1 and "only 0/3 successful episodes in 5 attempts" in capsys.readouterr().err
    info = read_manifest(tmp_path / "r")["tasks"]["GoToObj"]
    assert (info["episodes"], info["attempts"], info["failed"], info["complete"]) == (0, 5, 5, False)
    footer = json.loads(pq.read_metadata(next((tmp_path / "r").rglob("*.parquet"))).metadata[b"gea"])
    assert "expert failed on purpose" in footer["attempts"][0]["error"]


def test_an_attempt_whose_worker_dies_is_retried_then_recorded_as_failed(tmp_path, monkeypatch):
    from fixture_envs import FIXTURE_YAML

    path = tmp_path / "fixture.yaml"
    path.write_text(FIXTURE_YAML)
    (tmp_path / "markers").mkdir()
    monkeypatch.setenv("FIXTURE_MARKER_DIR", str(tmp_path / "markers"))
    code = collect(tmp_path / "f", "--benchmarks-file", str(path), "--benchmark", "fixture", "--tasks", "fine",
                   "crash-once", "crash", "--episodes", "1", "--workers", "2", "--max-attempts", "1")
    tasks = read_manifest(tmp_path / "f")["tasks"]
    assert code == 1  # "crash" never gets its episode
    assert tasks["fine"]["episodes"] == 1 and tasks["crash-once"]["episodes"] == 1
    assert (tasks["crash"]["episodes"], tasks["crash"]["attempts"], tasks["crash"]["failed"]) == (0, 1, 1)
    footer = json.loads(pq.read_metadata(next((tmp_path / "f" / "data" / "crash").glob("*.parquet"))).metadata[b"gea"])
    assert "worker process died, exit code 3" in footer["attempts"][0]["error"]
    assert [e.task for e in load_episodes(tmp_path / "f")] == ["crash-once", "fine"]


def test_bad_arguments_and_a_different_dataset_in_out_are_refused(tmp_path, capsys):
    assert collect(tmp_path / "x", "--benchmark", "nope", "--episodes", "1") == 2
    assert collect(tmp_path / "x", "--benchmark", "babyai", "--tasks", "GoToRedBal", "--episodes", "1") == 2
    assert "Did you mean" in capsys.readouterr().err
    assert collect(tmp_path / "y", "--benchmark", "babyai", "--tasks", "GoToObj", "--episodes", "1",
                   "--render-size", "8") == 0
    assert collect(tmp_path / "y", "--benchmark", "babyai", "--tasks", "GoToObj", "--episodes", "1",
                   "--render-size", "16") == 2
    assert "render_size: [8, 8] there, [16, 16] asked" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="^2$"):  # argparse's usage error
        collect(tmp_path / "z", "--benchmark", "babyai", "--episodes", "0")
    assert "--episodes must be >= 1" in capsys.readouterr().err


@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_resume_whose_env_records_another_action_space_is_refused(tmp_path, capsys, workers):
    # The bug it catches: a ManiSkill collection in pd_joint_delta_pos resumed into a pd_joint_pos
    # directory (the control mode is the env's default, not a gea-collect argument).
    from fixture_envs import FIXTURE_YAML

    first, other = tmp_path / "fixture.yaml", tmp_path / "other.yaml"
    first.write_text(FIXTURE_YAML)
    other.write_text(FIXTURE_YAML.replace("fixture_envs:FixtureEnv", "fixture_envs:OtherControlFixtureEnv"))
    out = tmp_path / "d"
    args = ["--benchmark", "fixture", "--tasks", "fine", "--workers", workers]
    assert collect(out, "--benchmarks-file", str(first), *args, "--episodes", "2") == 0
    shards = sorted(out.glob("data/fine/*.parquet"))
    capsys.readouterr()
    assert collect(out, "--benchmarks-file", str(other), *args, "--episodes", "4") == 2
    assert "fine episodes in another action space (control: 'discrete' there, 'discrete, mirrored' now)" \
        in capsys.readouterr().err
    assert sorted(out.glob("data/fine/*.parquet")) == shards and read_manifest(out)["tasks"]["fine"]["episodes"] == 2
    assert collect(out, "--benchmarks-file", str(first), *args, "--episodes", "4") == 0  # the same space resumes
    assert read_manifest(out)["tasks"]["fine"]["episodes"] == 4


def test_python_dash_m_runs_the_collector(tmp_path):
    result = subprocess.run([sys.executable, "-m", "gea_agent.data.collect", "--help"], cwd=REPO, capture_output=True,
                            text=True)
    assert result.returncode == 0 and "--episodes" in result.stdout


def test_span_reads_decode_only_the_requested_steps(tmp_path):
    out = tmp_path / "b"
    assert collect(out, "--benchmark", "babyai", "--tasks", "GoToLocalS8N7", "--episodes", "3", "--render-size",
                   "8") == 0
    source = open_source(out)
    for index in range(len(source)):
        full = source.read(index)
        ref = source.refs[index]
        assert ref.length == full.length and ref.has_final_obs
        span = source.read(index, 1, min(3, full.length))
        assert span.actions == full.actions[1:3] and not span.has_final_obs or span.length == 0
        np.testing.assert_array_equal(span.frames, full.frames[1: 1 + span.length])
        assert source.read_actions(index) == full.actions
    with pytest.raises(IndexError, match=r"span \[0, 10000\) outside an episode of \d+ steps"):
        source.read(0, 0, 10_000)


def test_episode_schema_is_validated():
    spec = gea_envs.EmbodimentSpec("b", "t", "d", "e", "continuous", "c", "a", "x", "s", "cam", action_dim=2)
    frames = np.zeros((3, 4, 4, 3), np.uint8)
    Episode(frames, np.zeros((2, 2), np.float32), np.zeros(2, np.float32), "i", spec, "b", "t", 0)
    with pytest.raises(ValueError, match="frames"):
        Episode(frames, np.zeros((1, 2), np.float32), np.zeros(1, np.float32), "i", spec, "b", "t", 0)
    with pytest.raises(ValueError, match="float32"):
        Episode(frames, np.zeros((2, 2)), np.zeros(2, np.float32), "i", spec, "b", "t", 0)


# -- external layouts ----------------------------------------------------------------------------
def frames_for(episode: int, length: int, size: int = 6) -> np.ndarray:
    rng = np.random.default_rng(episode)
    return rng.integers(0, 256, size=(length, size, size, 3), dtype=np.uint8)


def test_rlds_npz_exports_with_several_episodes_per_file_and_action_dicts(tmp_path):
    root = tmp_path / "openx_like"
    root.mkdir()
    lengths = [4, 3]
    frames = np.concatenate([frames_for(i, n) for i, n in enumerate(lengths)])
    is_first = np.array([1, 0, 0, 0, 1, 0, 0], bool)
    np.savez(root / "part-0.npz", **{
        "steps/observation/image": frames,
        "steps/action": np.arange(14, dtype=np.float64).reshape(7, 2),
        "steps/language_instruction": np.array([b"pick the can"] * 4 + [b"open the drawer"] * 3),
        "steps/reward": np.array([0, 0, 0, 1, 0, 0, 1], np.float32),
        "steps/is_first": is_first, "steps/is_last": np.array([0, 0, 0, 1, 0, 0, 1], bool),
    })
    np.savez(root / "part-1.npz", **{
        "steps/observation/image": frames_for(7, 2),
        "steps/action/world_vector": np.ones((2, 3), np.float32),
        "steps/action/gripper_closedness_action": np.full((2, 1), 0.5, np.float32),
        "steps/observation/natural_language_instruction": np.array(["place it"] * 2),
    })
    assert detect_layout(root) == "rlds"
    episodes = load_episodes(root, action_keys=None)
    assert [e.length for e in episodes[:2]] == [4, 3]
    first, second = episodes[0], episodes[1]
    np.testing.assert_array_equal(first.frames, frames[:4])
    np.testing.assert_array_equal(second.actions, np.arange(8, 14, dtype=np.float32).reshape(3, 2))
    assert (first.instruction, second.instruction) == ("pick the can", "open the drawer")
    np.testing.assert_array_equal(first.rewards, [0, 0, 0, 1])
    assert first.dataset == "openx_like" and not first.has_final_obs and first.spec.action_dim == 2
    # Action dict keys are concatenated in sorted order unless action_keys says otherwise.
    dict_source = RLDSSource(root / "part-1.npz", action_keys=["world_vector", "gripper_closedness_action"])
    ep = dict_source.read(0)
    np.testing.assert_array_equal(ep.actions, [[1, 1, 1, 0.5]] * 2)
    assert ep.instruction == "place it"
    sorted_keys = RLDSSource(root / "part-1.npz").read(0).actions
    np.testing.assert_array_equal(sorted_keys, [[0.5, 1, 1, 1]] * 2)
    # RLDS proper: the last step holds the final observation and no action.
    final = RLDSSource(root / "part-0.npz", final_obs_in_last_step=True).read(0)
    assert final.length == 3 and final.has_final_obs
    np.testing.assert_array_equal(final.frames, frames[:4])


def test_rlds_parquet_exports_with_encoded_images(tmp_path):
    frames = frames_for(3, 5)
    path = tmp_path / "steps.parquet"
    pq.write_table(pa.table({
        "steps/observation/image": [{"bytes": encode_png(f), "path": None} for f in frames],
        "steps/action": [[float(t), -float(t)] for t in range(5)],
        "steps/language_instruction": ["stack the blocks"] * 5,
        "steps/is_first": [True, False, False, True, False],
        "steps/is_last": [False, False, True, False, True],
    }), path)
    source = open_source(path, name="tabletop")
    assert [r.length for r in source.refs] == [3, 2] and source.name == "tabletop"
    second = source.read(1)
    np.testing.assert_array_equal(second.frames, frames[3:])
    np.testing.assert_array_equal(second.actions, [[3, -3], [4, -4]])
    assert second.instruction == "stack the blocks"
    np.testing.assert_array_equal(source.read(0, 1, 2).frames, frames[1:2])


def write_lerobot(root: Path, lengths: list[int], video: bool = False, version: str = "v2.1") -> list[np.ndarray]:
    (root / "meta").mkdir(parents=True)
    image = {"dtype": "video" if video else "image", "shape": [6, 6, 3], "names": ["height", "width", "channel"]}
    info = {
        "codebase_version": version, "robot_type": "so100", "fps": 10, "total_episodes": len(lengths),
        "chunks_size": 1000,
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
        "features": {
            "observation.images.top": image, "observation.images.wrist": image,
            "observation.state": {"dtype": "float32", "shape": [3]},
            "action": {"dtype": "float32", "shape": [3]},
            "next.reward": {"dtype": "float32", "shape": [1]},
            "episode_index": {"dtype": "int64", "shape": [1]}, "frame_index": {"dtype": "int64", "shape": [1]},
            "timestamp": {"dtype": "float32", "shape": [1]}, "task_index": {"dtype": "int64", "shape": [1]},
            "index": {"dtype": "int64", "shape": [1]},
        },
    }
    (root / "meta" / "info.json").write_text(json.dumps(info))
    tasks = ["push the T into place", "pick the cube"]
    (root / "meta" / "tasks.jsonl").write_text("".join(json.dumps({"task_index": i, "task": t}) + "\n"
                                                       for i, t in enumerate(tasks)))
    (root / "meta" / "episodes.jsonl").write_text("".join(
        json.dumps({"episode_index": i, "tasks": [tasks[i % 2]], "length": n}) + "\n" for i, n in enumerate(lengths)))
    all_frames, index = [], 0
    for episode, length in enumerate(lengths):
        frames = frames_for(10 + episode, length)
        all_frames.append(frames)
        columns = {
            "observation.state": [[float(episode), float(t), 0.0] for t in range(length)],
            "action": [[float(t), float(episode), 1.0] for t in range(length)],
            "next.reward": [float(t == length - 1) for t in range(length)],
            "episode_index": [episode] * length, "frame_index": list(range(length)),
            "timestamp": [t / 10 for t in range(length)], "task_index": [episode % 2] * length,
            "index": list(range(index, index + length)),
        }
        index += length
        if video:
            import imageio.v2 as imageio

            for cam in ("observation.images.top", "observation.images.wrist"):
                path = root / "videos" / "chunk-000" / cam / f"episode_{episode:06d}.mp4"
                path.parent.mkdir(parents=True, exist_ok=True)
                big = np.repeat(np.repeat(frames, 8, axis=1), 8, axis=2)  # 48x48, lossless codec
                imageio.mimwrite(path, big, fps=10, codec="libx264rgb", macro_block_size=1,
                                 ffmpeg_params=["-crf", "0", "-preset", "ultrafast"])
        else:
            columns["observation.images.top"] = [{"bytes": encode_png(f), "path": None} for f in frames]
            columns["observation.images.wrist"] = [{"bytes": encode_png(255 - f), "path": None} for f in frames]
        path = root / "data" / "chunk-000" / f"episode_{episode:06d}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table(columns), path)
    return all_frames


def test_lerobot_v2_with_images_in_parquet(tmp_path):
    root = tmp_path / "so100_push"
    frames = write_lerobot(root, [4, 3])
    assert detect_layout(root) == "lerobot"
    episodes = load_episodes(root)
    assert [e.length for e in episodes] == [4, 3]
    second = episodes[1]
    np.testing.assert_array_equal(second.frames, frames[1])  # the first image key in sorted order: top
    np.testing.assert_array_equal(second.actions, [[t, 1, 1] for t in range(3)])
    np.testing.assert_array_equal(second.states[:, 1], [0, 1, 2])
    np.testing.assert_array_equal(second.rewards, [0, 0, 1])
    assert second.instruction == "pick the cube" and episodes[0].instruction == "push the T into place"
    assert second.spec.embodiment == "so100" and second.spec.action_dim == 3 and not second.has_final_obs
    wrist = LeRobotSource(root, image_key="observation.images.wrist").read(0)
    np.testing.assert_array_equal(wrist.frames, 255 - frames[0])
    np.testing.assert_array_equal(open_source(root).read(0, 2, 4).frames, frames[0][2:4])
    with pytest.raises(DatasetFormatError, match="no image feature"):
        LeRobotSource(root, image_key="observation.images.side")


def test_lerobot_v2_with_videos(tmp_path):
    pytest.importorskip("imageio_ffmpeg", reason="the leaderboard extra: pip install -e '.[leaderboard]'")
    root = tmp_path / "video_ds"
    frames = write_lerobot(root, [5], video=True)
    ep = load_episodes(root)[0]
    assert ep.frames.shape == (5, 48, 48, 3)
    np.testing.assert_array_equal(ep.frames[:, ::8, ::8], frames[0])


def test_unsupported_layouts_say_what_is_read(tmp_path):
    write_lerobot(tmp_path / "v3", [2], version="v3.0")
    with pytest.raises(DatasetFormatError, match="v2.x"):
        open_source(tmp_path / "v3")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetFormatError, match="not a GEA dataset"):
        open_source(tmp_path / "empty")
    with pytest.raises(FileNotFoundError, match="missing: no such dataset"):
        open_source(tmp_path / "missing")


def test_episode_dataset_concatenates_layouts(tmp_path):
    write_lerobot(tmp_path / "lr", [2, 2])
    out = tmp_path / "b"
    assert collect(out, "--benchmark", "babyai", "--tasks", "GoToObj", "--episodes", "2", "--render-size", "8") == 0
    dataset = EpisodeDataset([out, tmp_path / "lr"])
    assert len(dataset) == 4 and [r.dataset for r in dataset.refs] == ["babyai", "babyai", "lr", "lr"]
    assert dataset[3].dataset == "lr" and dataset[0].is_text
    with pytest.raises(IndexError, match="episode 4 of 4"):
        dataset[4]


def test_dmc_episodes_labelled_by_the_committed_sac_expert_load_back_identical(tmp_path):
    """dm-control has no scripted expert: gea-collect --expert sb3:DIR records the SAC's pixel episodes."""
    pytest.importorskip("dm_control", reason="needs the dmc extra")
    pytest.importorskip("stable_baselines3", reason="needs the baselines extra")
    from leaderboard.agents import make_agent

    checkpoint = "dmc-cartpole-swingup-sac-state"  # shipped in gea_agent/checkpoints, resolved by name
    out = tmp_path / "dmc"
    assert collect(out, "--benchmark", "dmc", "--tasks", "cartpole-swingup", "--episodes", "1", "--render-size", "16",
                   "--expert", f"sb3:{checkpoint}") == 0
    (ep,) = load_episodes(out)
    assert ep.success and ep.length == 1000 and ep.actions.shape == (1000, 1)
    env = gym.make("gea/DMC-cartpole-swingup-v0", split="train", render_size=16)
    agent = make_agent(f"sb3:{checkpoint}")
    obs, _ = env.reset(seed=ep.seed)
    agent.reset(0, gea_envs.spec_of(env), env, ep.seed)
    frames, actions = [obs["rgb"]], []
    for _ in range(ep.length):
        actions.append(agent.act([obs], [0])[0])
        obs, *_ = env.step(actions[-1])
        frames.append(obs["rgb"])
    env.close()
    np.testing.assert_array_equal(ep.frames, np.stack(frames))
    np.testing.assert_array_equal(ep.actions, np.stack(actions))
    assert read_manifest(out)["expert"] == f"sb3:{checkpoint}"


def assert_replays_with_expert_labels(out: Path, prob: float, executed_for) -> None:
    """Replay every recorded episode with the documented generator (default_rng([episode seed, 0xDA27])): each
    label is the expert's, the frames follow ``executed_for(expert_action, spec, rng)`` at the steps drawn
    below ``prob``, and the footer lists the steps whose executed action was not the label."""
    footers = [json.loads(pq.read_metadata(p).metadata[b"gea"]) for p in sorted(out.glob("data/*/*.parquet"))]
    entries = {e["episode"]: e for f in footers for e in f["episodes"]}
    episodes = load_episodes(out)
    assert len(episodes) == 3 and sum(len(e.get("perturbed_steps", [])) for e in entries.values()) > 0
    env = gym.make("gea/BabyAI-GoToRedBall-v0", split="train", render_size=16)
    try:
        spec = gea_envs.spec_of(env)
        for ep in episodes:
            expert, rng = gea_envs.make_expert(env), np.random.default_rng([ep.seed, 0xDA27])
            obs, _ = env.reset(seed=ep.seed)
            perturbed = []
            for step, recorded in enumerate(ep.actions):
                np.testing.assert_array_equal(obs["rgb"], ep.frames[step])
                action = expert.act(obs)
                assert action == recorded  # the label is the expert's, also where another action ran
                if rng.random() < prob:
                    executed = executed_for(action, spec, rng)
                    if executed != action:
                        perturbed.append(step)
                    action = executed
                obs, *_ = env.step(action)
            np.testing.assert_array_equal(obs["rgb"], ep.frames[-1])
            assert perturbed == entries[ep.episode].get("perturbed_steps", [])
    finally:
        env.close()


class TurnsLeft:
    """A learner for the DAgger test: always turns left (``--learner tests_module:TurnsLeft``)."""

    def __init__(self, env):
        self.calls = 0

    def act(self, obs):
        self.calls += 1
        return "turn left"


def test_learner_drives_the_perturbed_steps_and_the_expert_labels_every_state(tmp_path, capsys):
    # DAgger's mixture policy: with probability p a step executes the learner's action, the data records
    # the expert's. Replayed with the documented generator (default_rng([episode seed, 0xDA27])): a
    # recorder that stored the learner's action, ignored it, or drew another sequence fails this.
    out = tmp_path / "dagger"
    learner = f"{__name__}:TurnsLeft"
    args = ["--benchmark", "babyai", "--tasks", "GoToRedBall", "--episodes", "3", "--render-size", "16"]
    assert collect(out, *args, "--learner", learner, "--learner-prob", "0.5") == 0
    assert_replays_with_expert_labels(out, 0.5, lambda action, spec, rng: "turn left")
    manifest = read_manifest(out)
    assert (manifest["learner"], manifest["random_action_prob"]) == (learner, 0.5)
    capsys.readouterr()
    assert collect(out, *args, "--learner", learner, "--learner-prob", "0.25") == 2  # another mixture, another dataset
    assert "random_action_prob: 0.5 there, 0.25 asked" in capsys.readouterr().err
    assert collect(out, *args) == 2  # the clean expert's data is another dataset too
    assert "learner: " in capsys.readouterr().err
    for bad, why in ((["--learner-prob", "0"], "--learner-prob must be in (0, 1]"),
                     (["--random-action-prob", "0.2"], "--learner replaces the random actions")):
        with pytest.raises(SystemExit, match="^2$"):
            collect(tmp_path / "bad", *args, "--learner", learner, *bad)
        assert why in capsys.readouterr().err


def test_random_action_prob_records_the_expert_label_in_the_states_the_perturbations_reach(tmp_path, capsys):
    # DART-style noise injection: the env executes a random other action with probability p, the data
    # records what the expert does in each state reached. The replay below re-draws the perturbations
    # with the documented generator (numpy default_rng([episode seed, 0xDA27])): a recorder that stored
    # the executed action, perturbed nothing, or drew another sequence fails it.
    out = tmp_path / "noisy"
    args = ["--benchmark", "babyai", "--tasks", "GoToRedBall", "--episodes", "3", "--render-size", "16"]
    assert collect(out, *args, "--random-action-prob", "0.3") == 0

    def another_action(action, spec, rng):
        others = [a for a in spec.text_actions if a != action]
        return others[int(rng.integers(len(others)))]

    assert_replays_with_expert_labels(out, 0.3, another_action)
    assert read_manifest(out)["random_action_prob"] == 0.3
    capsys.readouterr()
    assert collect(out, *args, "--random-action-prob", "0.1") == 2  # another noise level is another dataset
    assert "random_action_prob: 0.3 there, 0.1 asked" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="^2$"):
        collect(tmp_path / "k", *args, "--random-action-prob", "0.3", "--keep-failures")
    assert "cannot be combined with --random-action-prob" in capsys.readouterr().err
    from gea_agent.rl.iql import OfflineData

    with pytest.raises(ValueError, match="collected with --random-action-prob"):
        OfflineData([str(out)])
