"""The residual-VQ action tokenizer: shapes, padding/truncation, token ids, save/load, training, CLI."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import torch

from gea_agent.tokenizer import PAPER, SMALL, TINY, ActionStats, ActionTokenizer, get_config
from gea_agent.tokenizer.train import ActionData, evaluate, is_heldout, lr_factor, main, train
from gea_api.datasets.native import RecordedEpisode, shard_name, write_shard
from gea_envs.core import EmbodimentSpec

torch.set_num_threads(1)


def structured_actions(n: int, dim: int, seed: int) -> np.ndarray:
    """Low-dimensional structure like a scripted controller's: a few modes, saturated gripper, offsets."""
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * np.pi, n)
    base = np.stack([np.sin(phase * (k + 1) + k) for k in range(dim)], axis=1)
    gripper = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    base[:, -1] = gripper
    return (base * np.linspace(0.5, 2.0, dim) + np.arange(dim)).astype(np.float32)


@pytest.fixture(scope="module")
def data():
    return {
        "arm4": ActionData("arm4", structured_actions(3000, 4, 0), structured_actions(500, 4, 1), (30, 5)),
        "arm7": ActionData("arm7", structured_actions(3000, 7, 2), structured_actions(500, 7, 3), (30, 5)),
    }


@pytest.fixture(scope="module")
def trained(data):
    return train(data, TINY.with_(updates=400), seed=0, log_every=100, log=lambda m: None)


def test_configs_follow_the_paper():
    assert (PAPER.max_action_dim, PAPER.hidden_dim, PAPER.num_layers, PAPER.latent_dim) == (21, 4096, 4, 1024)
    assert (PAPER.num_codebooks, PAPER.codebook_size, PAPER.commitment_weight) == (2, 512, 1.0)
    assert (PAPER.updates, PAPER.batch_size, PAPER.warmup_fraction, PAPER.token_base) == (15_000, 2048, 0.1, 30_000)
    assert PAPER.token_layout == "shared" and SMALL.codebook_size == 512 and get_config("tiny") is TINY
    with pytest.raises(KeyError, match="unknown tokenizer config 'huge'"):
        get_config("huge")


def test_lr_schedule_warms_up_linearly_then_decays_to_zero():
    factors = [lr_factor(s, 100, 0.1) for s in range(100)]
    assert factors[0] == pytest.approx(0.1) and factors[9] == pytest.approx(1.0)
    assert all(a >= b for a, b in zip(factors[9:], factors[10:], strict=False))
    assert lr_factor(99, 100, 0.1) < 0.001 and lr_factor(100, 100, 0.1) == 0.0


def test_normalisation_maps_the_training_range_to_minus_one_one():
    actions = np.array([[0.0, 5.0, 2.0], [10.0, 5.0, 4.0]], np.float32)
    stats = ActionStats.compute(actions, "minmax")
    np.testing.assert_allclose(stats.normalize(actions), [[-1, 0, -1], [1, 0, 1]])  # constant dim -> 0
    np.testing.assert_allclose(stats.unnormalize(stats.normalize(actions)), actions, atol=1e-6)
    z = ActionStats.compute(actions, "zscore")
    np.testing.assert_allclose(z.normalize(actions)[:, 0], [-1, 1])
    assert ActionStats.from_dict(json.loads(json.dumps(stats.to_dict()))).to_dict() == stats.to_dict()


def test_training_reduces_reconstruction_error_and_uses_the_codebooks(data, trained):
    tokenizer, history = trained
    assert tokenizer.max_action_dim == 7  # padded to the largest dataset
    untrained = ActionTokenizer(TINY, tokenizer.stats)
    with torch.no_grad():  # k-means init of the untrained codebooks on some actions
        untrained.model.train()
        untrained.model(torch.from_numpy(untrained.prepare(data["arm7"].train[:512], "arm7")[0]))
    before = evaluate(untrained, data)["mse_avg"]
    after = evaluate(tokenizer, data)
    assert after["mse_avg"] < 0.25 * before and after["mse_avg"] < 0.02, (before, after)
    assert history[-1]["heldout_mse_avg"] < history[0]["heldout_mse_avg"]
    assert all(c["codes_used"] > 16 for c in after["codebooks"])  # no collapse
    assert set(after["datasets"]) == {"arm4", "arm7"}


