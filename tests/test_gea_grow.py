"""Growing a trained model (gea_agent.mllm.grow) adds capacity without changing what it computes."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch", reason="needs the 'agent' extra: pip install 'gea-suite[agent]'")
pytest.importorskip("transformers", reason="needs the 'agent' extra: pip install 'gea-suite[agent]'")

import torch  # noqa: E402

from gea_agent.mllm import GEAModel  # noqa: E402
from gea_agent.mllm.diagnostics import PROBE_SPEC, last_hidden_state, synthetic_frame  # noqa: E402
from gea_agent.mllm.grow import grow, parse_growth  # noqa: E402
from gea_agent.mllm.prompt import IGNORE, TokenSequence, prompt_text  # noqa: E402
from gea_agent.mllm.text import train_bpe_tokenizer  # noqa: E402

torch.set_num_threads(1)
GROWTH = {"text_layers": 3, "text_intermediate": 192, "vision_layers": 2, "vision_intermediate": 96}


def trained_like_model() -> GEAModel:
    """A test-size model with the shipped generalist's parts (conv stem, CNN frame summary, batch norm), its
    weights perturbed so that no layer is at its initialisation."""
    text = train_bpe_tokenizer([prompt_text(PROBE_SPEC, "turn"), *PROBE_SPEC.text_actions], 300)
    config = GEAModel.build_config("test", context=1, vision_stem="conv", frame_summary="cnn", visual_tokens="batch")
    model = GEAModel.build(config, text, seed=0)
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.add_(0.05 * torch.randn_like(parameter))
    return model.eval()


def frames(n: int = 4) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [synthetic_frame(int(k), rng, 32) for k in rng.integers(0, 2, n)]


def test_a_grown_model_computes_what_it_did_and_keeps_it_through_save_load(tmp_path) -> None:
    model = trained_like_model()
    batch = frames()
    before = last_hidden_state(model, batch)  # a forward first: transformers' output hooks are installed by it
    parameters = sum(p.numel() for p in model.parameters())
    grow(model, GROWTH)
    assert sum(p.numel() for p in model.parameters()) > parameters
    assert torch.allclose(last_hidden_state(model, batch), before, atol=1e-5)
    size = model.config.backbone
    assert (size.text_layers, size.text_intermediate, size.vision_layers, size.vision_intermediate) == (3, 192, 2, 96)
    assert len(model.backbone.model.language_model.layers) == 3
    assert model.config.info["grown"] == ["text_layers=3,text_intermediate=192,vision_layers=2,vision_intermediate=96"]
    loaded = GEAModel.load(model.save(tmp_path / "grown")).eval()
    assert loaded.config.backbone == size
    assert torch.allclose(last_hidden_state(loaded, batch), before, atol=1e-5)


def test_the_grown_parts_get_gradients_from_the_first_step() -> None:
    model = trained_like_model().train()
    grow(model, GROWTH)
    prompt = model.prompts.prompt_ids(PROBE_SPEC, "turn") + model.prompts.frame_ids()
    batch = frames()
    sequences = [TokenSequence(list(prompt), [IGNORE] * len(prompt)) for _ in batch]
    model.hidden_states(model.collate(sequences, batch))[:, -1].pow(2).sum().backward()
    new_text = model.backbone.model.language_model.layers[-1]
    new_vision = model.backbone.model.vision_tower.encoder.layers[-1]
    # the zero output projections are what learns first (their inputs are not zero); the rest follows
    for linear in (new_text.self_attn.o_proj, new_text.mlp.down_proj, new_vision.self_attn.out_proj,
                   new_vision.mlp.fc2, model.backbone.model.language_model.layers[0].mlp.down_proj):
        assert linear.weight.grad is not None and float(linear.weight.grad.abs().max()) > 0
    # the added MLP units of an old layer: their output columns get gradient
    old_down = model.backbone.model.language_model.layers[0].mlp.down_proj
    assert float(old_down.weight.grad[:, 128:].abs().max()) > 0


def test_growth_specs_and_shrinking_are_refused_with_the_fix() -> None:
    assert parse_growth("text_layers=4, text_intermediate=512") == {"text_layers": 4, "text_intermediate": 512}
    for bad in ("text_heads=8", "text_layers", "text_layers=four", ""):
        with pytest.raises(ValueError, match="text_layers"):
            parse_growth(bad)
    model = trained_like_model()
    with pytest.raises(ValueError, match="only grow"):
        grow(model, {"text_layers": 1})
