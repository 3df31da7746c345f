"""gea-sft --init: fine-tune an existing GEA checkpoint (the paper's "Success SFT" arm) on real BabyAI episodes.

The checkpoint is the shipped gea:babyai (tiny backbone, 64x64, context 1, batch-normalised visual
tokens, CNN frame summary); the data are scripted-expert episodes of a level it is weak at,
collected here.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("peft", reason="needs the agent extra: pip install -e '.[agent]'")
pytest.importorskip("minigrid", reason="needs the babyai extra")

from gea_agent.checkpoints import resolve_checkpoint  # noqa: E402
from gea_agent.data.sampler import SpanSampler  # noqa: E402
from gea_agent.mllm import GEAModel  # noqa: E402
from gea_agent.mllm.model import TOKEN_NORM  # noqa: E402
from gea_agent.mllm.sft import SFTConfig, calibrate, main, make_batch, open_sources, train  # noqa: E402

torch.set_num_threads(1)
LEVEL = "GoToLocalS8N7"  # gea:babyai: 36% on its test split (docs/gea.md)


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    from gea_agent.data.collect import main as collect

    out = tmp_path_factory.mktemp("sft-init") / "babyai"
    assert collect(["--benchmark", "babyai", "--tasks", LEVEL, "--episodes", "3", "--render-size", "64",
                    "--out", str(out), "--quiet"]) == 0
    return out


def config(data: Path, out: Path, **changes) -> SFTConfig:
    settings = dict(data=[str(data)], out=str(out), init="babyai", steps=8, batch_size=4, lr=1e-3, save_every=4,
                    log_every=1, val_every=1000, calibration_spans=16)
    settings.update(changes)
    return SFTConfig(**settings)


def loss_on(model_dir: Path, data: Path, spans: int = 16) -> float:
    """Mean action-token loss of the trainer's first ``spans`` spans of ``data``, eval mode (running statistics)."""
    model = GEAModel.load(model_dir).eval()
    sampler = SpanSampler(open_sources([str(data)]), context=model.config.context, seed=0, mode="every_target")
    with torch.no_grad():
        return float(model(make_batch(model, [sampler.sample(i) for i in range(spans)])[0]))


@pytest.fixture(scope="module")
def fine_tuned(data, tmp_path_factory) -> Path:
    return train(config(data, tmp_path_factory.mktemp("sft-init-run") / "run"), log=lambda *a: None)


def test_init_fine_tunes_the_checkpoint_keeping_its_tokenizers_and_architecture(fine_tuned, data):
    base_dir = resolve_checkpoint("gea", "babyai")
    base, tuned = GEAModel.load(base_dir), GEAModel.load(fine_tuned)
    assert tuned.text_tokenizer.get_vocab() == base.text_tokenizer.get_vocab()
    assert (tuned.action_tokenizer, base.action_tokenizer) == (None, None)
    assert tuned.config.backbone == base.config.backbone  # conv stem, CNN frame summary, 64 px, patch 8
    assert (tuned.config.context, tuned.config.visual_tokens) == (base.config.context, base.config.visual_tokens) \
        == (1, "batch")
    assert tuned.config.action_token_base == base.config.action_token_base
    shapes = {k: v.shape for k, v in base.backbone.state_dict().items()}
    assert {k: v.shape for k, v in tuned.backbone.state_dict().items()} == shapes  # vocabulary rows included
    assert loss_on(fine_tuned, data) < 0.9 * loss_on(base_dir, data)
    run = json.loads((fine_tuned / "run.json").read_text())
    assert run["identity"]["init"] == "babyai" and run["identity"]["context"] == 1  # the checkpoint's, not 3
    assert run["identity"]["backbone"] == "tiny" and run["identity"]["frame_summary"] == "cnn"
    info = tuned.config.info
    assert info["init"] == "gea:babyai" and info["init_training"].startswith("SFT 24,000 updates x 16 spans")


def test_batch_visual_token_statistics_are_recalibrated_on_the_fine_tuning_data(fine_tuned, data):
    # The fine-tuned weights were trained under batch statistics of the new data; acting must use those
    # data's exact statistics at the saved weights, not the base checkpoint's (nor a lagging average).
    def stats(model: GEAModel) -> tuple[torch.Tensor, torch.Tensor]:
        norm = getattr(model.backbone.model.multi_modal_projector, TOKEN_NORM).norm
        return norm.running_mean.clone(), norm.running_var.clone()

    saved = GEAModel.load(fine_tuned)
    mean, var = stats(saved)
    sampler = SpanSampler(open_sources([str(data)]), context=1, seed=0, mode="every_target")
    calibrate(saved, sampler, 16, 4)  # what gea-sft does before saving, again at the saved weights
    assert torch.allclose(mean, stats(saved)[0], atol=1e-5) and torch.allclose(var, stats(saved)[1], atol=1e-5)
    base_mean, _ = stats(GEAModel.load(resolve_checkpoint("gea", "babyai")))
    assert not torch.allclose(mean, base_mean, atol=1e-3)


