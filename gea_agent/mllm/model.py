"""The GEA model: a LLaVA-OneVision backbone, its text tokenizer and the multi-embodiment action tokenizer.

Action vocabulary (paper, "GEA Architecture"): continuous actions are ``M`` residual-VQ codes
mapped onto LLM token ids ``action_token_base + code`` (the paper: 30000-30511 of LLaVA-OV's
vocabulary, "the least used tokens"); the tiny configs append the range after their BPE
vocabulary. Discrete actions stay words. A checkpoint directory holds::

    gea.json                 the GEAConfig
    backbone/                LlavaOnevisionForConditionalGeneration.save_pretrained + the text tokenizer
    action_tokenizer/        the residual-VQ tokenizer (safetensors + JSON)

so ``from_pretrained`` loads it like any ``transformers`` checkpoint.
"""

from __future__ import annotations

import copy
import json
import math
import types
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image
from torch import nn

from gea_agent.mllm.config import BackboneConfig, get_backbone_config, llava_onevision_config
from gea_agent.mllm.prompt import IGNORE, PromptBuilder, TokenSequence, check_action_range_free
from gea_agent.mllm.text import load_text_tokenizer, special_ids

FORMAT = "gea-mllm/1"
CONFIG_FILE = "gea.json"
BACKBONE_DIR = "backbone"
ACTION_TOKENIZER_DIR = "action_tokenizer"


@dataclass(frozen=True)
class GEAConfig:
    backbone: BackboneConfig
    context: int = 3  # observations in the model's context (paper, stage 1: c = 3)
    action_token_base: int | None = None  # None: right after the text vocabulary
    image_mean: tuple[float, float, float] = (0.5, 0.5, 0.5)  # SigLIP's normalisation
    image_std: tuple[float, float, float] = (0.5, 0.5, 0.5)
    loss_on: str = "all"  # "all" actions of a span or the "last"
    # What happens to each frame's visual tokens at the projector output, before the LM reads them
    # (see VISUAL_TOKEN_MODES). "none" is LLaVA-OV as published (pretrained checkpoints keep it);
    # models trained from scratch use "center": their tokens are otherwise one shared vector that
    # no RMSNorm in the LM can remove, and the model goes blind (docs/gea.md, "Grounding").
    visual_tokens: str = "none"
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.visual_tokens not in VISUAL_TOKEN_MODES:
            raise ValueError(f"visual_tokens={self.visual_tokens!r}; known: {sorted(VISUAL_TOKEN_MODES)}")

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["format"] = FORMAT
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GEAConfig:
        if data.get("format") != FORMAT:
            raise ValueError(f"a GEA checkpoint config has format {FORMAT!r}, got {data.get('format')!r}")
        data = {k: v for k, v in data.items() if k != "format"}
        data["backbone"] = BackboneConfig.from_dict(data["backbone"])
        data["image_mean"], data["image_std"] = tuple(data["image_mean"]), tuple(data["image_std"])
        return cls(**data)


def _center_frame_tokens(tokens: torch.Tensor) -> torch.Tensor:
    """Subtract each frame's mean token: ``(frames, patches, d)`` -> the same, mean 0 over patches."""
    return tokens - tokens.mean(dim=1, keepdim=True)


def _standardize_frame_tokens(tokens: torch.Tensor) -> torch.Tensor:
    """Centre each frame's tokens, then scale the frame to unit RMS (the LM sees contrast, not level)."""
    centred = _center_frame_tokens(tokens)
    return centred / centred.pow(2).mean(dim=(1, 2), keepdim=True).add(1e-6).sqrt()


MAX_TOKEN_NORM_DOMAINS = 16  # slots for per-domain statistics ("batch_domain")