def test_encode_decode_shapes_padding_and_truncation(data, trained):
    tokenizer, _ = trained
    actions = data["arm4"].heldout[:10]
    codes = tokenizer.encode(actions, "arm4")
    assert codes.shape == (10, 2) and codes.dtype == np.int64 and codes.min() >= 0 and codes.max() < 64
    assert tokenizer.decode(codes, "arm4").shape == (10, 4)
    assert tokenizer.decode(codes, "arm4", action_dim=2).shape == (10, 2)  # truncated from the right
    np.testing.assert_array_equal(tokenizer.decode(codes, "arm4", action_dim=2), tokenizer.decode(codes, "arm4")[:, :2])
    assert tokenizer.decode(codes, "arm4", action_dim=7).shape == (10, 7)
    single = tokenizer.encode(actions[0], "arm4")
    assert single.shape == (2,) and tokenizer.decode(single, "arm4").shape == (4,)
    np.testing.assert_array_equal(tokenizer.encode(torch.from_numpy(actions), "arm4"), codes)
    padded, mask = tokenizer.prepare(actions, "arm4")
    assert padded.shape == (10, 7) and not padded[:, 4:].any() and mask.sum() == 40
    recon = tokenizer.decode(codes, "arm4")
    stats = tokenizer.stats["arm4"]
    assert np.all(recon >= stats.low - 1e-5) and np.all(recon <= stats.high + 1e-5)  # clipped to the data range
    with pytest.raises(ValueError, match="4-dim"):
        tokenizer.encode(np.zeros((2, 5)), "arm4")
    with pytest.raises(KeyError, match="no normalisation"):
        tokenizer.encode(actions, "unknown")
    with pytest.raises(ValueError, match="codes must be in"):
        tokenizer.decode(np.array([[0, 64]]), "arm4")


def test_token_ids_shared_range_as_in_the_paper_and_per_codebook(trained):
    tokenizer, _ = trained
    codes = np.array([[0, 63], [5, 5]])
    ids = tokenizer.token_ids(codes)
    np.testing.assert_array_equal(ids, [[30000, 30063], [30005, 30005]])
    np.testing.assert_array_equal(tokenizer.codes_from_token_ids(ids), codes)
    assert tokenizer.vocab_range == range(30000, 30064) and tokenizer.allowed_token_ids(1) == range(30000, 30064)
    per = ActionTokenizer(TINY.with_(token_layout="per_codebook", token_base=100), tokenizer.stats)
    np.testing.assert_array_equal(per.token_ids(codes), [[100, 100 + 64 + 63], [105, 100 + 64 + 5]])
    np.testing.assert_array_equal(per.codes_from_token_ids(per.token_ids(codes)), codes)
    assert per.allowed_token_ids(1) == range(164, 228) and per.vocab_range == range(100, 228)
    with pytest.raises(ValueError, match="outside the action vocabulary"):
        per.codes_from_token_ids(np.array([[100, 100]]))
    paper = ActionTokenizer(PAPER.with_(hidden_dim=8, latent_dim=4), {"a": tokenizer.stats["arm4"]})
    assert paper.vocab_range == range(30000, 30512) and paper.max_action_dim == 21


