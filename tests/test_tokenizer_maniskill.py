"""scripts/maniskill_tracking_check.py: the state-only action files are gea-collect's ManiSkill actions, bit for bit.

The tokenizer's ManiSkill data (docs/tokenizer.md, "ManiSkill in pd_joint_delta_pos") is collected
without rendering; this checks that a saved episode equals the rendering env's expert episode of the
same attempt (PushCube, ~62 steps; the first ManiSkill env of a process takes ~10 s).
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mani_skill", reason="needs the maniskill extra")
pytest.importorskip("mplib", reason="needs the maniskill extra")

from vulkan import skip_without_vulkan  # noqa: E402

from gea_agent.tokenizer.train import load_actions, read_action_file  # noqa: E402
from gea_api.seeding import episode_seed  # noqa: E402

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "maniskill_tracking_check.py"


def load_check():
    spec = importlib.util.spec_from_file_location("maniskill_tracking_check", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_saved_actions_equal_the_rendering_envs_expert_episode(tmp_path, make_env, run_expert):
    check = load_check()
    out, report = tmp_path / "push.npz", tmp_path / "push.json"
    with skip_without_vulkan():
        code = check.main(["PushCube", "1", "--split", "train", "--seeds", "closed-loop", "--save-actions", str(out),
                           "--noise", "0.01", "--json", str(report)])
    assert code == 0
    [(dataset, task, episode, saved)] = read_action_file(out)
    assert (dataset, task, episode) == ("maniskill", "PushCube", 0)

    env = make_env("gea/ManiSkill-PushCube-v0", split="train", render_size=(32, 32))
    episode = run_expert(env, episode_seed(0, "maniskill", "PushCube", 0))  # gea-collect's attempt 0, run seed 0
    assert episode["success"]
    np.testing.assert_array_equal(np.asarray(episode["actions"], np.float32), saved)

    results = json.loads(report.read_text())["episodes"][0]
    assert results["tracked"]["success"] == len(saved) and results["tracked"]["mean_abs_change"] == 0.0
    noisy = results["noisy"]  # noise std 0.01 on the 7 arm entries: mean |change| ~0.008
    assert len(noisy["errors"]) == (noisy["success"] or 200) and 0.004 < noisy["mean_abs_change"] < 0.012
    assert load_actions([out], 0.0)["maniskill"].train.shape == saved.shape


@pytest.mark.slow
def test_saved_plug_charger_actions_equal_the_rendering_envs_replanning_expert(tmp_path, make_env, run_expert):
    # The re-planning expert reads the live sim's poses: the same on the state-only and the rendering env.
    check = load_check()
    out = tmp_path / "plug.npz"
    with skip_without_vulkan():
        code = check.main(["PlugCharger", "1", "--split", "train", "--seeds", "closed-loop",
                           "--save-actions", str(out)])
    assert code == 0
    [(_, task, _, saved)] = read_action_file(out)
    env = make_env("gea/ManiSkill-PlugCharger-v0", split="train", render_size=(32, 32))
    episode = run_expert(env, episode_seed(0, "maniskill", "PlugCharger", 0))
    assert task == "PlugCharger" and episode["success"]
    np.testing.assert_array_equal(np.asarray(episode["actions"], np.float32), saved)
