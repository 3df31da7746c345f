"""gea-rl on the paper's RL domains of the Miniworld home: HomePick (continuous) and LangR (text skills).

The starting checkpoint is built here the supported way (docs/rl.md, "Home"): expert episodes
with gea-collect, an action tokenizer on HomePick's actions, a few gea-sft steps. One run steps
both envs in one batch, with the joint SFT term on the same data, is interrupted mid-episode and
resumes (by replay: a Miniworld env cannot be pickled) to bit-identical weights.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("peft", reason="needs the agent extra: pip install -e '.[agent]'")
# Through the domain: it sets pyglet headless before miniworld loads pyglet.window.
pytest.importorskip("gea_envs.domains.home.world", reason="needs the home extra: pip install -e '.[home]'")

from gea_agent.data.collect import main as collect  # noqa: E402
from gea_agent.mllm import GEAModel  # noqa: E402
from gea_agent.mllm.sft import SFTConfig  # noqa: E402
from gea_agent.mllm.sft import train as sft_train  # noqa: E402
from gea_agent.rl.train import RLConfig, train  # noqa: E402
from gea_agent.tokenizer import get_config  # noqa: E402
from gea_agent.tokenizer.train import load_actions  # noqa: E402
from gea_agent.tokenizer.train import train as train_tokenizer  # noqa: E402

torch.set_num_threads(1)
ENVS = ["gea/HomePick-red-ball-v0", "gea/LangR-train-v0"]


@pytest.fixture(scope="module")
def home(tmp_path_factory) -> tuple[Path, list[str]]:
    """A `test`-backbone GEA checkpoint that can act in HomePick and LangR, and its SFT data."""
    root = tmp_path_factory.mktemp("rl-home")
    common = ["--render-size", "32", "--split", "train", "--quiet"]
    assert collect(["--benchmark", "home_pick", "--tasks", "red-ball", "--episodes", "2", *common,
                    "--out", str(root / "pick")]) == 0
    assert collect(["--benchmark", "langr", "--tasks", "train", "--episodes", "1", *common,
                    "--out", str(root / "langr")]) == 0
    tokenizer, _ = train_tokenizer(load_actions([root / "pick"], val_fraction=0.0, log=lambda *a: None),
                                   get_config("tiny").with_(updates=20), log_every=1000, log=lambda *a: None)
    assert "home_pick" in tokenizer.stats
    tokenizer.save(root / "tok")
    data = [str(root / "pick"), str(root / "langr")]
    init = sft_train(SFTConfig(data=data, out=str(root / "sft"), action_tokenizer=str(root / "tok"), backbone="test",
                               steps=2, batch_size=2, save_every=2, log_every=2, val_every=100, text_vocab=400),
                     log=lambda *a: None)
    return Path(init), data


def home_config(init: Path, out: Path, data: list[str], **changes) -> RLConfig:
    settings = dict(init=str(init), out=str(out), env_ids=ENVS, envs_per_task=1, render_size=32, updates=2,
                    rollout=4, minibatches=2, lora_r=4, lora_alpha=8, value_hidden=16, sft_data=data, seed=0)
    settings.update(changes)
    return RLConfig(**settings)


def same_records(a: list[dict], b: list[dict]) -> bool:
    """Two runs' env records (seed + actions since reset; actions are arrays or text) are equal."""
    def same(x: dict, y: dict) -> bool:
        return x["seed"] == y["seed"] and len(x["actions"]) == len(y["actions"]) and all(
            np.array_equal(p, q) for p, q in zip(x["actions"], y["actions"], strict=True))

    return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))


def test_home_pick_and_langr_train_and_resume_mid_episode_bit_identically(home, tmp_path):
    init, data = home
    full = train(home_config(init, tmp_path / "full", data), log=lambda *a: None)

    class Interrupt(Exception):
        pass

    def cut_at_update_2(line: str) -> None:
        if line.startswith("update=2"):
            raise Interrupt  # after update 2's optimisation, before its checkpoint: update 1's is the latest

    with pytest.raises(Interrupt):
        train(home_config(init, tmp_path / "cut", data), log=cut_at_update_2)
    saved = torch.load(tmp_path / "cut" / "train_state" / "state.pt", weights_only=False)
    assert saved["update"] == 1
    # Both envs are mid-episode (HomePick runs 300 steps, LangR 32; a rollout is 4): the resume must replay.
    assert all(len(record["actions"]) > 0 for record in saved["envs"]), saved["envs"]
    assert isinstance(saved["envs"][0]["actions"][0], type(saved["observations"][0]["rgb"]))  # [forward, turn, grasp]
    assert isinstance(saved["envs"][1]["actions"][0], str)  # a LangR skill
    messages: list[str] = []
    resumed = train(home_config(init, tmp_path / "cut", data), log=messages.append)
    assert any("resuming" in m and "after update 1" in m for m in messages)
    a = torch.load(tmp_path / "full" / "train_state" / "state.pt", weights_only=False)
    b = torch.load(tmp_path / "cut" / "train_state" / "state.pt", weights_only=False)
    assert a["actor"].keys() == b["actor"].keys() and all(torch.equal(a["actor"][k], b["actor"][k]) for k in a["actor"])
    assert same_records(a["envs"], b["envs"])  # the resumed run's envs went on exactly as the uninterrupted ones
    for x, y in zip(GEAModel.load(full).backbone.state_dict().values(),
                    GEAModel.load(resumed).backbone.state_dict().values(), strict=True):
        assert torch.equal(x, y)

    def rows(run: str) -> list[dict[str, str]]:
        timing = {"steps_per_s", "rollout_steps_per_s"}
        with (tmp_path / run / "log.csv").open() as f:
            return [{k: v for k, v in r.items() if k not in timing} for r in csv.DictReader(f)]

    assert rows("full") == rows("cut") and len(rows("full")) == 2
    last = rows("full")[-1]
    for key in ("sft_loss", "popart_std/HomePick-red-ball", "popart_std/LangR-train", "entropy"):
        assert float(last[key]) == float(last[key]), key  # logged, not nan


def test_a_checkpoint_without_home_action_statistics_is_refused_before_the_first_step(tmp_path):
    config = RLConfig(init="tiny", out=str(tmp_path / "run"), env_ids=["gea/HomePick-red-ball-v0"], envs_per_task=1,
                      render_size=32, updates=1, rollout=2, minibatches=1, lora_r=4, lora_alpha=8, value_hidden=16)
    with pytest.raises(ValueError, match=r"cannot act in gea/HomePick-red-ball-v0.*home_pick"):
        train(config, log=lambda *a: None)
    assert not (tmp_path / "run" / "log.csv").exists()