class VisualTokenNorm(nn.Module):
    """Batch normalisation of the visual tokens over frames *and* patches, per channel (no affine).

    It removes what every token of every frame shares (the background's embedding, the collapse of
    docs/gea.md) like the per-frame modes do, but keeps what distinguishes one frame from another:
    after per-frame centring the mean of a frame's tokens is zero by construction, so an LM whose
    attention starts uniform receives *nothing* from the frame and must first learn to attend to
    the right patch before any gradient tells it what the patch means (a saddle: a real-frame probe
    of the agent's heading stayed at chance for 1,000 updates). Statistics of the batch while
    training with gradients; the running statistics (saved with the checkpoint) otherwise, so
    acting is deterministic and independent of what else is in the batch.

    With per-domain slots (:meth:`add_domains`, mode ``"batch_domain"``) filled by
    :func:`recalibrate_visual_norm`, every frame is normalised by the statistics of its domain (see
    :meth:`domain_of`), in training too: fixed statistics, recomputed at each calibration, never
    those of the batch (a batch holds a few frames of some domains).
    """

    def __init__(self, channels: int, momentum: float = 0.1):
        super().__init__()
        self.norm = nn.BatchNorm1d(channels, affine=False, momentum=momentum)
        self.calibrating = False  # see recalibrate_visual_norm
        self._calibration_domain: int | None = None
        self._domain_sums: dict[int, tuple[torch.Tensor, torch.Tensor, int]] = {}  # sum, sum of squares, count

    # -- per-domain statistics ("batch_domain") ---------------------------------------------------------
    @property
    def has_domains(self) -> bool:
        return hasattr(self, "domain_mean")

    def add_domains(self, count: int = MAX_TOKEN_NORM_DOMAINS) -> None:
        """Slots for ``count`` domains' statistics (unused until :func:`recalibrate_visual_norm` fills them)."""
        if self.has_domains:
            return
        channels, device = self.norm.num_features, self.norm.running_mean.device
        self.register_buffer("domain_mean", torch.zeros(count, channels, device=device))
        self.register_buffer("domain_var", torch.ones(count, channels, device=device))
        self.register_buffer("domain_tokens", torch.zeros(count, dtype=torch.long, device=device))

    def domain_of(self, tokens: torch.Tensor) -> torch.Tensor:
        """``(frames,)``: each frame's domain, the one whose mean token is nearest the frame's mean token
        (distance in units of the shared statistics' std); frames of different domains (a dark grid, a
        white page, a rendered table) lie far apart, so no label has to travel with the pixels."""
        active = self.domain_tokens > 0
        scale = (self.norm.running_var + self.norm.eps).sqrt()
        centre = tokens.mean(dim=1)  # (frames, channels)
        distance = ((centre[:, None] - self.domain_mean[None]) / scale).pow(2).mean(-1)
        return distance.masked_fill(~active, float("inf")).argmin(dim=1)

    @property
    def uses_domains(self) -> bool:
        """Whether frames are normalised per domain (slots exist and a calibration filled some)."""
        return self.has_domains and bool((self.domain_tokens > 0).any())

    def statistics(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The mean and variance that normalise ``(frames, patches, channels)`` tokens at acting time:
        each frame's domain's (broadcast ``(frames, 1, channels)``) or the shared running ones."""
        if not self.uses_domains:
            return self.norm.running_mean, self.norm.running_var
        which = self.domain_of(tokens.detach())
        return self.domain_mean[which][:, None], self.domain_var[which][:, None]

    def _accumulate(self, tokens: torch.Tensor) -> None:
        rows = tokens.detach().reshape(-1, tokens.shape[-1]).double()
        total, squares, count = self._domain_sums.get(self._calibration_domain, (0.0, 0.0, 0))
        self._domain_sums[self._calibration_domain] = (total + rows.sum(0), squares + rows.pow(2).sum(0),
                                                       count + rows.shape[0])

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        if self.calibrating and self._calibration_domain is not None:
            self._accumulate(tokens)
        elif not self.calibrating and self.uses_domains:
            if tokens.dim() != 3:
                raise ValueError(f"per-domain token norm needs (frames, patches, channels) tokens, got "
                                 f"{tuple(tokens.shape)}")
            mean, var = self.statistics(tokens)
            return (tokens - mean) / (var + self.norm.eps).sqrt()
        use_batch = (self.training and torch.is_grad_enabled()) or self.calibrating
        # nn.BatchNorm1d does the statistics (momentum None: its cumulative average, for recalibration);
        # only which statistics to use is decided here, not by the module's own train/eval flag.
        was_training = self.norm.training
        self.norm.train(use_batch)
        try:
            out = self.norm(tokens.reshape(-1, tokens.shape[-1]))
        finally:
            self.norm.train(was_training)
        return out.reshape(tokens.shape)


# name -> the function applied to the projector's output of every frame ("batch": a VisualTokenNorm;
# "batch_center": the VisualTokenNorm, then each frame's mean token subtracted). Why the second
# (docs/gea.md, session 22): the norm's statistics are those of every domain's frames together, so
# a domain whose frames all differ from that mean the same way (MiniWoB's white pages) keeps a
# shared offset: within-frame token cosine 0.90 on MiniWoB. Centring each frame after the norm
# removes it (0.13) and a tap probe then reads a page's rows (0.53 -> 0.96), though on MiniWoB's whole
# data it did not help; the frame summary at the newline token still carries the frame's mean.
# "batch_domain" (session 27): the VisualTokenNorm with statistics per domain (the datasets of the
# fine-tune), each frame normalised by those of the domain whose mean token is nearest its own. The
# shared statistics leave MiniWoB's acting frames 1.0 std off the norm's mean and spread over 0.4 of its
# std (BabyAI: 0.74 and 0.91; `benchmarks/gea_grounding.py` prints it); per-domain statistics centre and
# scale every domain alike without centring each frame (its mean stays, unlike "batch_center").
VISUAL_TOKEN_MODES = {"none": None, "center": _center_frame_tokens, "standardize": _standardize_frame_tokens,
                      "batch": VisualTokenNorm, "batch_center": VisualTokenNorm, "batch_domain": VisualTokenNorm}
# the modes with a VisualTokenNorm (its statistics saved and calibrated)
NORMED_MODES = ("batch", "batch_center", "batch_domain")
TOKEN_NORM = "gea_token_norm"  # the VisualTokenNorm's attribute name on the projector (and in the weights)


@torch.no_grad()
def recalibrate_visual_norm(model: nn.Module, pixel_batches: Sequence[torch.Tensor],
                            domains: Sequence[int] | None = None) -> bool:
    """Replace a :class:`VisualTokenNorm`'s running statistics by their exact average over
    ``pixel_batches`` (``(frames, 3, S, S)`` each) at the current weights ("precise BN").

    The running averages lag behind weights that are still moving; a checkpoint saved mid-training
    would otherwise act with statistics of earlier weights. Returns False when there is no norm.
    ``domains`` (one index per batch, for a norm with per-domain slots, "batch_domain"): also each
    domain's exact mean and variance over its batches' tokens; the slots of domains not given are
    emptied, so statistics of an earlier fine-tune's data do not linger.
    """
    backbone = getattr(model, "backbone", model)
    norm = getattr(backbone.model.multi_modal_projector, TOKEN_NORM, None)
    if norm is None:
        return False
    if domains is not None and len(domains) != len(pixel_batches):
        raise ValueError(f"{len(domains)} domain indices for {len(pixel_batches)} batches")
    per_domain = domains is not None and norm.has_domains
    if per_domain and domains and max(domains) >= len(norm.domain_tokens):
        raise ValueError(f"domain index {max(domains)}: the norm has {len(norm.domain_tokens)} slots")
    momentum = norm.norm.momentum
    norm.norm.reset_running_stats()
    norm.norm.momentum = None  # a cumulative average over the batches below
    norm.calibrating = True
    norm._domain_sums = {}
    try:
        dtype = next(backbone.parameters()).dtype
        device = norm.norm.running_mean.device
        for k, pixels in enumerate(pixel_batches):
            norm._calibration_domain = int(domains[k]) if per_domain else None  # its tokens summed in its slot
            backbone.model.get_video_features(pixels[:, None].to(device, dtype))
    finally:
        norm.calibrating = False
        norm._calibration_domain = None
        norm.norm.momentum = momentum
    if per_domain:
        norm.domain_tokens.zero_()
        for slot, (total, squares, count) in norm._domain_sums.items():
            mean = total / count
            norm.domain_mean[slot] = mean.to(norm.domain_mean.dtype)
            norm.domain_var[slot] = (squares / count - mean.pow(2)).clamp_min(0).to(norm.domain_var.dtype)
            norm.domain_tokens[slot] = count
        norm._domain_sums = {}
    return True


def apply_visual_token_mode(backbone: nn.Module, mode: str) -> None:
    """Hook ``mode`` onto the backbone's multimodal projector (a hook, so the weights' names do not change).

    The projector maps every patch of a frame, ``(frames, patches, vision_d) -> (frames, patches, d)``,
    before LLaVA-OV pools the patches and appends the newline embedding; a per-frame statistic
    there is exactly "per frame". Idempotent: a previous hook of this function is replaced, and an
    existing :class:`VisualTokenNorm` (with its statistics) is kept.
    """
    projector = backbone.model.multi_modal_projector
    for handle in getattr(projector, "_gea_visual_hooks", []):
        handle.remove()
    projector._gea_visual_hooks = []
    transform = VISUAL_TOKEN_MODES[mode]
    if transform is VisualTokenNorm:
        if not isinstance(getattr(projector, TOKEN_NORM, None), VisualTokenNorm):
            weight = projector.linear_2.weight
            norm = VisualTokenNorm(backbone.config.text_config.hidden_size).to(weight.device, weight.dtype)
            projector.add_module(TOKEN_NORM, norm)
        norm = getattr(projector, TOKEN_NORM)
        if mode == "batch_domain":
            norm.add_domains()
        transform = norm if mode != "batch_center" else (lambda tokens: _center_frame_tokens(norm(tokens)))
    elif hasattr(projector, TOKEN_NORM):
        delattr(projector, TOKEN_NORM)
    if transform is not None:
        handle = projector.register_forward_hook(lambda _module, _inputs, output: transform(output))
        projector._gea_visual_hooks.append(handle)


class ConvStem(nn.Module):
    """SigLIP's patch embedding, then two residual 3x3 convolutions over the patch grid.

    A drop-in for ``SiglipVisionEmbeddings.patch_embedding`` (same input and output shapes). The
    convolutions give each patch token its neighbourhood before any attention, the inductive bias
    of the CNN policies that learn grid worlds from pixels (``gea_agent.baselines.networks.PatchCNN``).
    """

    def __init__(self, patch_embedding: nn.Conv2d):
        super().__init__()
        hidden = patch_embedding.out_channels
        self.patch = patch_embedding
        self.norm = nn.GroupNorm(1, hidden)  # a LayerNorm over channels of each image
        self.conv1 = nn.Conv2d(hidden, hidden, 3, padding=1)
        self.conv2 = nn.Conv2d(hidden, hidden, 3, padding=1)

    @property
    def weight(self) -> torch.Tensor:  # SiglipVisionEmbeddings reads the embedding's dtype from here
        return self.patch.weight

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        x = self.patch(pixels)
        x = x + self.conv1(nn.functional.gelu(self.norm(x)))
        return x + self.conv2(nn.functional.gelu(x))


def apply_vision_stem(backbone: nn.Module, stem: str) -> None:
    """Replace the vision tower's patch embedding by ``stem`` ("patch": keep it; "conv": :class:`ConvStem`)."""
    embeddings = backbone.model.vision_tower.embeddings
    if stem == "conv" and not isinstance(embeddings.patch_embedding, ConvStem):
        embeddings.patch_embedding = ConvStem(embeddings.patch_embedding)
    elif stem not in ("patch", "conv"):
        raise ValueError(f"vision_stem={stem!r}; known: 'patch', 'conv'")