def test_an_interrupted_fine_tuning_resumes_to_identical_weights(data, tmp_path):
    full = train(config(data, tmp_path / "full"), log=lambda *a: None)

    class Interrupt(Exception):
        pass

    def cut_at_step_6(line: str) -> None:
        if line.startswith("step=6 "):
            raise Interrupt  # after step 6's update; step 4's checkpoint is the latest

    with pytest.raises(Interrupt):
        train(config(data, tmp_path / "cut"), log=cut_at_step_6)
    messages: list[str] = []
    resumed = train(config(data, tmp_path / "cut"), log=messages.append)
    assert any("resuming" in m and "at step 4" in m for m in messages)
    a, b = GEAModel.load(full).backbone.state_dict(), GEAModel.load(resumed).backbone.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match=r"other settings \(\[.*'init'"):
        train(config(data, tmp_path / "cut", init="tiny"), log=lambda *a: None)


def continuous_data(root: Path, benchmark: str = "reacher2d") -> Path:
    """One 2-step episode of a made-up continuous-action benchmark, in gea-collect's layout."""
    from gea_api.datasets.native import DATA_DIR, RecordedEpisode, shard_name, write_shard
    from gea_envs.core import EmbodimentSpec

    spec = EmbodimentSpec(benchmark=benchmark, task="reach", domain="test", embodiment="arm",
                          action_type="continuous", control="joint velocity", agent_description="a 2-joint arm",
                          actions_description="2 joint velocities", simulator="none", camera="front",
                          action_dim=2)
    frames = list(np.random.default_rng(0).integers(0, 255, (3, 64, 64, 3), dtype=np.uint8))
    episode = RecordedEpisode(0, 0, 0, "reach the dot", frames, [np.zeros(2, np.float32)] * 2, [0.0, 1.0], True)
    write_shard(root / DATA_DIR / "reach" / shard_name(0, 1), spec, [episode], 0, 1)
    return root


def test_init_refuses_data_it_cannot_encode_and_settings_the_checkpoint_fixes(data, tmp_path, capsys):
    other = continuous_data(tmp_path / "reacher")
    with pytest.raises(ValueError, match=r"--init babyai has no action tokenizer, so it cannot encode the actions "
                                         r"of reacher \(reacher2d/reach, 2-dim continuous actions\)"):
        train(config(other, tmp_path / "a"), log=lambda *a: None)
    with pytest.raises(ValueError, match=r"--init tiny's action tokenizer has no statistics for reacher "
                                         r"\(reacher2d/reach, .*\(it has: \['metaworld'\]\)"):
        train(config(other, tmp_path / "b", init="tiny"), log=lambda *a: None)
    assert main(["--init", "babyai", "--backbone", "test", "--data", str(data), "--out", str(tmp_path / "c")]) == 2
    assert "--backbone test conflicts with --init babyai, whose checkpoint fixes it (tiny)" in capsys.readouterr().err
    assert main(["--init", "no-such-model", "--data", str(data), "--out", str(tmp_path / "d")]) == 2
    assert "no shipped gea checkpoint" in capsys.readouterr().err


def test_init_context_fine_tunes_a_context_1_checkpoint_with_a_frame_history(data, tmp_path):
    # gea:babyai has context 1; --init-context 3 trains and saves it with windows of up to 3 frames.
    assert GEAModel.load(resolve_checkpoint("gea", "babyai")).config.context == 1
    out = train(config(data, tmp_path / "run", init_context=3), log=lambda *a: None)
    assert GEAModel.load(out).config.context == 3
    assert json.loads((tmp_path / "run" / "run.json").read_text())["config"]["context"] == 3
    with pytest.raises(ValueError, match="--init-context must be >= 1"):
        train(config(data, tmp_path / "bad", init_context=0), log=lambda *a: None)


