"""gea-iql (the paper's offline-RL arm) and gea-collect --keep-failures: IQL arithmetic by hand, the
successes-and-failures data, frozen weights, exact resume, and a BabyAI run whose checkpoint plays
a leaderboard episode."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import torch

pytest.importorskip("peft", reason="needs the agent extra: pip install -e '.[agent]'")
pytest.importorskip("minigrid", reason="needs the babyai extra")

import gymnasium as gym  # noqa: E402

import gea_envs  # noqa: E402
from gea_agent.data import load_episodes  # noqa: E402
from gea_agent.mllm import GEAModel  # noqa: E402
from gea_agent.mllm.prompt import prompt_text  # noqa: E402
from gea_agent.mllm.text import train_bpe_tokenizer  # noqa: E402
from gea_agent.rl.iql import (  # noqa: E402
    IQLConfig,
    OfflineData,
    awr_weights,
    expectile_loss,
    polyak_update,
    td_targets,
    train,
)

torch.set_num_threads(1)
LEVEL = "GoToRedBallNoDists"


# -- IQL arithmetic --------------------------------------------------------------------------------------------
def test_expectile_loss_matches_a_hand_computed_example_and_is_minimised_at_the_expectile():
    # diff = target - V = [2, -1, 0.5], tau 0.7: weights [0.7, 0.3, 0.7] x squares [4, 1, 0.25]
    # = [2.8, 0.3, 0.175], mean 3.275 / 3.
    diff = torch.tensor([2.0, -1.0, 0.5])
    assert float(expectile_loss(diff, 0.7)) == pytest.approx(3.275 / 3)
    assert float(expectile_loss(diff, 0.5)) == pytest.approx(0.5 * float(diff.pow(2).mean()))
    # Targets {0, 1} equally often: 0.3 v^2 + 0.7 (1 - v)^2 is least at v = 0.7 (the 0.7-expectile), not the mean.
    targets = torch.tensor([0.0, 1.0])
    losses = {v: float(expectile_loss(targets - v, 0.7)) for v in (0.5, 0.69, 0.7, 0.71)}
    assert min(losses, key=losses.get) == 0.7


def test_awr_weights_are_exp_beta_advantage_clipped_and_carry_no_gradient():
    advantages = torch.tensor([-1.0, 0.0, 0.5, 10.0], requires_grad=True)
    weights = awr_weights(advantages, beta=2.0, max_weight=100.0)
    assert weights.tolist() == pytest.approx([math.exp(-2), 1.0, math.e, 100.0])  # e^20 clipped to 100
    assert not weights.requires_grad


def test_td_targets_do_not_bootstrap_an_episodes_last_step_and_polyak_moves_the_target_by_the_rate():
    targets = td_targets(torch.tensor([1.0, 0.5]), torch.tensor([1.0, 0.0]), torch.tensor([float("nan"), 2.0]), 0.9)
    assert targets.tolist() == pytest.approx([1.0, 0.5 + 0.9 * 2.0])  # the end's next value is not even read
    target, online = torch.nn.Linear(2, 1), torch.nn.Linear(2, 1)
    torch.nn.init.zeros_(target.weight), torch.nn.init.ones_(online.weight)
    polyak_update(target, online, 0.25)
    assert target.weight.tolist() == [[0.25, 0.25]]


# -- data: successes and failures ---------------------------------------------------------------------------------
def collect(out: Path, *extra: str) -> int:
    from gea_agent.data.collect import main

    # With 4 steps the scripted expert reaches the ball in attempts 0 and 3 and runs out of time in 1 and 2.
    return main(["--benchmark", "babyai", "--tasks", LEVEL, "--episodes", "2", "--render-size", "32",
                 "--max-steps", "4", "--chunk-size", "2", "--out", str(out), "--quiet", *extra])


@pytest.fixture(scope="module")
def offline(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("iql-data") / "babyai"
    assert collect(out, "--keep-failures") == 0
    return out


def test_keep_failures_records_failed_attempts_beside_an_unchanged_success_dataset(offline, tmp_path):
    assert collect(tmp_path / "plain") == 0
    plain = sorted(p.name for p in (tmp_path / "plain" / "data" / LEVEL).iterdir())
    kept = sorted(p.name for p in (offline / "data" / LEVEL).iterdir())
    assert plain == ["attempts-000000-000002.parquet", "attempts-000002-000004.parquet"]
    assert kept == [*plain, "failures-000000-000002.parquet", "failures-000002-000004.parquet"]
    for name in plain:  # the success shards are the same rows either way
        assert pq.read_table(offline / "data" / LEVEL / name).equals(pq.read_table(tmp_path / "plain" / "data" /
                                                                                   LEVEL / name))
    # Readers of the dataset (gea-sft's sampler) see the successes only, as without the flag.
    assert [(e.episode, e.success) for e in load_episodes(offline)] == [(0, True), (3, True)]
    failures = []
    for name in kept[2:]:
        table = pq.read_table(offline / "data" / LEVEL / name)
        footer = json.loads(pq.read_metadata(offline / "data" / LEVEL / name).metadata[b"gea"])
        assert not any(table.column("is_terminal").to_pylist())
        failures += [(e["episode"], e["success"], e["length"], e["episode_return"]) for e in footer["episodes"]]
    assert failures == [(1, False, 4, 0.0), (2, False, 4, 0.0)]  # BabyAI rewards only a success
    manifest = json.loads((offline / "manifest.json").read_text())
    assert manifest["keep_failures"] is True and manifest["tasks"][LEVEL]["failed"] == 2
    assert collect(offline) == 2  # a resume without the flag would stop recording failures: refused

    data = OfflineData([str(offline)])
    assert data.summary() == {"episodes": 4, "successes": 2, "failures": 2, "transitions": 16,
                              "tasks": [f"babyai/{LEVEL}"]}
    assert [e.success for e in data.episodes] == [True, False, False, True]  # attempt order
    assert float(data.episodes[0].rewards[-1]) > 0 and float(data.episodes[1].rewards.sum()) == 0


# -- the trainer --------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """A GEA checkpoint built here (``test`` backbone, random weights, context 3: the windows hold 3 frames)."""
    spec = gea_envs.spec_of(gym.make(f"gea/BabyAI-{LEVEL}-v0", render_size=32))
    corpus = [prompt_text(spec, "go to the red ball"), *spec.text_actions]
    model = GEAModel.build(GEAModel.build_config("test"), train_bpe_tokenizer(corpus, vocab_size=300),
                           check_texts=corpus, seed=1)
    return model.save(tmp_path_factory.mktemp("iql") / "init")


def iql_config(checkpoint: Path, data: Path, out: Path, **changes) -> IQLConfig:
    settings = dict(init=str(checkpoint), data=[str(data)], out=str(out), updates=3, batch_size=6, lr=1e-2,
                    head_lr=1e-2, lora_r=4, lora_alpha=8, value_hidden=16, value_layers=2, save_every=2,
                    log_every=1)
    settings.update(changes)
    return IQLConfig(**settings)


@pytest.fixture(scope="module")
def run(checkpoint, offline, tmp_path_factory) -> tuple[Path, Path]:
    out = tmp_path_factory.mktemp("iql-run") / "run"
    return train(iql_config(checkpoint, offline, out), log=lambda *a: None), out


def test_only_lora_and_the_heads_change(run, checkpoint):
    model_dir, out = run
    before, after = GEAModel.load(checkpoint).backbone.state_dict(), GEAModel.load(model_dir).backbone.state_dict()
    assert before.keys() == after.keys()  # merged: a plain GEA checkpoint
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    lora_targets = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")
    assert changed and all("language_model" in k and k.split(".")[-2] in lora_targets for k in changed), changed
    state = torch.load(out / "train_state" / "state.pt", weights_only=False)
    assert all("lora_" in k or k.startswith(("value_mlp.", "popart.")) for k in state["actor"])
    assert state["actor"]["popart.mean"].tolist() == [0.0] and state["actor"]["popart.second"].tolist() == [1.0]
    q, target = state["q"], state["q_target"]
    assert q.keys() == target.keys() and any(not torch.equal(q[k], target[k]) for k in q)  # Polyak lags


def test_a_babyai_run_logs_and_its_checkpoint_plays_a_leaderboard_episode(run, offline, tmp_path):
    from leaderboard.cli import main as leaderboard

    model_dir, out = run
    rows = list(csv.DictReader((out / "log.csv").open()))
    assert [r["update"] for r in rows] == ["1", "2", "3"]
    for key in ("policy_loss", "v_loss", "q_loss", "advantage", "weight", "clipped_fraction", "log_prob"):
        assert all(math.isfinite(float(r[key])) for r in rows), key
    assert all(float(r["log_prob"]) <= 0 for r in rows)  # constrained log-probs of valid actions
    record = json.loads((model_dir / "iql_run.json").read_text())
    assert (record["format"], record["updates"], record["episodes"], record["successes"], record["env_steps"]) == \
        ("gea-iql/1", 3, 4, 2, 0)
    assert leaderboard(["run", "--agent", f"gea:{model_dir}", "--benchmark", "babyai", "--tasks", LEVEL,
                        "--episodes", "1", "--workers", "1", "--out", str(tmp_path / "lb")]) == 0
    records = [json.loads(line) for line in (tmp_path / "lb" / "episodes.jsonl").read_text().splitlines()]
    assert len(records) == 1 and records[0]["status"] == "ok" and records[0]["length"] >= 1


def test_an_interrupted_run_resumes_to_bit_identical_weights(checkpoint, offline, tmp_path):
    # LoRA dropout on (0.1): its masks draw from the saved torch RNG; minibatch u from (seed, u).
    full = train(iql_config(checkpoint, offline, tmp_path / "full"), log=lambda *a: None)

    class Interrupt(Exception):
        pass

    def cut_at_update_3(line: str) -> None:
        if line.startswith("update=3 "):
            raise Interrupt  # after update 3's step, before its checkpoint: update 2's is the latest

    with pytest.raises(Interrupt):
        train(iql_config(checkpoint, offline, tmp_path / "cut"), log=cut_at_update_3)
    messages: list[str] = []
    resumed = train(iql_config(checkpoint, offline, tmp_path / "cut"), log=messages.append)
    assert any("resuming" in m and "after update 2" in m for m in messages)
    a = torch.load(tmp_path / "full" / "train_state" / "state.pt", weights_only=False)
    b = torch.load(tmp_path / "cut" / "train_state" / "state.pt", weights_only=False)
    for part in ("actor", "q", "q_target"):
        assert a[part].keys() == b[part].keys() and all(torch.equal(a[part][k], b[part][k]) for k in a[part]), part
    for x, y in zip(GEAModel.load(full).backbone.state_dict().values(),
                    GEAModel.load(resumed).backbone.state_dict().values(), strict=True):
        assert torch.equal(x, y)

    def rows(name: str) -> list[dict[str, str]]:
        with (tmp_path / name / "log.csv").open() as f:
            return [{k: v for k, v in r.items() if k != "samples_per_s"} for r in csv.DictReader(f)]

    assert rows("full") == rows("cut") and len(rows("full")) == 3
    with pytest.raises(ValueError, match="other settings"):
        train(iql_config(checkpoint, offline, tmp_path / "cut", expectile=0.9), log=lambda *a: None)