def small_frame_cnn(outputs: int, grid: int = 8) -> nn.Sequential:
    """8x8/8 conv, 3x3 conv, average pool to ``grid`` x ``grid``, flatten, MLP: the reference CNN of the
    probes and the :class:`FrameSummary`'s network (the pool is the identity on 64-px frames)."""
    return nn.Sequential(nn.Conv2d(3, 32, 8, 8), nn.ReLU(), nn.Conv2d(32, 64, 3, padding=1), nn.ReLU(),
                         nn.AdaptiveAvgPool2d(grid), nn.Flatten(), nn.Linear(64 * grid * grid, 128), nn.ReLU(),
                         nn.Linear(128, outputs))


class FrameSummary(nn.Module):
    """A small CNN over a frame's pixels in [0, 1]; its vector is added to the frame's newline token.

    Why (docs/gea.md, "A third defect"): a from-scratch GEA reads *what* is in a frame from its patch
    tokens (the agent's heading: 1.000 on a probe) but does not learn *relations between places*
    ("the ball is left of where the agent faces") from them in 1,500 updates, where a small CNN
    needs ~400. The CNN's vector does carry the relation into the LM -- but only on [0, 1] pixels:
    on SigLIP's [-1, 1] the black background is a large constant input to every convolution window
    and the frame-specific part of the vector is ~0.2% of it (benchmarks/gea_relation_bisect.py:
    0.41-0.51 vs 0.775 held-out). The architecture is the probes' reference CNN
    (:func:`small_frame_cnn`), whose average pool keeps its linear layer small at any image size.
    """

    def __init__(self, hidden: int, image_mean: Sequence[float], image_std: Sequence[float], grid: int = 8):
        super().__init__()
        self.net = small_frame_cnn(hidden, grid)
        # The model's pixels are normalised with the image mean/std; undo it (not saved: from the config).
        self.register_buffer("mean", torch.tensor(image_mean, dtype=torch.float32).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(image_std, dtype=torch.float32).view(1, 3, 1, 1), persistent=False)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        """``(N, 3, S, S)`` normalised pixels -> ``(N, hidden)``."""
        return self.net(pixels * self.std.to(pixels.dtype) + self.mean.to(pixels.dtype))