def test_save_and_load_give_an_identical_tokenizer(tmp_path, data, trained):
    tokenizer, _ = trained
    tokenizer.save(tmp_path / "tok")
    assert {p.name for p in (tmp_path / "tok").iterdir()} == {"tokenizer.json", "model.safetensors"}
    loaded = ActionTokenizer.load(tmp_path / "tok")
    for name in ("arm4", "arm7"):
        actions = data[name].heldout
        np.testing.assert_array_equal(loaded.encode(actions, name), tokenizer.encode(actions, name))
        codes = tokenizer.encode(actions, name)
        np.testing.assert_array_equal(loaded.decode(codes, name), tokenizer.decode(codes, name))
    a, b = tokenizer.model.state_dict(), loaded.model.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert loaded.config == tokenizer.config and loaded.max_action_dim == 7
    assert loaded.info["updates"] == 400


def test_extending_a_tokenizer_adds_statistics_and_keeps_every_code(data, trained):
    from gea_agent.tokenizer.extend import extends, with_datasets

    tokenizer, _ = trained
    arm3 = ActionData("arm3", 5 * structured_actions(1000, 3, 4), 5 * structured_actions(200, 3, 5), (10, 2))
    extended, added = with_datasets(tokenizer, {**data, "arm3": arm3})
    assert added == ["arm3"] and sorted(extended.stats) == ["arm3", "arm4", "arm7"]
    assert sorted(tokenizer.stats) == ["arm4", "arm7"]  # the original is untouched
    assert extends(extended, tokenizer) is None
    assert extends(tokenizer, extended) == "it lacks the statistics of 'arm3'"
    for name in ("arm4", "arm7"):
        actions = data[name].heldout
        np.testing.assert_array_equal(extended.encode(actions, name), tokenizer.encode(actions, name))
    stats = extended.stats["arm3"]
    assert stats.kind == tokenizer.config.normalization and stats.count == 1000
    normalised = stats.normalize(arm3.train)  # the new normaliser maps its actions to the codebooks' range
    assert normalised.min() == pytest.approx(-1, abs=1e-5) and normalised.max() == pytest.approx(1, abs=1e-5)
    assert extended.reconstruct(arm3.heldout, "arm3").shape == (200, 3)
    # A declared action range replaces the min/max (minmax only): arm3's actions keep their own scale.
    declared, _ = with_datasets(tokenizer, {"arm3": arm3}, ranges={"arm3": (-20.0, 20.0)})
    assert declared.stats["arm3"].low.tolist() == [-20.0] * 3 and declared.stats["arm3"].high.tolist() == [20.0] * 3
    np.testing.assert_allclose(declared.stats["arm3"].normalize(arm3.train), arm3.train / 20, atol=1e-6)
    with pytest.raises(ValueError, match="declared action ranges replace minmax statistics"):
        with_datasets(train(data, TINY.with_(updates=2, normalization="zscore"), log=lambda m: None)[0],
                      {"arm3": arm3}, ranges={"arm3": (-1.0, 1.0)})
    wide = ActionData("arm9", structured_actions(100, 9, 6), structured_actions(10, 9, 7), (1, 1))
    with pytest.raises(ValueError, match=r"'arm9' has 9-dim actions; this tokenizer encodes at most 7"):
        with_datasets(tokenizer, {"arm9": wide})


def test_heldout_split_is_by_episode_and_stable():
    picks = [is_heldout("metaworld", "reach", e, 0.2) for e in range(2000)]
    assert picks == [is_heldout("metaworld", "reach", e, 0.2) for e in range(2000)]
    assert abs(sum(picks) / 2000 - 0.2) < 0.03


def write_continuous_dataset(root, lengths, dim, seed, task="task"):
    spec = EmbodimentSpec(root.name, task, "d", "e", "continuous", "c", "a", "x", "s", "c", action_dim=dim)
    actions = structured_actions(sum(lengths), dim, seed)
    records, offset = [], 0
    for e, n in enumerate(lengths):
        frames = [np.zeros((2, 2, 3), np.uint8)] * (n + 1)
        records.append(RecordedEpisode(e, e, e, "do it", frames, list(actions[offset: offset + n]), [0.0] * n, True))
        offset += n
    write_shard(root / "data" / task / shard_name(0, len(lengths)), spec, records, 0, len(lengths))
    return actions, spec