def test_init_without_an_action_tokenizer_can_be_given_one_for_a_continuous_domain(data, tmp_path):
    # A warm start: the BabyAI-only checkpoint learns a continuous domain beside BabyAI. Its learned
    # weights carry over unchanged; the codes get the ids after its text vocabulary, in new rows.
    from gea_agent.mllm.sft import load_init, with_init_settings
    from gea_agent.tokenizer import get_config
    from gea_agent.tokenizer.train import load_actions
    from gea_agent.tokenizer.train import train as train_tokenizer

    other = continuous_data(tmp_path / "reacher2d")  # the tokenizer keys its statistics by dataset name
    tokenizer, _ = train_tokenizer(load_actions([other], val_fraction=0.0, log=lambda *a: None),
                                   get_config("tiny").with_(updates=5), log_every=1000, log=lambda *a: None)
    tokenizer.save(tmp_path / "tok")
    settings = config(data, tmp_path / "run", action_tokenizer=str(tmp_path / "tok"))
    settings = replace(settings, data=[str(data), str(other)])
    base = GEAModel.load(resolve_checkpoint("gea", "babyai"))
    warm = load_init(with_init_settings(settings), open_sources(settings.data))
    codes = warm.action_tokenizer.vocab_range
    assert codes.start == len(base.text_tokenizer) == base.config.action_token_base
    rows = warm.backbone.get_input_embeddings().weight
    assert rows.shape[0] >= codes.stop > base.backbone.get_input_embeddings().weight.shape[0]
    old = base.backbone.get_input_embeddings().weight
    assert torch.equal(rows[: old.shape[0]], old)
    trained = train(settings, log=lambda *a: None)
    tuned = GEAModel.load(trained)
    assert tuned.action_tokenizer is not None and tuned.action_tokenizer.vocab_range == codes
    assert json.loads((trained / "run.json").read_text())["identity"]["action_tokenizer"] == str(tmp_path / "tok")
    assert tuned.with_action_tokenizer(tokenizer).action_tokenizer.vocab_range == codes  # its own: no change
    retrained, _ = train_tokenizer(load_actions([other], val_fraction=0.0, log=lambda *a: None),
                                   get_config("tiny").with_(updates=5), seed=1, log_every=1000, log=lambda *a: None)
    with pytest.raises(ValueError, match=r"already has an action tokenizer and the new one does not extend it "
                                         r"\(the weights differ"):
        tuned.with_action_tokenizer(retrained)


def test_init_takes_a_tokenizer_that_extends_its_own_and_refuses_one_that_changes_its_codes(tmp_path):
    # gea:generalist has Meta-World's tokenizer (and HomePick's statistics over it); a new continuous domain
    # joins through its statistics alone (python -m gea_agent.tokenizer.extend), so every Meta-World action
    # keeps its tokens.
    from gea_agent.mllm.sft import load_init, with_init_settings
    from gea_agent.tokenizer import ActionTokenizer
    from gea_agent.tokenizer.extend import main as extend

    other = continuous_data(tmp_path / "reacher3d", benchmark="reacher3d")  # statistics are keyed by dataset name
    base_dir = resolve_checkpoint("gea", "generalist")
    assert extend(["--tokenizer", str(base_dir / "action_tokenizer"), "--data", str(other),
                   "--out", str(tmp_path / "tok")]) == 0
    settings = config(other, tmp_path / "run", init="generalist", action_tokenizer=str(tmp_path / "tok"), steps=2)
    base = GEAModel.load(base_dir)
    assert "metaworld" in base.action_tokenizer.stats and "reacher3d" not in base.action_tokenizer.stats
    extended = sorted([*base.action_tokenizer.stats, "reacher3d"])
    warm = load_init(with_init_settings(settings), open_sources(settings.data))
    assert sorted(warm.action_tokenizer.stats) == extended
    assert warm.action_tokenizer.vocab_range == base.action_tokenizer.vocab_range
    moves = np.random.default_rng(0).uniform(-1, 1, (64, 4)).astype(np.float32)
    assert np.array_equal(warm.action_tokenizer.token_ids(warm.action_tokenizer.encode(moves, "metaworld")),
                          base.action_tokenizer.token_ids(base.action_tokenizer.encode(moves, "metaworld")))
    tuned = GEAModel.load(train(settings, log=lambda *a: None))
    assert sorted(tuned.action_tokenizer.stats) == extended

    nudged = ActionTokenizer.load(tmp_path / "tok")
    with torch.no_grad():
        next(nudged.model.parameters()).add_(1e-3)
    nudged.save(tmp_path / "nudged")
    renormalised = ActionTokenizer.load(tmp_path / "tok")
    renormalised.stats["metaworld"].high = renormalised.stats["metaworld"].high * 2
    renormalised.save(tmp_path / "renormalised")
    for name, why in (("nudged", r"the weights differ \(encoder"),
                      ("renormalised", r"its statistics of .metaworld. differ\)")):
        with pytest.raises(ValueError, match=rf"--action-tokenizer .*{name} does not extend the action tokenizer "
                                             rf"of --init generalist \({why}"):
            with_init_settings(replace(settings, action_tokenizer=str(tmp_path / name)))


