"""Grow a trained GEA model without changing what it computes: more layers, wider MLPs.

A fine-tune that adds a domain to a small model (MiniWoB to the tiny generalist) costs the domains it
already had (docs/gea.md, sessions 24-27): the new domain's updates take over weights the old ones
used. More capacity is one answer; training a larger model from scratch is another ~5 hours of CPU.
Growing is the cheap way (Net2Net, Chen et al. 2016; zero-initialised residual branches as in
Goyal et al. 2017's "zero gamma"): every added piece writes into the residual stream through a
projection that starts at zero, so the grown model's outputs equal the checkpoint's at step 0 and
the new capacity is learned from there.

- ``text_layers`` / ``vision_layers``: Qwen2 / SigLIP layers appended after the last one, their
  attention output projection and MLP down-projection zero (the layer is the identity).
- ``text_intermediate`` / ``vision_intermediate``: MLP units added to every layer, their input
  weights drawn like transformers' initialisation and their output weights zero.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import torch
from torch import nn

GROWABLE = ("text_layers", "text_intermediate", "vision_layers", "vision_intermediate")


def parse_growth(spec: str) -> dict[str, int]:
    """``"text_layers=4,text_intermediate=512"`` -> ``{"text_layers": 4, "text_intermediate": 512}``."""
    sizes: dict[str, int] = {}
    for item in filter(None, (part.strip() for part in spec.split(","))):
        name, sep, value = item.partition("=")
        if not sep or name not in GROWABLE:
            raise ValueError(f"growth {item!r}: expected NAME=SIZE with NAME one of {', '.join(GROWABLE)} "
                             "(e.g. text_layers=4,text_intermediate=512)")
        try:
            sizes[name] = int(value)
        except ValueError:
            raise ValueError(f"growth {item!r}: SIZE must be an integer") from None
    if not sizes:
        raise ValueError(f"growth {spec!r} names no size; e.g. text_layers=4,text_intermediate=512")
    return sizes


def _init_linear(linear: nn.Linear, std: float, generator: torch.Generator) -> None:
    nn.init.normal_(linear.weight, std=std, generator=generator)
    if linear.bias is not None:
        nn.init.zeros_(linear.bias)


def _zero(linear: nn.Linear) -> None:
    nn.init.zeros_(linear.weight)
    if linear.bias is not None:
        nn.init.zeros_(linear.bias)


def _wider_out(linear: nn.Linear, size: int, std: float, generator: torch.Generator) -> nn.Linear:
    """``linear`` with ``size`` outputs: its own rows first, new rows drawn with ``std``."""
    grown = nn.Linear(linear.in_features, size, bias=linear.bias is not None)
    grown.to(linear.weight.device, linear.weight.dtype)
    _init_linear(grown, std, generator)
    with torch.no_grad():
        grown.weight[: linear.out_features] = linear.weight
        if linear.bias is not None:
            grown.bias[: linear.out_features] = linear.bias
    return grown


def _wider_in(linear: nn.Linear, size: int) -> nn.Linear:
    """``linear`` reading ``size`` inputs: its own columns first, the new columns zero."""
    grown = nn.Linear(size, linear.out_features, bias=linear.bias is not None)
    grown.to(linear.weight.device, linear.weight.dtype)
    with torch.no_grad():
        grown.weight.zero_()
        grown.weight[:, : linear.in_features] = linear.weight
        if linear.bias is not None:
            grown.bias.copy_(linear.bias)
    return grown


def _hooked_like(layer: nn.Module, existing: nn.Module) -> nn.Module:
    """``layer`` with the forward hooks of ``existing``: transformers installs its output-capturing hooks (the
    vision tower's hidden states LLaVA-OV selects) once, at a model's first forward, so a layer appended to a
    model that has run would otherwise be missing from them."""
    for hook in existing._forward_hooks.values():
        layer.register_forward_hook(hook)
    return layer


def _check_growth(name: str, current: int, size: int) -> bool:
    if size < current:
        raise ValueError(f"growth {name}={size}: the model already has {current}; a model can only grow")
    return size > current


def _append_identity_layers(layers: nn.ModuleList, depth: int, make: Callable[[int], nn.Module],
                            outputs: Callable[[nn.Module], tuple[nn.Linear, ...]], std: float,
                            generator: torch.Generator) -> None:
    """Append layers made by ``make(index)`` up to ``depth``, each the identity: its weights drawn with ``std``, then
    the ``outputs`` projections (what the layer adds to the residual stream) zeroed."""
    reference = next(layers.parameters())
    for index in range(len(layers), depth):
        layer = make(index).to(reference.device, reference.dtype)
        for module in layer.modules():
            if isinstance(module, nn.Linear):
                _init_linear(module, std, generator)
        for linear in outputs(layer):
            _zero(linear)
        layers.append(_hooked_like(layer, layers[-1]))


def _grow_text(language_model: nn.Module, sizes: dict[str, int], generator: torch.Generator) -> None:
    from transformers.models.qwen2.modeling_qwen2 import Qwen2DecoderLayer

    config = language_model.config
    std = config.initializer_range
    width = sizes.get("text_intermediate", config.intermediate_size)
    if _check_growth("text_intermediate", config.intermediate_size, width):
        for layer in language_model.layers:
            mlp = layer.mlp
            mlp.gate_proj = _wider_out(mlp.gate_proj, width, std, generator)
            mlp.up_proj = _wider_out(mlp.up_proj, width, std, generator)
            mlp.down_proj = _wider_in(mlp.down_proj, width)
            mlp.intermediate_size = width
        config.intermediate_size = width
    depth = sizes.get("text_layers", config.num_hidden_layers)
    if _check_growth("text_layers", config.num_hidden_layers, depth):
        added = depth - config.num_hidden_layers
        config.layer_types = list(config.layer_types) + [config.layer_types[-1]] * added  # read by the new layers
        _append_identity_layers(language_model.layers, depth, lambda index: Qwen2DecoderLayer(config, index),
                                lambda layer: (layer.self_attn.o_proj, layer.mlp.down_proj), std, generator)
        config.num_hidden_layers = depth


def _grow_vision(vision_tower: nn.Module, sizes: dict[str, int], generator: torch.Generator) -> None:
    from transformers.models.siglip.modeling_siglip import SiglipEncoderLayer

    config = vision_tower.config
    std = getattr(config, "initializer_range", 0.02)
    # SiglipVisionModel wraps a SiglipVisionTransformer in transformers 4; LLaVA-OV 5 holds the transformer itself
    encoder = getattr(vision_tower, "vision_model", vision_tower).encoder
    width = sizes.get("vision_intermediate", config.intermediate_size)
    if _check_growth("vision_intermediate", config.intermediate_size, width):
        for layer in encoder.layers:
            layer.mlp.fc1 = _wider_out(layer.mlp.fc1, width, std, generator)
            layer.mlp.fc2 = _wider_in(layer.mlp.fc2, width)
        config.intermediate_size = width
    depth = sizes.get("vision_layers", config.num_hidden_layers)
    if _check_growth("vision_layers", config.num_hidden_layers, depth):
        _append_identity_layers(encoder.layers, depth, lambda index: SiglipEncoderLayer(config),
                                lambda layer: (layer.self_attn.out_proj, layer.mlp.fc2), std, generator)
        config.num_hidden_layers = depth


def grow(model: Any, sizes: dict[str, int], seed: int = 0) -> Any:
    """Grow ``model`` (a :class:`~gea_agent.mllm.model.GEAModel`) in place to ``sizes`` and return it.

    Its outputs are unchanged (``tests/test_gea_grow.py`` holds the LM's hidden states to 1e-5); its
    config, saved with it, records the new sizes so :meth:`GEAModel.load` rebuilds the grown architecture.
    The new weights are drawn from a generator seeded with ``seed`` (the global RNG is left alone).
    """
    unknown = sorted(set(sizes) - set(GROWABLE))
    if unknown:
        raise ValueError(f"cannot grow {unknown}; growable: {', '.join(GROWABLE)}")
    generator = torch.Generator().manual_seed(seed)
    core = model.backbone.model
    # the submodels' configs are the backbone config's text_config / vision_config, which save_pretrained writes
    _grow_text(core.language_model, sizes, generator)
    _grow_vision(core.vision_tower, sizes, generator)
    text, vision = core.language_model.config, core.vision_tower.config
    backbone = replace(model.config.backbone, text_layers=text.num_hidden_layers,
                       text_intermediate=text.intermediate_size, vision_layers=vision.num_hidden_layers,
                       vision_intermediate=vision.intermediate_size)
    grown = ",".join(f"{k}={v}" for k, v in sizes.items())
    history = [*model.config.info.get("grown", []), grown]
    model.config = replace(model.config, backbone=backbone, info={**model.config.info, "grown": history})
    return model