# The fixed cost of one more LM forward, in padded tokens (tiny model, 1 CPU thread:
# benchmarks/gea_sft_throughput.py); only decides where length_groups splits a batch.
GROUP_OVERHEAD_TOKENS = 32


def length_groups(lengths: Sequence[int], overhead: int = GROUP_OVERHEAD_TOKENS) -> list[list[int]]:
    """Rows of a batch split into groups of similar length, at the least padded cost.

    The cost of a group is ``rows x its longest row + overhead``: the tokens it pads to plus a
    per-forward charge, so a split pays only where it saves more padding than the extra forward
    costs. Rows sorted by length, the best partition into contiguous runs is an O(n^2) dynamic
    programme. Each group lists row indices in increasing order; groups go from short to long.
    """
    order = sorted(range(len(lengths)), key=lambda r: (lengths[r], r))
    sizes = [lengths[r] for r in order]
    n = len(sizes)
    best = [0.0] + [math.inf] * n  # best[j]: cost of rows order[:j]
    cut = [0] * (n + 1)
    for j in range(1, n + 1):
        for i in range(j):
            cost = best[i] + (j - i) * sizes[j - 1] + overhead
            if cost < best[j]:
                best[j], cut[j] = cost, i
    groups, j = [], n
    while j > 0:
        groups.append(sorted(order[cut[j]:j]))
        j = cut[j]
    return groups[::-1]