def test_init_visual_tokens_centres_a_batch_checkpoint_and_refuses_other_modes(data, tmp_path):
    # gea:babyai has "batch" tokens; --init-visual-tokens batch_center keeps its norm and centres each frame after it.
    out = train(config(data, tmp_path / "run", init_visual_tokens="batch_center"), log=lambda *a: None)
    model = GEAModel.load(out)
    assert model.config.visual_tokens == "batch_center"
    assert hasattr(model.backbone.model.multi_modal_projector, TOKEN_NORM)
    assert json.loads((tmp_path / "run" / "run.json").read_text())["config"]["visual_tokens"] == "batch_center"
    with pytest.raises(ValueError, match="can be fine-tuned only to"):
        train(config(data, tmp_path / "bad", init_visual_tokens="center"), log=lambda *a: None)


def test_init_visual_tokens_batch_domain_keeps_statistics_per_dataset(data, tmp_path):
    # --init-visual-tokens batch_domain: the checkpoint's norm kept, one slot of statistics per dataset of
    # --data, filled before the first update and at every save; the saved model normalises with them.
    settings = replace(config(data, tmp_path / "run", init_visual_tokens="batch_domain"),
                       data=[str(data), f"babyai_dagger={data}"])
    out = train(settings, log=lambda *a: None)
    model = GEAModel.load(out)
    norm = getattr(model.backbone.model.multi_modal_projector, TOKEN_NORM)
    assert model.config.visual_tokens == "batch_domain"
    assert (norm.domain_tokens[:2] > 0).all() and int(norm.domain_tokens[2:].sum()) == 0
    assert not torch.equal(norm.domain_mean[0], norm.domain_mean[1])  # the two datasets' own spans' frames


def test_init_split_digits_respells_numbers_and_the_fine_tuned_checkpoint_keeps_it(data, tmp_path):
    from gea_agent.mllm.text import splits_digits

    base = GEAModel.load(resolve_checkpoint("gea", "babyai"))
    assert not splits_digits(base.text_tokenizer)  # its merges spell " 24" as " 2" "4" and " 37" as " " "3" "7"
    out = train(config(data, tmp_path / "run", init_split_digits=True), log=lambda *a: None)
    model = GEAModel.load(out)
    assert splits_digits(model.text_tokenizer)
    assert model.text_tokenizer.get_vocab() == base.text_tokenizer.get_vocab()
    instruction = "go to the red ball"  # the BabyAI data's texts have no digits: their ids are unchanged
    assert model.prompts.encode_text(instruction) == base.prompts.encode_text(instruction)
    assert json.loads((tmp_path / "run" / "run.json").read_text())["config"]["init_split_digits"] is True
    with pytest.raises(ValueError, match="needs --init"):
        train(config(data, tmp_path / "bad", init=None, init_split_digits=True), log=lambda *a: None)


def test_a_named_dataset_is_its_own_source_and_weight(data):
    # Two datasets of one benchmark (expert demonstrations, DAgger labels) are refused under one name and
    # weighted apart under two: NAME=DIR names one; the sampler then draws by those names.
    with pytest.raises(ValueError, match="name one NAME=PATH"):
        open_sources([str(data), str(data)])
    sources = open_sources([str(data), f"babyai_dagger={data}"])
    assert sorted(sources) == ["babyai", "babyai_dagger"]
    assert {ref.dataset for ref in sources["babyai_dagger"].refs} == {"babyai_dagger"}
    sampler = SpanSampler(sources, weights={"babyai_dagger": 3.0}, context=1, seed=0)
    assert sampler.weights == pytest.approx({"babyai": 0.25, "babyai_dagger": 0.75})
    drawn = [sampler.draw(i)[0] for i in range(400)]
    assert 0.65 < np.mean(drawn) < 0.85  # index 1 is the named copy


def test_init_grow_fine_tunes_a_grown_checkpoint(data, tmp_path):
    growth = "text_layers=3,text_intermediate=384"  # that it starts where the checkpoint was: test_gea_grow.py
    tuned = GEAModel.load(train(config(data, tmp_path / "run", init_grow=growth, steps=4), log=lambda *a: None))
    assert (tuned.config.backbone.text_layers, tuned.config.backbone.text_intermediate) == (3, 384)
    assert tuned.config.info["grown"] == [growth]
    assert json.loads((tmp_path / "run" / "run.json").read_text())["identity"]["init_grow"] == growth
    assert main(["--data", str(data), "--out", str(tmp_path / "bad"), "--init-grow", growth]) == 2  # needs --init
    assert main(["--data", str(data), "--out", str(tmp_path / "bad2"), "--init", "babyai",
                 "--init-grow", "text_width=256"]) == 2