def test_trainer_cli_reads_datasets_and_saves_the_tokenizer(tmp_path, capsys):
    write_continuous_dataset(tmp_path / "armA", [40] * 20, 3, 0)
    write_continuous_dataset(tmp_path / "armB", [30] * 20, 5, 1)
    out = tmp_path / "tok"
    assert main(["--data", str(tmp_path / "armA"), str(tmp_path / "armB"), "--config", "tiny", "--updates", "60",
                 "--log-every", "30", "--out", str(out), "--val-fraction", "0.2"]) == 0
    text = capsys.readouterr().out
    assert "held-out reconstruction MSE" in text and "armA" in text and "armB" in text
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["datasets"]) == {"armA", "armB"} and metrics["mse_avg"] > 0
    log = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert [entry["update"] for entry in log] == [30, 60]
    tokenizer = ActionTokenizer.load(out)
    assert tokenizer.max_action_dim == 5 and tokenizer.info["datasets"]["armA"]["episodes"][1] > 0
    assert tokenizer.info["threads"] == 1


def test_a_dataset_whose_tasks_differ_in_action_dim_is_normalised_per_task(tmp_path):
    # dm-control: every task is its own embodiment (cartpole 1-dim, reacher 2-dim, ...).
    _, cart = write_continuous_dataset(tmp_path / "ctl", [30] * 10, 1, 0, task="cart")
    reach_actions, reach = write_continuous_dataset(tmp_path / "ctl", [30] * 10, 2, 1, task="reach")
    _, arm = write_continuous_dataset(tmp_path / "arm", [30] * 10, 3, 2)
    out = tmp_path / "tok"
    assert main(["--data", str(tmp_path / "ctl"), str(tmp_path / "arm"), "--config", "tiny", "--updates", "20",
                 "--out", str(out), "--val-fraction", "0.2"]) == 0
    tokenizer = ActionTokenizer.load(out)
    assert sorted(tokenizer.stats) == ["arm", "ctl/cart", "ctl/reach"]
    assert [tokenizer.dataset_key(s) for s in (cart, reach, arm)] == ["ctl/cart", "ctl/reach", "arm"]
    assert tokenizer.stats["ctl/reach"].dim == 2 and tokenizer.max_action_dim == 3
    key = tokenizer.dataset_key(reach)
    assert tokenizer.decode(tokenizer.encode(reach_actions[:4], key), key).shape == (4, 2)
    with pytest.raises(KeyError, match="no normalisation statistics for ctl/walk"):
        tokenizer.dataset_key(EmbodimentSpec("ctl", "walk", "d", "e", "continuous", "c", "a", "x", "s", "c",
                                             action_dim=6))