FRAME_SUMMARY = "gea_frame_summary"  # the FrameSummary's attribute name on the LLaVA-OV model (and in the weights)


def _video_features_with_summary(core: nn.Module, pixel_values_videos: torch.Tensor, *args: Any,
                                 **kwargs: Any) -> Any:
    """LLaVA-OV's ``get_video_features``, then the frame's :class:`FrameSummary` added to its newline token."""
    videos, frames = pixel_values_videos.shape[:2]
    if frames != 1:
        raise ValueError(f"a frame summary needs one-frame videos (GEA's layout, one newline per frame); got {frames} "
                         "frames per video: pass pixels as (frames, 1, 3, S, S)")
    outputs = type(core).get_video_features(core, pixel_values_videos, *args, **kwargs)
    summary = getattr(core, FRAME_SUMMARY)(pixel_values_videos[:, 0])
    pooled = outputs.pooler_output
    outputs.pooler_output = torch.cat([pooled[:, :-1], pooled[:, -1:] + summary[:, None].to(pooled.dtype)], 1)
    return outputs


def apply_frame_summary(backbone: nn.Module, mode: str, image_mean: Sequence[float] = (0.5, 0.5, 0.5),
                        image_std: Sequence[float] = (0.5, 0.5, 0.5)) -> None:
    """Give the backbone a :class:`FrameSummary` ("cnn") or none ("none"). Idempotent; an existing one is kept.

    ``get_video_features`` is overridden on the instance (not the class): the forward pass, the
    policy's prefill and the probes all call it, and the weights keep transformers' names.
    """
    core = backbone.model
    if mode == "none":
        core.__dict__.pop("get_video_features", None)
        if hasattr(core, FRAME_SUMMARY):
            delattr(core, FRAME_SUMMARY)
        return
    if mode != "cnn":
        raise ValueError(f"frame_summary={mode!r}; known: 'none', 'cnn'")
    if not isinstance(getattr(core, FRAME_SUMMARY, None), FrameSummary):
        weight = core.multi_modal_projector.linear_2.weight
        summary = FrameSummary(backbone.config.text_config.hidden_size, image_mean, image_std)
        core.add_module(FRAME_SUMMARY, summary.to(weight.device, weight.dtype))
    core.get_video_features = types.MethodType(_video_features_with_summary, core)


def _load_with_extras(path: Path, stem: str, visual_tokens: str, dtype: torch.dtype, frame_summary: str = "none",
                      image_mean: Sequence[float] = (0.5, 0.5, 0.5),
                      image_std: Sequence[float] = (0.5, 0.5, 0.5)) -> nn.Module:
    """A saved backbone with modules transformers does not know (a conv stem, a VisualTokenNorm):
    load the rest with ``from_pretrained``, add the modules, then load their weights and statistics."""
    from safetensors.torch import load_file
    from transformers import LlavaOnevisionForConditionalGeneration
    from transformers.utils import logging

    verbosity = logging.get_verbosity()
    logging.set_verbosity_error()  # the extra weights are "unexpected" to transformers; they are loaded below
    try:
        backbone = LlavaOnevisionForConditionalGeneration.from_pretrained(str(path), dtype=dtype)
    finally:
        logging.set_verbosity(verbosity)
    apply_vision_stem(backbone, stem)
    apply_visual_token_mode(backbone, visual_tokens)
    apply_frame_summary(backbone, frame_summary, image_mean, image_std)
    saved: dict[str, torch.Tensor] = {}
    for shard in sorted(path.glob("*.safetensors")):
        saved.update(load_file(str(shard)))
    extras = {"embeddings.patch_embedding.": backbone.model.vision_tower.embeddings.patch_embedding}
    if visual_tokens in NORMED_MODES:
        extras[f"multi_modal_projector.{TOKEN_NORM}."] = getattr(backbone.model.multi_modal_projector, TOKEN_NORM)
    if frame_summary != "none":
        extras[f"{FRAME_SUMMARY}."] = getattr(backbone.model, FRAME_SUMMARY)
    for marker, module in extras.items():
        if marker.startswith("embeddings.") and stem == "patch":
            continue  # transformers loaded SigLIP's own patch embedding
        state = {k.split(marker, 1)[1]: v for k, v in saved.items() if marker in k}
        module.load_state_dict(state, strict=True)
    return backbone.to(dtype)


def _quiet_transformers() -> None:
    """No per-file progress bars when a checkpoint of a few MB is read or written (they flood logs)."""
    from transformers.utils import logging

    logging.disable_progress_bar()


def rebased(action_tokenizer: Any, base: int) -> Any:
    """A view of ``action_tokenizer`` whose codes map to LLM ids from ``base`` (weights shared)."""
    view = copy.copy(action_tokenizer)
    view.config = replace(action_tokenizer.config, token_base=int(base))
    return view


