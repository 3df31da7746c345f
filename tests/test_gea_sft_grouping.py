"""gea-sft's length-grouped LM forward gives the ungrouped batch's losses and gradients."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch", reason="needs the 'agent' extra: pip install 'gea-suite[agent]'")
pytest.importorskip("transformers", reason="needs the 'agent' extra: pip install 'gea-suite[agent]'")

import torch  # noqa: E402

from gea_agent.mllm import GEAModel  # noqa: E402
from gea_agent.mllm.diagnostics import PROBE_SPEC  # noqa: E402
from gea_agent.mllm.model import length_groups  # noqa: E402
from gea_agent.mllm.prompt import prompt_text  # noqa: E402
from gea_agent.mllm.text import train_bpe_tokenizer  # noqa: E402

torch.set_num_threads(1)

SHORT = "turn"
LONG = " ".join(["go to the red ball behind the green door and then pick up the blue key"] * 6)


def test_length_groups_split_only_where_padding_costs_more_than_a_forward() -> None:
    assert length_groups([10, 100, 10, 100], overhead=0) == [[0, 2], [1, 3]]
    # one group: 4 x 100 = 400 padded tokens; split: 2 x 10 + 200 + 2 x 100 + 200 = 620.
    assert length_groups([10, 100, 10, 100], overhead=200) == [[0, 1, 2, 3]]
    assert length_groups([50, 50, 50], overhead=0) == [[0, 1, 2]]  # equal lengths: nothing to save
    assert length_groups([7], overhead=32) == [[0]]
    groups = length_groups([68, 506, 70, 201, 183, 66, 69, 72], overhead=32)
    assert sorted(r for g in groups for r in g) == list(range(8))
    assert [1] in groups and any(0 in g and 5 in g for g in groups)


def _model() -> GEAModel:
    text = train_bpe_tokenizer([prompt_text(PROBE_SPEC, SHORT), prompt_text(PROBE_SPEC, LONG),
                                *PROBE_SPEC.text_actions], 300)
    config = GEAModel.build_config("test", vision_stem="conv", frame_summary="cnn", visual_tokens="batch")
    return GEAModel.build(config, text, seed=0)


def _batch(model: GEAModel) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng(0)
    size = model.config.backbone.image_size
    sequences, frames = [], []
    for k, instruction in enumerate([SHORT, LONG, SHORT, SHORT, LONG, SHORT]):
        count = 1 + k % 3  # 1-3 frames: rows also differ in their number of frame placeholders
        span = rng.integers(0, 256, (count, size, size, 3), dtype=np.uint8)
        actions = [PROBE_SPEC.text_actions[int(a)] for a in rng.integers(0, len(PROBE_SPEC.text_actions), count)]
        sequences.append(model.example(PROBE_SPEC, instruction, span, actions))
        frames.extend(span)
    return model.collate(sequences, frames)


def _losses_and_grads(model: GEAModel, batch: dict[str, torch.Tensor], grouped: bool):
    model.zero_grad()
    losses, rows = model.token_losses(batch, group_by_length=grouped, group_overhead=0)
    losses.mean().backward()
    grads = {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}
    return losses.detach(), rows, grads


def test_grouped_losses_and_gradients_equal_the_padded_batch() -> None:
    model = _model()
    model.train()  # the "batch" visual-token norm uses the batch's statistics: all frames must go in at once
    batch = _batch(model)
    lengths = batch["attention_mask"].sum(1).tolist()
    assert len(length_groups(lengths, overhead=0)) > 1, "the batch must split, or the test checks nothing"
    plain, plain_rows, plain_grads = _losses_and_grads(model, batch, grouped=False)
    grouped, grouped_rows, grouped_grads = _losses_and_grads(model, batch, grouped=True)
    assert torch.equal(plain_rows, grouped_rows)
    assert torch.allclose(plain, grouped, atol=1e-5, rtol=1e-5)
    assert plain_grads.keys() == grouped_grads.keys()
    vision = [n for n in plain_grads if "vision_tower" in n or "multi_modal_projector" in n]
    assert vision  # the vision side is trained through the grouped forward too
    for name, grad in plain_grads.items():
        assert torch.allclose(grad, grouped_grads[name], atol=1e-5, rtol=1e-4), name


def test_grouping_a_batch_whose_placeholders_and_frames_disagree_is_refused() -> None:
    model = _model()
    batch = _batch(model)
    batch["pixel_values_videos"] = batch["pixel_values_videos"][:-1]
    with pytest.raises(ValueError, match="frames' placeholders"):
        model.token_losses(batch, group_by_length=True, group_overhead=0)