@pytest.mark.slow
def test_tokenized_expert_actions_still_solve_metaworld_tasks(tmp_path):
    """Closed loop: collect, train the small tokenizer, run raw vs encode->decode expert on test episodes."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from gea_agent.data.collect import main as collect
    from gea_agent.tokenizer.evaluate import closed_loop

    tasks = ["reach", "push", "drawer-open", "button-press"]
    assert collect(["--benchmark", "metaworld", "--tasks", *tasks, "--episodes", "6", "--render-size", "32",
                    "--out", str(tmp_path / "mw"), "--quiet", "--workers", "2"]) == 0
    assert main(["--data", str(tmp_path / "mw"), "--config", "small", "--updates", "1500", "--log-every", "500",
                 "--out", str(tmp_path / "tok")]) == 0
    result = closed_loop(ActionTokenizer.load(tmp_path / "tok"), "metaworld", tasks, episodes=3, split="test")
    raw, tokenized = result["raw"]["success_rate"], result["tokenized"]["success_rate"]
    assert raw >= 0.9 and tokenized >= raw - 0.1, result


def test_augment_noise_perturbs_half_the_rows_on_real_dims_only_within_the_range():
    from gea_agent.tokenizer.train import augment

    x = np.zeros((4000, 8), np.float32)
    x[:, 0] = 0.99
    mask = np.zeros_like(x)
    mask[:, :5] = 1.0
    out = augment(x, mask, 0.1, "minmax", np.random.default_rng(0))
    changed = np.any(out != x, axis=1)
    assert 0.45 < changed.mean() < 0.55
    assert np.all(out[:, 5:] == 0) and out.max() <= 1.0 and np.isclose(out[changed, 1].std(), 0.1, rtol=0.1)
    assert np.abs(augment(x, mask, 0.1, "zscore", np.random.default_rng(0))).max() > 1.0  # no clip for z-scores
    with pytest.raises(ValueError, match="augment_noise must be >= 0"):
        TINY.with_(augment_noise=-0.1)


def test_augment_noise_makes_actions_off_the_training_data_reconstruct_better():
    # The closed-loop failure it addresses (docs/tokenizer.md): from few episodes, a tokenizer fitted
    # to the expert's actions alone decodes the corrections a closed loop needs (actions near, not on,
    # them) worse; ManiSkill tokenized StackCube 1/6 -> 5/6 with noise.
    data = {"arm7": ActionData("arm7", structured_actions(300, 7, 2), structured_actions(500, 7, 3), (3, 5))}
    config = TINY.with_(codebook_size=256, hidden_dim=128, updates=400)
    errors = {}
    for noise in (0.0, 0.1):
        tokenizer, _ = train(data, config.with_(augment_noise=noise), seed=0, log_every=400, log=lambda m: None)
        stats = tokenizer.stats["arm7"]
        base = stats.normalize(data["arm7"].heldout)
        off = np.clip(base + np.random.default_rng(5).standard_normal(base.shape).astype(np.float32) * 0.1, -1, 1)
        decoded = stats.normalize(tokenizer.reconstruct(stats.unnormalize(off), "arm7"))
        errors[noise] = float(np.mean((decoded - off) ** 2))
    assert errors[0.1] < 0.8 * errors[0.0], errors


def test_an_action_file_reads_like_the_dataset_of_the_same_episodes(tmp_path):
    # scripts/maniskill_tracking_check.py --save-actions: the actions gea-collect would record, without frames.
    from gea_agent.tokenizer.train import load_actions, read_action_file, write_action_file

    lengths = [30 + e for e in range(20)]
    actions, _ = write_continuous_dataset(tmp_path / "arm", lengths, 4, 0)
    ends = np.cumsum(lengths)
    episodes = [("task", e, actions[end - n: end]) for e, (n, end) in enumerate(zip(lengths, ends, strict=True))]
    path = write_action_file(tmp_path / "arm.npz", "arm", episodes)
    assert [(d, t, e, len(a)) for d, t, e, a in read_action_file(path)] == [("arm", "task", e, n)
                                                                              for e, n in enumerate(lengths)]
    from_dir, from_file = load_actions([tmp_path / "arm"], 0.2), load_actions([path], 0.2)
    assert list(from_file) == ["arm"] and from_file["arm"].episodes == from_dir["arm"].episodes
    assert 0 < from_file["arm"].episodes[1] < 20  # the same hash split by episode number
    np.testing.assert_array_equal(from_file["arm"].train, from_dir["arm"].train)
    np.testing.assert_array_equal(from_file["arm"].heldout, from_dir["arm"].heldout)
    both = load_actions([tmp_path / "arm", path], 0.2)  # the same dataset name: merged
    assert len(both["arm"].train) == 2 * len(from_dir["arm"].train)
    out = tmp_path / "tok"
    assert main(["--data", str(path), "--config", "tiny", "--updates", "20", "--out", str(out)]) == 0
    assert ActionTokenizer.load(out).stats["arm"].count == len(load_actions([path], 0.1)["arm"].train)
    with pytest.raises(ValueError, match="must end in .npz"):
        write_action_file(tmp_path / "arm.npy", "arm", episodes)
    with pytest.raises(ValueError, match="same d"):
        write_action_file(tmp_path / "bad.npz", "arm", [("task", 0, actions[:5]), ("task", 1, actions[:5, :3])])
    np.savez(tmp_path / "other.npz", actions=actions)
    with pytest.raises(ValueError, match="not an action file"):
        read_action_file(tmp_path / "other.npz")


def test_mulaw_normalisation_round_trips_and_resolves_small_actions_finer():
    actions = np.array([[-0.5, 2.0, 1.0], [0.25, -4.0, 1.0], [0.0, 0.0, 1.0]], np.float32)
    stats = ActionStats.compute(actions, "mulaw", 100.0)
    y = stats.normalize(actions)
    # x / max|x| per dimension (zero stays zero, the largest |x| maps to +-1), then companded
    np.testing.assert_allclose(y[:, 0], [-1.0, np.log1p(50.0) / np.log1p(100.0), 0.0], rtol=1e-6)
    np.testing.assert_allclose(y[:, 1], [np.log1p(50.0) / np.log1p(100.0), -1.0, 0.0], rtol=1e-6)
    np.testing.assert_allclose(y[:, 2], [1.0, 1.0, 1.0])
    grid = np.linspace(-4, 4, 801, dtype=np.float32)[:, None].repeat(3, 1)
    np.testing.assert_allclose(stats.unnormalize(stats.normalize(grid)), grid, atol=1e-5)
    # a normalised step of 0.01 moves a small action far less than a large one (minmax: the same everywhere)
    step = [float(np.abs(stats.unnormalize(np.array([[v + 0.01] * 3])) - stats.unnormalize(np.array([[v] * 3])))[0, 1])
            for v in (0.0, 0.95)]
    assert step[0] < step[1] / 50, step
    restored = ActionStats.from_dict(json.loads(json.dumps(stats.to_dict())))
    assert restored.mu == 100.0 and restored.to_dict() == stats.to_dict()
    assert "mu" not in ActionStats.compute(actions, "minmax").to_dict()  # older kinds' files are unchanged
    assert ActionStats.from_dict(ActionStats.compute(actions, "minmax").to_dict()).mu == 0.0
    with pytest.raises(ValueError, match="needs mu > 0"):
        ActionStats.compute(actions, "mulaw")
    with pytest.raises(ValueError, match="mulaw_mu must be > 0"):
        TINY.with_(normalization="mulaw", mulaw_mu=0.0)


def test_mulaw_tokenizer_decodes_within_the_training_range_and_survives_save_and_load(tmp_path):
    rng = np.random.default_rng(0)
    # a closed loop's actions: mostly small corrections, some large moves
    scale = np.where(rng.random((3000, 1)) < 0.7, 0.02, 0.5)
    train_actions = (rng.standard_normal((3000, 4)) * scale).astype(np.float32)
    data = {"arm": ActionData("arm", train_actions, train_actions[:300], (30, 3))}
    tokenizer, _ = train(data, TINY.with_(normalization="mulaw", updates=100), seed=0, log_every=100,
                         log=lambda m: None)
    assert tokenizer.stats["arm"].kind == "mulaw" and tokenizer.stats["arm"].mu == 100.0
    decoded = tokenizer.decode(np.array([[c, c] for c in range(tokenizer.codebook_size)]), "arm")
    bound = np.abs(train_actions).max(0)
    assert np.all(np.abs(decoded) <= bound * (1 + 1e-5))  # clipped to the training range, as minmax
    tokenizer.save(tmp_path / "tok")
    loaded = ActionTokenizer.load(tmp_path / "tok")
    assert loaded.stats["arm"].mu == 100.0 and loaded.config.normalization == "mulaw"
    np.testing.assert_array_equal(loaded.reconstruct(train_actions[:50], "arm"),
                                  tokenizer.reconstruct(train_actions[:50], "arm"))