class GEAModel(nn.Module):
    """Backbone + tokenizers; :meth:`loss` for SFT, :class:`~gea_agent.mllm.policy.GEAPolicy` for acting."""

    def __init__(self, backbone: nn.Module, text_tokenizer: Any, action_tokenizer: Any | None, config: GEAConfig):
        super().__init__()
        self.backbone = backbone
        self.text_tokenizer = text_tokenizer
        self.config = config
        apply_visual_token_mode(backbone, config.visual_tokens)
        apply_frame_summary(backbone, config.backbone.frame_summary, config.image_mean, config.image_std)
        ids = special_ids(text_tokenizer)
        self.pad_id, self.eos_id, self.video_id = ids["pad"], ids["eos"], ids["video"]
        base = config.action_token_base if config.action_token_base is not None else len(text_tokenizer)
        self.action_tokenizer = rebased(action_tokenizer, base) if action_tokenizer is not None else None
        vocab = backbone.config.text_config.vocab_size
        if self.action_tokenizer is not None and self.action_tokenizer.vocab_range.stop > vocab:
            raise ValueError(f"action ids {self.action_tokenizer.vocab_range} exceed the LLM vocabulary ({vocab})")
        self.prompts = PromptBuilder(text_tokenizer, self.action_tokenizer, config.backbone.tokens_per_frame,
                                     self.video_id, self.eos_id)

    # -- construction and persistence --------------------------------------------------------------
    @classmethod
    def build(cls, config: GEAConfig, text_tokenizer: Any, action_tokenizer: Any | None = None, seed: int = 0,
              check_texts: Sequence[str] = ()) -> GEAModel:
        """A randomly initialised model of ``config.backbone``'s size (the tiny configs train from scratch)."""
        from transformers import LlavaOnevisionForConditionalGeneration

        base = config.action_token_base if config.action_token_base is not None else len(text_tokenizer)
        needed = len(text_tokenizer)
        if action_tokenizer is not None:
            action_range = rebased(action_tokenizer, base).vocab_range
            needed = max(needed, action_range.stop)
            check_action_range_free(text_tokenizer, check_texts, action_range)
        vocab = -(-needed // 64) * 64  # a multiple of 64, friendlier to matmul kernels
        ids = special_ids(text_tokenizer)
        torch.manual_seed(seed)
        hf_config = llava_onevision_config(config.backbone, vocab, ids["video"], ids["image"], ids["pad"])
        backbone = LlavaOnevisionForConditionalGeneration(hf_config)
        apply_vision_stem(backbone, config.backbone.vision_stem)
        return cls(backbone, text_tokenizer, action_tokenizer, replace(config, action_token_base=base))

    @classmethod
    def from_backbone(cls, path: str | Path, action_tokenizer: Any | None, action_token_base: int = 30_000,
                      context: int = 3, check_texts: Sequence[str] = (),
                      dtype: torch.dtype = torch.float32) -> GEAModel:
        """A pretrained LLaVA-OneVision checkpoint from a local directory (e.g. llava-onevision-qwen2-0.5b-ov-hf)."""
        from transformers import LlavaOnevisionForConditionalGeneration

        backbone = LlavaOnevisionForConditionalGeneration.from_pretrained(str(path), dtype=dtype)
        text_tokenizer = load_text_tokenizer(path)
        vision, text = backbone.config.vision_config, backbone.config.text_config
        size = BackboneConfig(name=f"pretrained:{Path(path).name}", image_size=vision.image_size,
                              patch_size=vision.patch_size, vision_hidden=vision.hidden_size,
                              vision_layers=vision.num_hidden_layers, vision_heads=vision.num_attention_heads,
                              vision_intermediate=vision.intermediate_size, text_hidden=text.hidden_size,
                              text_layers=text.num_hidden_layers, text_heads=text.num_attention_heads,
                              text_kv_heads=text.num_key_value_heads, text_intermediate=text.intermediate_size,
                              max_position_embeddings=text.max_position_embeddings,
                              tie_word_embeddings=bool(text.tie_word_embeddings))
        if action_tokenizer is not None:
            action_range = rebased(action_tokenizer, action_token_base).vocab_range
            check_action_range_free(text_tokenizer, check_texts, action_range)
        config = GEAConfig(backbone=size, context=context, action_token_base=action_token_base)
        return cls(backbone, text_tokenizer, action_tokenizer, config)

    def with_action_tokenizer(self, action_tokenizer: Any, check_texts: Sequence[str] = ()) -> GEAModel:
        """This model (its weights, shared) given an action tokenizer it lacks, so it can learn a continuous domain,
        or one that extends its own with other datasets' statistics (:func:`gea_agent.tokenizer.extend.extends`).

        The codes take the ids just after the text vocabulary, as :meth:`build` places them; the
        embedding (tied or not) grows where they do not fit, and the new rows train from transformers'
        initialisation. A warm start: e.g. the BabyAI-only ``gea:babyai`` fine-tuned on BabyAI +
        Meta-World (``gea-sft --init babyai --action-tokenizer DIR``).
        """
        if self.action_tokenizer is not None:
            from gea_agent.tokenizer.extend import extends

            difference = extends(action_tokenizer, self.action_tokenizer)
            if difference is not None:
                raise ValueError("the model already has an action tokenizer and the new one does not extend it "
                                 f"({difference}); its codes are part of what the model learned")
            return GEAModel(self.backbone, self.text_tokenizer, action_tokenizer, self.config)  # rebased there
        base = len(self.text_tokenizer)
        action_range = rebased(action_tokenizer, base).vocab_range
        check_action_range_free(self.text_tokenizer, check_texts, action_range)
        if action_range.stop > self.backbone.config.text_config.vocab_size:
            self.backbone.resize_token_embeddings(-(-action_range.stop // 64) * 64)
        return GEAModel(self.backbone, self.text_tokenizer, action_tokenizer,
                        replace(self.config, action_token_base=base))

    def save(self, directory: str | Path, dtype: torch.dtype | None = None) -> Path:
        """Write the checkpoint (``dtype``: store the backbone's weights in it, e.g. ``torch.bfloat16``)."""
        _quiet_transformers()
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        backbone = self.backbone
        if dtype is not None and dtype != next(backbone.parameters()).dtype:
            backbone = copy.deepcopy(backbone).to(dtype)
        backbone.save_pretrained(str(directory / BACKBONE_DIR))
        self.text_tokenizer.save_pretrained(str(directory / BACKBONE_DIR))
        if self.action_tokenizer is not None:
            self.action_tokenizer.save(directory / ACTION_TOKENIZER_DIR)
        (directory / CONFIG_FILE).write_text(json.dumps(self.config.to_dict(), indent=1, sort_keys=True))
        return directory

    @classmethod
    def load(cls, directory: str | Path, dtype: torch.dtype = torch.float32) -> GEAModel:
        from transformers import LlavaOnevisionForConditionalGeneration

        from gea_agent.tokenizer import ActionTokenizer

        _quiet_transformers()
        directory = Path(directory)
        if not (directory / CONFIG_FILE).is_file():
            raise FileNotFoundError(f"{directory} is not a GEA checkpoint (no {CONFIG_FILE})")
        config = GEAConfig.from_dict(json.loads((directory / CONFIG_FILE).read_text()))
        size = config.backbone
        if size.vision_stem == "patch" and config.visual_tokens not in NORMED_MODES and size.frame_summary == "none":
            backbone = LlavaOnevisionForConditionalGeneration.from_pretrained(str(directory / BACKBONE_DIR),
                                                                              dtype=dtype)
        else:  # modules transformers does not know: build the architecture, then load every weight
            backbone = _load_with_extras(directory / BACKBONE_DIR, size.vision_stem, config.visual_tokens, dtype,
                                         size.frame_summary, config.image_mean, config.image_std)
        text_tokenizer = load_text_tokenizer(directory / BACKBONE_DIR)
        action_dir = directory / ACTION_TOKENIZER_DIR
        action_tokenizer = ActionTokenizer.load(action_dir) if action_dir.is_dir() else None
        return cls(backbone, text_tokenizer, action_tokenizer, config)

    @staticmethod
    def build_config(name: str, vision_stem: str | None = None, frame_summary: str | None = None,
                     **changes: Any) -> GEAConfig:
        backbone = get_backbone_config(name).with_(vision_stem=vision_stem, frame_summary=frame_summary)
        return GEAConfig(backbone=backbone, **changes)

    # -- inputs --------------------------------------------------------------------------------------
    @property
    def device(self) -> torch.device:
        return next(self.backbone.parameters()).device

    def pixels(self, frames: Sequence[np.ndarray] | np.ndarray) -> torch.Tensor:
        """uint8 ``(H, W, 3)`` frames -> ``(N, 1, 3, S, S)`` normalised one-frame "videos"."""
        size = self.config.backbone.image_size
        mean = np.asarray(self.config.image_mean, np.float32)
        std = np.asarray(self.config.image_std, np.float32)
        out = np.empty((len(frames), 1, 3, size, size), np.float32)
        for k, frame in enumerate(frames):
            frame = np.asarray(frame)
            if frame.shape[:2] != (size, size):
                frame = np.asarray(Image.fromarray(frame).resize((size, size), Image.BILINEAR))
            out[k, 0] = ((frame.astype(np.float32) / 255.0 - mean) / std).transpose(2, 0, 1)
        return torch.from_numpy(out)

    def collate(self, sequences: Sequence[TokenSequence], frames: Sequence[np.ndarray | torch.Tensor],
                pad_left: bool = False) -> dict[str, torch.Tensor]:
        """Pad ``sequences`` into a batch; ``frames`` are all their frames in order (arrays or :meth:`pixels`)."""
        length = max(len(s.input_ids) for s in sequences)
        ids = torch.full((len(sequences), length), self.pad_id, dtype=torch.long)
        labels = torch.full_like(ids, IGNORE)
        mask = torch.zeros_like(ids)
        for row, seq in enumerate(sequences):
            n = len(seq.input_ids)
            cols = slice(length - n, length) if pad_left else slice(0, n)
            ids[row, cols] = torch.tensor(seq.input_ids)
            labels[row, cols] = torch.tensor(seq.labels)
            mask[row, cols] = 1
        pixels = [f if isinstance(f, torch.Tensor) else self.pixels([f])[0] for f in frames]
        batch = dict(input_ids=ids, labels=labels, attention_mask=mask,
                     position_ids=(mask.cumsum(1) - 1).clamp(min=0))
        if pixels:
            batch["pixel_values_videos"] = torch.stack(pixels)
        return batch

    def example(self, spec: Any, instruction: str, frames: np.ndarray, actions: Any) -> TokenSequence:
        return self.prompts.build(spec, instruction, len(frames), actions, loss_on=self.config.loss_on)

    # -- training --------------------------------------------------------------------------------------
    def hidden_states(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        inputs = {k: v.to(self.device) for k, v in batch.items() if k != "labels"}
        if "pixel_values_videos" in inputs:
            inputs["pixel_values_videos"] = inputs["pixel_values_videos"].to(next(self.backbone.parameters()).dtype)
        return self.backbone.model(**inputs).last_hidden_state

    def token_losses(self, batch: dict[str, torch.Tensor], group_by_length: bool = False,
                     group_overhead: int = GROUP_OVERHEAD_TOKENS) -> tuple[torch.Tensor, torch.Tensor]:
        """Cross-entropy of every supervised (action) token and the batch row it belongs to.

        Logits are computed only where there is a label: the LM head over the whole vocabulary at
        every position would cost ~4x the rest of a tiny model's step.

        ``group_by_length``: run the LM over groups of rows of similar length (:func:`length_groups`),
        each padded only to its own longest row, instead of the whole batch padded to the longest
        (a 500-token LangR prompt makes a batch of 70-token BabyAI rows cost 7x). The vision tower and
        projector still see all frames at once, so a "batch" visual-token norm keeps the whole batch's
        statistics; right padding under a causal mask leaves every real token's output as it was, so
        the losses are the ungrouped ones up to float rounding (tests/test_gea_sft_grouping.py), in the
        same order.
        """
        lengths = batch["attention_mask"].sum(1).tolist()
        groups = length_groups(lengths, group_overhead) if group_by_length else [list(range(len(lengths)))]
        if len(groups) == 1:
            return self._losses_at(self.hidden_states(batch), batch["labels"])
        from transformers.modeling_outputs import BaseModelOutputWithPooling

        pooled = frames_per_row = None
        if "pixel_values_videos" in batch:
            pixels = batch["pixel_values_videos"].to(self.device, next(self.backbone.parameters()).dtype)
            pooled = self.backbone.model.get_video_features(pixels, return_dict=True).pooler_output
            video = (batch["input_ids"] == self.prompts.video_id).sum(1)
            frames_per_row = (video // self.prompts.tokens_per_frame).tolist()
            if sum(frames_per_row) != len(pooled):
                raise ValueError(f"the batch's rows hold {sum(frames_per_row)} frames' placeholders, its pixels "
                                 f"{len(pooled)} frames")
        first_frame = np.concatenate([[0], np.cumsum(frames_per_row)]) if frames_per_row else None
        all_losses, all_rows = [], []
        for group in groups:
            width = max(lengths[r] for r in group)
            index = torch.tensor(group)
            inputs = {k: batch[k][index, :width].to(self.device)
                      for k in ("input_ids", "attention_mask", "position_ids")}
            if pooled is not None:
                frames = torch.cat([torch.arange(first_frame[r], first_frame[r + 1]) for r in group])
                inputs["mm_encoder_outputs"] = {"video": BaseModelOutputWithPooling(pooler_output=pooled[frames])}
            losses, rows = self._losses_at(self.backbone.model(**inputs).last_hidden_state,
                                           batch["labels"][index, :width])
            all_losses.append(losses)
            all_rows.append(index.to(rows.device)[rows])
        losses, rows = torch.cat(all_losses), torch.cat(all_rows)
        order = torch.sort(rows, stable=True).indices  # row-major, as the ungrouped batch gives them
        return losses[order], rows[order]

    def _losses_at(self, hidden: torch.Tensor, labels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        hidden = hidden[:, :-1]
        targets = labels[:, 1:].to(hidden.device)
        where = targets != IGNORE
        logits = self.backbone.lm_head(hidden[where]).float()
        losses = nn.functional.cross_entropy(logits, targets[where], reduction="none")
        rows = torch.nonzero(where, as_tuple=True)[0]
        return losses, rows

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        losses, _ = self.token_losses(batch)
        return losses.mean()
