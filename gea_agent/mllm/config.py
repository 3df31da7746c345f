"""Configurations of the GEA MLLM: a LLaVA-OneVision backbone (SigLIP vision tower + Qwen2 LM).

``llava-ov-0.5b`` is the architecture of ``llava-hf/llava-onevision-qwen2-0.5b-ov-hf`` (SigLIP-so400m
at 384 px, Qwen2-0.5B), the paper's "LLaVA-OV small" ablation model; real weights come from a
local directory (:func:`gea_agent.mllm.model.GEAModel.from_backbone`). ``tiny`` and ``test`` are the
same classes at sizes that train on a 2-core CPU. Images always take the paper's "video" path of
LLaVA-OV: no AnyRes, patch features bilinearly pooled to half resolution per side, one newline
embedding after each frame, so a frame costs ``ceil(p/2)^2 + 1`` tokens for ``p x p`` patches (the
paper's 196 = 14 x 14 at 384 px / 14 px patches, plus the newline).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any


@dataclass(frozen=True)
class BackboneConfig:
    name: str
    image_size: int = 64
    patch_size: int = 8
    vision_hidden: int = 64
    vision_layers: int = 2
    vision_heads: int = 2
    vision_intermediate: int = 128
    text_hidden: int = 128
    text_layers: int = 2
    text_heads: int = 4
    text_kv_heads: int = 2
    text_intermediate: int = 256
    max_position_embeddings: int = 2048
    tie_word_embeddings: bool = True
    # "patch": SigLIP's linear patch embedding (LLaVA-OV as published). "conv": that embedding
    # followed by two 3x3 convolutions over the patch grid, so each patch token also sees its
    # 5x5-patch neighbourhood (a grid world's tile and the tiles around it), for from-scratch
    # models (gea_agent.mllm.model.ConvStem).
    vision_stem: str = "patch"
    # "none": the frame reaches the LM only through its patch tokens (LLaVA-OV as published).
    # "cnn": a small CNN reads the frame's [0, 1] pixels and its vector is added to the frame's
    # newline token, the position next to the one that predicts the action (from-scratch models:
    # their LM does not learn relations between patches, such as "the ball is left of the agent",
    # from the patch tokens alone; docs/gea.md "A third defect"; gea_agent.mllm.model.FrameSummary).
    frame_summary: str = "none"

    @property
    def tokens_per_frame(self) -> int:
        side = math.ceil(self.image_size // self.patch_size / 2)
        return side * side + 1

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BackboneConfig:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})

    def with_(self, **changes: Any) -> BackboneConfig:
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


TEST = BackboneConfig(name="test", image_size=32, patch_size=8, vision_hidden=32, vision_layers=1, vision_heads=2,
                      vision_intermediate=64, text_hidden=64, text_layers=2, text_heads=2, text_kv_heads=1,
                      text_intermediate=128)
TINY = BackboneConfig(name="tiny")
# Wider and deeper than tiny (~4M parameters), still trainable on a CPU in hours: the size of the
# shipped generalist (docs/gea.md).
SMALL = BackboneConfig(name="small", vision_hidden=128, vision_layers=3, vision_heads=4, vision_intermediate=256,
                       text_hidden=256, text_layers=4, text_heads=4, text_kv_heads=2, text_intermediate=512)
# llava-onevision-qwen2-0.5b-ov: SigLIP-so400m-patch14-384 and Qwen2-0.5B (random weights here; real
# ones only from a local checkpoint directory).
LLAVA_OV_05B = BackboneConfig(name="llava-ov-0.5b", image_size=384, patch_size=14, vision_hidden=1152,
                              vision_layers=26, vision_heads=16, vision_intermediate=4304, text_hidden=896,
                              text_layers=24, text_heads=14, text_kv_heads=2, text_intermediate=4864,
                              max_position_embeddings=32768, tie_word_embeddings=True)
CONFIGS = {c.name: c for c in (TEST, TINY, SMALL, LLAVA_OV_05B)}


def get_backbone_config(name: str) -> BackboneConfig:
    if name not in CONFIGS:
        raise KeyError(f"unknown backbone config {name!r}; known: {sorted(CONFIGS)}")
    return CONFIGS[name]


def llava_onevision_config(config: BackboneConfig, vocab_size: int, video_token_id: int, image_token_id: int,
                           pad_token_id: int | None = None) -> Any:
    """The ``transformers`` configuration of a LLaVA-OneVision model of this size."""
    from transformers import LlavaOnevisionConfig, Qwen2Config, SiglipVisionConfig

    vision = SiglipVisionConfig(hidden_size=config.vision_hidden, intermediate_size=config.vision_intermediate,
                                num_hidden_layers=config.vision_layers, num_attention_heads=config.vision_heads,
                                image_size=config.image_size, patch_size=config.patch_size, vision_use_head=False)
    text = Qwen2Config(vocab_size=vocab_size, hidden_size=config.text_hidden,
                       intermediate_size=config.text_intermediate,
                       num_hidden_layers=config.text_layers, num_attention_heads=config.text_heads,
                       num_key_value_heads=config.text_kv_heads, max_position_embeddings=config.max_position_embeddings,
                       tie_word_embeddings=config.tie_word_embeddings, pad_token_id=pad_token_id)
    return LlavaOnevisionConfig(vision_config=vision, text_config=text, video_token_index=video_token_id,
                                image_token_index=image_token_id, vision_feature_select_strategy="full",
                                vision_feature_layer=-1, tie_word_embeddings=config.tie_word_embeddings,
                                image_grid_pinpoints=[[config.image_size, config.image_size]])
