"""The GEA model as a PPO actor-critic: LoRA on the LLM, a value MLP, cached rollouts, teacher-forced scoring.

* **LoRA** (``peft``) on the LLM's attention and MLP projections; everything else (vision tower,
  projector, embeddings, LM head) is frozen, as in the paper's stage 2.
* **Critic**: an MLP from scratch on ``[mean-pooled vision-encoder tokens of the current frame,
  the LLM's final-layer activation at the last observation token before the action, optional
  privileged state]`` ending in a per-task :class:`~gea_agent.rl.popart.PopArt` layer. Its inputs
  are detached: the value loss trains the MLP only, never the LoRA weights (the critic only trains,
  never acts; the policy's features are the actor's).
* **Acting** (:meth:`GEAActorCritic.act`): the same constrained decoding as
  :class:`~gea_agent.mllm.policy.GEAPolicy` (the leaderboard's): per env a prefix trie of its text
  actions ending in EOS, or exactly ``M`` action-token ids. Sampling (at the actor's temperature, 1 by
  default) returns each action's log-prob among the valid actions (the sum of the constrained token
  log-probs along its path) and the summed token entropies.
* **Prefix cache**: the prompt (embodiment + instruction) is constant within an episode, so its KV
  cache is computed once per episode (and again after each PPO update, since LoRA changed the
  weights) and every step encodes only the rolling window of frames and actions after it.
  Rows of different prompt and window lengths are laid out ``[pad | prompt | pad | window]`` with
  the attention mask zero on pads and positions counted over real tokens, which is exactly what
  the left-padded full re-encoding computes (a test checks the logits within 1e-4).
  The prefix-cached mode (gea-rl's) also: runs the vision tower once per frame (a frame's visual
  tokens are kept while a window holds it: the vision side is frozen), acts with LoRA folded
  into the LLM's weights (no dropout, no gradients: one matmul per projection instead of three),
  and decodes with no forward after the window's: the action trie's prefixes are appended to the
  window as a tree (:class:`ActionTree`), so one forward gives every decoding step's logits;
  sampling runs over the batch at once with each env's generator drawing as the re-encoding
  mode's does. The re-encoding mode (``prefix_cache=False``) is the reference, unchanged.
* **Scoring** (:meth:`GEAActorCritic.evaluate`): one teacher-forced forward of ``context + action``
  with gradients, the same masks, so the PPO ratio compares like with like.
"""

from __future__ import annotations

import re
from collections import deque
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from gea_agent.constrained import ContinuousConstraint, TokenTrie
from gea_agent.mllm.model import GEAModel
from gea_agent.mllm.policy import ids_to_action
from gea_agent.mllm.prompt import IGNORE, TokenSequence
from gea_agent.rl.popart import PopArt
from gea_agent.rl.ppo import constrained_token_stats, log_num_actions
from gea_envs.core import Action, EmbodimentSpec
from gea_envs.ui_actions import open_text_verbs

LORA_TARGET = r".*language_model.*\.(q_proj|k_proj|v_proj|o_proj|gate_proj|up_proj|down_proj)"
MAX_ACTION_TOKENS = 64
MAX_TREE_TOKENS = 64  # an action set with more decoding prefixes than this is decoded token by token instead


def lora_target_modules(backbone: nn.Module, target: str) -> str | list[str]:
    """``--lora-target`` as peft's ``target_modules``: ``"llm"`` (the paper's: :data:`LORA_TARGET`), ``"vision"``
    (that and every Linear before the LLM: SigLIP's attention and MLP, the projector, the frame summary's head;
    not the paper's setting, which freezes the vision side), or a regex of module names as given."""
    if target == "llm":
        return LORA_TARGET
    if target == "vision":
        return [name for name, module in backbone.named_modules() if isinstance(module, nn.Linear)
                and (re.fullmatch(LORA_TARGET, name) or ("language_model" not in name and "lm_head" not in name))]
    return target


def add_lora(model: GEAModel, r: int, alpha: int, dropout: float, target: str = LORA_TARGET) -> Any:
    """Freeze every weight of ``model`` and inject LoRA adapters into the modules matching ``target``.

    ``peft`` injects in place: ``model.backbone`` keeps its identity (and GEAModel's hooks), its
    matched ``Linear`` layers become ``lora.Linear``. Returns the ``PeftModel`` (for merging).
    """
    from peft import LoraConfig, get_peft_model

    modules = lora_target_modules(model.backbone, target)
    for p in model.parameters():
        p.requires_grad_(False)
    peft_model = get_peft_model(model.backbone, LoraConfig(r=r, lora_alpha=alpha, lora_dropout=dropout,
                                                           target_modules=modules, bias="none"))
    convolutions = [n for n, m in model.backbone.named_modules() if n.endswith(".base_layer")
                    and not isinstance(m, nn.Linear)]
    if convolutions:  # folding (GEAActorCritic._folded_lora) writes Linear layers only
        raise ValueError(f"LoRA target {target!r} matched layers that are not Linear: {convolutions[:3]}")
    if not any(p.requires_grad for p in model.parameters()):
        raise ValueError(f"LoRA target {target!r} matched no module of the backbone")
    return peft_model


def merged_backbone_state(backbone: nn.Module) -> dict[str, torch.Tensor]:
    """The backbone's state dict with every LoRA adapter folded in (``W + B A alpha / r``), original names.

    Computed beside the live weights (no ``merge``/``unmerge`` round trip, whose float error
    would make the training weights drift and break exact resume).
    """
    from peft.tuners.lora import LoraLayer

    state = {k.replace(".base_layer.", "."): v.detach().clone() for k, v in backbone.state_dict().items()
             if "lora_" not in k}
    for name, module in backbone.named_modules():
        if isinstance(module, LoraLayer):
            base = module.get_base_layer()
            state[f"{name}.weight"] = (base.weight + module.get_delta_weight("default")).detach().clone()
    return state


@dataclass
class Slot:
    """One env's episode as the actor sees it."""

    spec: EmbodimentSpec
    task: int
    prompt_ids: list[int]
    constraint: TokenTrie | ContinuousConstraint
    generator: torch.Generator
    history: deque = field(default_factory=deque)  # (pixels (1, 3, S, S), action ids) of earlier steps
    prefix: list[tuple[torch.Tensor, torch.Tensor]] | None = None  # per layer (K, V) of the prompt, batch 1


@dataclass
class Sample:
    """What the update needs of one step: the context as the actor read it, and what it did."""

    context_ids: list[int]
    pixels: list[torch.Tensor]  # the context's frames, in order (shared with the slot's history, not copied)
    action_ids: tuple[int, ...]
    constraint: TokenTrie | ContinuousConstraint
    task: int
    state: torch.Tensor | None = None  # privileged critic input
    # How many of ``context_ids`` are the episode's prompt (embodiment + instruction), a prefix every step of
    # the episode shares; 0 when unknown. The update encodes each distinct prompt once (GEAActorCritic.score).
    prompt_length: int = 0


@dataclass
class Scores:
    """What :meth:`GEAActorCritic.score`'s teacher-forced forward of ``context + action`` gives, per sample."""

    log_probs: torch.Tensor  # (B,) the action's constrained log-prob (with gradients)
    entropies: torch.Tensor  # (B,) normalised: summed token entropies along the action / log |A|
    frame_means: torch.Tensor  # (B, Dv) the current frame's mean-pooled vision-encoder tokens
    obs_hidden: torch.Tensor  # (B, D) the LM's final activation at the last observation token (before the action)
    action_hidden: torch.Tensor  # (B, D) ... at the action's last token (it has read the action: Q(s, a)'s input)
    tasks: torch.Tensor  # (B,)


@dataclass
class StepOutput:
    actions: list[Action]
    samples: list[Sample]
    log_probs: torch.Tensor  # (B,) of each action among the valid actions
    entropies: torch.Tensor  # (B,) normalised: summed token entropies / log |A|
    values: torch.Tensor  # (B,) unnormalised (PopArt statistics of now)


@dataclass(frozen=True)
class DecodeNode:
    """One constraint node as the fast decoder reads it: its valid next ids, their vocab mask, whether it ends."""

    allowed: torch.Tensor  # sorted long ids
    valid: torch.Tensor  # (vocab,) bool, True on ``allowed``
    complete: bool


@dataclass(frozen=True)
class ActionTree:
    """Every prefix a constrained decode can continue from, as tokens the window's forward reads at once.

    A valid action set is a small trie (BabyAI: 7 actions, 10 prefixes that are not yet an action).
    Appending each such prefix's last token after the window, at its depth's position and attending
    to the context and its own earlier tokens only (tree attention), gives in the one forward the
    logits the token-by-token decoder gets from one forward per token: the same tokens at the same
    positions reading the same keys.
    """

    prefixes: tuple[tuple[int, ...], ...]  # parents before children
    tokens: torch.Tensor  # (T,) each prefix's last id
    depths: torch.Tensor  # (T,) each prefix's length
    ancestry: torch.Tensor  # (T, T) bool: [i, j] when prefix j begins prefix i (i itself included)
    column: dict[tuple[int, ...], int]  # prefix -> its logits' column in the forward: () -> 0, prefixes[i] -> i + 1

    @classmethod
    def build(cls, constraint: TokenTrie | ContinuousConstraint, forced: bool = True,
              limit: int = MAX_TREE_TOKENS) -> ActionTree | None:
        """The tree of ``constraint``, or None when it has more than ``limit`` prefixes (e.g. continuous actions).

        ``forced=False`` leaves out the prefixes with one valid next id and no choice after them (BabyAI:
        all but "turn"): a forced token's log-prob is 0 and its entropy 0 whatever its logit, so only
        the record of every step's logits (:attr:`GEAActorCritic.last_logits`) needs them.
        """
        prefixes: list[tuple[int, ...]] = []
        frontier: deque[tuple[int, ...]] = deque([()] if not constraint.is_complete([]) else [])
        while frontier:
            prefix = frontier.popleft()
            for token in sorted(constraint.allowed_next(list(prefix))):
                child = (*prefix, token)
                if not constraint.is_complete(list(child)):  # decoding goes on from it (the decoders stop on complete)
                    prefixes.append(child)
                    if len(prefixes) > limit:
                        return None
                    frontier.append(child)
        if not forced:  # keep a prefix with a choice at it or after it (its tokens are a chosen row's context)
            needed = {q for q in prefixes if len(constraint.allowed_next(list(q))) > 1}
            for q in reversed(prefixes):
                if q in needed and len(q) > 1:
                    needed.add(q[:-1])
            prefixes = [q for q in prefixes if q in needed]
        index = {prefix: k for k, prefix in enumerate(prefixes)}
        ancestry = torch.zeros(len(prefixes), len(prefixes), dtype=torch.bool)
        for k, prefix in enumerate(prefixes):
            for depth in range(1, len(prefix) + 1):
                ancestry[k, index[prefix[:depth]]] = True
        return cls(tuple(prefixes), torch.tensor([q[-1] for q in prefixes], dtype=torch.long),
                   torch.tensor([len(q) for q in prefixes], dtype=torch.long), ancestry,
                   {(): 0, **{prefix: k + 1 for k, prefix in enumerate(prefixes)}})


def window_attention(keep: torch.Tensor, p_max: int) -> torch.Tensor:
    """``(rows, w, p_max + w)`` bool: which columns of ``[pad | prompt | pad | window]`` each window position reads.

    ``keep`` is the 2-D mask over all ``p_max + w`` columns (zero on pads): a window position reads the
    real columns up to and including itself, the 4-D mask transformers would build from the 2-D one.
    """
    w = keep.shape[1] - p_max
    return keep[:, None] & torch.ones(w, p_max + w, dtype=torch.bool).tril(diagonal=p_max)


class GEAActorCritic(nn.Module):
    def __init__(self, model: GEAModel, num_tasks: int, lora_r: int = 128, lora_alpha: int = 32,
                 lora_dropout: float = 0.1, lora_target: str = LORA_TARGET, value_hidden: int = 2048,
                 value_layers: int = 4, state_dim: int = 0, popart_beta: float = 0.01, record_logits: bool = True,
                 temperature: float = 1.0):
        super().__init__()
        if not temperature > 0:
            raise ValueError(f"the sampling temperature must be > 0, got {temperature}")
        if value_layers < 2:
            raise ValueError(f"the value MLP needs >= 2 layers (hidden + PopArt output), got {value_layers}")
        self.model = model
        self.peft = [add_lora(model, lora_r, lora_alpha, lora_dropout, lora_target)]  # a list: not a submodule twice
        # Whether any weight before the LLM trains (--lora-target vision): then frames are encoded with gradients
        # in the update and the frame cache is dropped with the prompt caches after it.
        self.vision_trains = any(p.requires_grad for n, p in self.backbone.named_parameters()
                                 if "language_model" not in n and "lm_head" not in n)
        backbone_config = model.config.backbone
        width = backbone_config.vision_hidden + backbone_config.text_hidden + state_dim
        layers: list[nn.Module] = []
        for _ in range(value_layers - 1):  # the paper's 4 layers = 3 hidden + the PopArt output layer
            layers += [nn.Linear(width, value_hidden), nn.ReLU()]
            width = value_hidden
        self.value_mlp = nn.Sequential(*layers)
        self.popart = PopArt(value_hidden, num_tasks, beta=popart_beta)
        self.state_dim = state_dim
        self.slots: dict[int, Slot] = {}
        self._frame_means: list[torch.Tensor] = []
        model.backbone.model.vision_tower.register_forward_hook(self._record_vision)
        self._constraints: dict[tuple[str, str], TokenTrie | ContinuousConstraint] = {}
        self._masks: dict[tuple[int, tuple[int, ...]], torch.Tensor] = {}
        self._nodes: dict[tuple[int, tuple[int, ...]], DecodeNode] = {}
        self._stacked_trees: tuple[tuple[tuple[int, ...], int], tuple[torch.Tensor, ...]] | None = None
        self._trees: dict[tuple[int, bool], tuple[TokenTrie | ContinuousConstraint, ActionTree | None]] = {}
        # Pooled visual tokens and vision mean of each frame in a window, keyed by the pixel tensor's id
        # (the tensor is kept beside them, so an id reused by a new tensor is a miss, not a wrong hit).
        self._frame_cache: dict[int, tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = {}
        self._lora: tuple[list[tuple[nn.Module, str, nn.Module]], list[nn.Parameter]] | None = None
        self._folded: tuple[tuple[int, ...], list[tuple[nn.Module, str, nn.Module, nn.Linear]]] | None = None
        self._stacked_prefix: tuple[tuple[int, ...], list[tuple[torch.Tensor, torch.Tensor]]] | None = None
        self.last_logits: list[torch.Tensor] = []  # each decoded token's logits restricted to the valid ids
        # Whether the prefix-cached decoders fill last_logits for every step (for checks). Off, the tree
        # decoder does not compute forced tokens' logits (gea-rl and the benchmark turn it off).
        self.record_logits = record_logits
        # The policy is the constrained softmax of logits / temperature, token by token (GEAPolicy's sampling at
        # that temperature): acting and scoring both use it, so the PPO ratio stays that policy's.
        self.temperature = temperature

    def train(self, mode: bool = True) -> GEAActorCritic:
        """Train mode for what trains (LoRA dropout, the value MLP); the frozen GEA model stays in eval mode.

        So a frozen layer with state behaves in the update as it did in the rollout and never
        moves: batch-normalised visual tokens (gea-sft's ``visual_tokens="batch"``) use their
        running statistics instead of the minibatch's (which would make the PPO ratio compare two
        different encoders) and do not update them (buffers outside LoRA would drift, unsaved by
        :meth:`trainable_state`, and break exact resume).
        """
        from peft.tuners.lora import LoraLayer

        super().train(mode)
        if mode:
            self.model.eval()
            for module in self.model.modules():
                if isinstance(module, LoraLayer):
                    module.lora_dropout.train()
        return self

    # -- pieces ----------------------------------------------------------------------------------------
    @property
    def backbone(self) -> nn.Module:
        return self.model.backbone

    def _record_vision(self, _module: nn.Module, _inputs: Any, output: Any) -> None:
        # The vision encoder's tokens, mean-pooled per frame, in the order of the batch's frames.
        self._frame_means.append(output.last_hidden_state.mean(dim=1).detach())

    def constraint(self, spec: EmbodimentSpec) -> TokenTrie | ContinuousConstraint:
        """One constraint per embodiment, kept for the actor's life (:meth:`allowed` caches by its id)."""
        key = (spec.benchmark, spec.task)
        if key not in self._constraints:
            if spec.action_type == "text":
                if open_text_verbs(spec):  # the PPO ratio and the entropy need an enumerable action set
                    raise ValueError(f"{spec.benchmark}/{spec.task}: gea-rl cannot train on open-text actions "
                                     f"({', '.join(open_text_verbs(spec))} \"TEXT\"); evaluate it with the "
                                     "leaderboard, which decodes them (gea_agent.constrained.OpenTextConstraint)")
                made: TokenTrie | ContinuousConstraint = TokenTrie.for_spec(spec, self.model.prompts.encode_text,
                                                                           self.model.eos_id)
            else:
                tokenizer = self.model.action_tokenizer
                if tokenizer is None or spec.benchmark not in tokenizer.stats:
                    known = sorted(tokenizer.stats) if tokenizer is not None else "none: the model has no tokenizer"
                    raise ValueError(f"{spec.benchmark}/{spec.task} has continuous actions the model's action "
                                     f"tokenizer has no statistics for (it has: {known})")
                made = ContinuousConstraint.from_tokenizer(tokenizer)
            self._constraints[key] = made
        return self._constraints[key]

    def allowed(self, constraint: TokenTrie | ContinuousConstraint, prefix: Sequence[int]) -> torch.Tensor:
        """Ids allowed after ``prefix`` (a sorted long tensor; cached per constraint and prefix)."""
        key = (id(constraint), tuple(prefix))
        if key not in self._masks:
            ids = sorted(constraint.allowed_next(list(prefix)))
            if not ids:
                raise RuntimeError(f"no valid continuation of {list(prefix)}")
            self._masks[key] = torch.tensor(ids, dtype=torch.long)
        return self._masks[key]

    def node(self, constraint: TokenTrie | ContinuousConstraint, prefix: Sequence[int]) -> DecodeNode:
        """The fast decoder's view of ``constraint`` after ``prefix`` (cached per constraint and prefix).

        A continuous action's node depends on the prefix's length only (the decoders draw valid ids), so it
        is cached by length: keyed by the ids, every sampled action would add entries for the run's life.
        """
        key = (id(constraint), len(prefix) if isinstance(constraint, ContinuousConstraint) else tuple(prefix))
        if key not in self._nodes:
            complete = constraint.is_complete(list(prefix))  # decoding stops there (as the reference's does)
            allowed = torch.empty(0, dtype=torch.long) if complete else self.allowed(constraint, prefix)
            valid = torch.zeros(self.backbone.lm_head.out_features, dtype=torch.bool)
            valid[allowed] = True
            self._nodes[key] = DecodeNode(allowed, valid, complete)
        return self._nodes[key]

    def tree(self, constraint: TokenTrie | ContinuousConstraint) -> ActionTree | None:
        """``constraint``'s :class:`ActionTree` (None: too many prefixes), built once per constraint."""
        key = (id(constraint), self.record_logits)
        if self._trees.get(key, (None,))[0] is not constraint:
            self._trees[key] = (constraint, ActionTree.build(constraint, forced=self.record_logits))
        return self._trees[key][1]

    def value_features(self, frame_means: torch.Tensor, hidden: torch.Tensor,
                       states: torch.Tensor | None) -> torch.Tensor:
        parts = [frame_means.float(), hidden.detach().float()]
        if self.state_dim:
            if states is None:
                raise ValueError(f"the critic takes {self.state_dim} privileged state values; none given")
            parts.append(states.float())
        return self.value_mlp(torch.cat(parts, dim=-1))

    def _forward(self, **inputs: Any) -> tuple[Any, torch.Tensor]:
        """``backbone.model`` forward; also returns the mean vision tokens of the frames it read."""
        self._frame_means = []
        out = self.backbone.model(**inputs)
        means = torch.cat(self._frame_means) if self._frame_means else torch.empty(0)
        return out, means

    # -- episodes --------------------------------------------------------------------------------------
    def start(self, slot: int, spec: EmbodimentSpec, instruction: str, task: int, seed: int) -> None:
        constraint = self.constraint(spec)
        self.slots[slot] = Slot(spec, task, self.model.prompts.prompt_ids(spec, instruction), constraint,
                                torch.Generator().manual_seed(int(seed)),
                                deque(maxlen=self.model.config.context - 1))

    @torch.no_grad()
    def _prefix(self, state: Slot) -> list[tuple[torch.Tensor, torch.Tensor]]:
        if state.prefix is None:
            ids = torch.tensor([state.prompt_ids], device=self.model.device)
            out, _ = self._forward(input_ids=ids, attention_mask=torch.ones_like(ids),
                                   position_ids=torch.arange(ids.shape[1], device=ids.device)[None], use_cache=True)
            state.prefix = [(layer.keys, layer.values) for layer in out.cache.layers]
        return state.prefix

    def refresh_prefixes(self) -> None:
        """Drop every cached prompt: the weights changed (a PPO update), so the caches are stale.

        The frame cache stays while the vision tower, projector and frame summary are frozen (LoRA on the LLM
        only, the paper's setting); with LoRA on the vision side too it is dropped as well.
        """
        for state in self.slots.values():
            state.prefix = None
        self._stacked_prefix = None
        if self.vision_trains:
            self._frame_cache.clear()

    def _stack_prefixes(self, prefixes: list[list[tuple[torch.Tensor, torch.Tensor]]],
                        p_max: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """The rows' prompt caches left-padded to ``p_max`` in one tensor per layer; reused while no row changes."""
        if self._stacked_prefix is not None:
            rows, stacked = self._stacked_prefix
            if len(rows) == len(prefixes) and all(a is b for a, b in zip(rows, prefixes, strict=True)):
                return stacked
        layers = []
        for layer in range(len(prefixes[0])):
            keys, values = prefixes[0][layer]
            k_pad = keys.new_zeros(len(prefixes), keys.shape[1], p_max, keys.shape[3])
            v_pad = values.new_zeros(len(prefixes), values.shape[1], p_max, values.shape[3])
            for row, prefix in enumerate(prefixes):
                length = prefix[layer][0].shape[2]
                k_pad[row, :, p_max - length:] = prefix[layer][0][0]
                v_pad[row, :, p_max - length:] = prefix[layer][1][0]
            layers.append((k_pad, v_pad))
        self._stacked_prefix = (tuple(prefixes), layers)
        return layers

    def _lora_layers(self) -> list[tuple[nn.Module, str, nn.Module]]:
        from peft.tuners.lora import LoraLayer

        modules = dict(self.backbone.named_modules())
        found = []
        for name, module in modules.items():
            if isinstance(module, LoraLayer):
                parent, _, attr = name.rpartition(".")
                found.append((modules[parent], attr, module))
        return found

    @contextmanager
    def _folded_lora(self) -> Iterator[None]:
        """Inside: each LoRA layer of the LLM is replaced by one ``Linear`` with its adapter folded in.

        Acting has no dropout and no gradients, so ``x W^T + (x A^T) B^T s`` is one matmul with ``W + B A s``
        (as :func:`merged_backbone_state` folds it): a third of the LLM's matmuls and peft's per-layer
        Python. The folded weights are rebuilt when a LoRA tensor changed (optimizer step, loaded state;
        tracked by the tensors' version counters) and never written back: the live weights stay as
        they are (exact resume). Float results differ from the unfolded forward by rounding only (the
        tests hold the cached rollout to the re-encoding one within 1e-4). Outside eval mode (LoRA
        dropout on) nothing is folded.
        """
        if self._lora is None:  # peft injected the layers in __init__; they stay (found once: walking costs ms)
            layers = self._lora_layers()
            self._lora = (layers, [p for _, _, m in layers for n, p in m.named_parameters() if "lora_" in n])
        layers, lora = self._lora
        if any(module.training for _, _, module in layers):
            yield
            return
        version = tuple(p._version for p in lora) + tuple(id(p) for p in lora)
        if self._folded is None or self._folded[0] != version:
            folded = []
            for parent, attr, module in layers:
                base = module.get_base_layer()
                linear = nn.Linear(base.in_features, base.out_features, bias=base.bias is not None,
                                   device=base.weight.device, dtype=base.weight.dtype)
                linear.weight = nn.Parameter((base.weight + module.get_delta_weight("default")).detach(),
                                             requires_grad=False)
                if base.bias is not None:
                    linear.bias = base.bias
                folded.append((parent, attr, module, linear.eval()))
            self._folded = (version, folded)
        try:
            for parent, attr, _module, linear in self._folded[1]:
                parent._modules[attr] = linear
            yield
        finally:
            for parent, attr, module, _linear in self._folded[1]:
                parent._modules[attr] = module

    @torch.no_grad()
    def _frame_features(self, pixels: Sequence[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Pooled visual tokens ``(N, tokens_per_frame, D)`` and vision means ``(N, Dv)`` of ``pixels``, in order.

        A frame stays in the window for ``context`` steps; its visual tokens depend on its pixels and
        the frozen vision side only, so each frame goes through the vision tower once (in the batch of
        the step that first reads it), not once per step. Frames no window holds any more are dropped
        by :meth:`_prune_frames`.
        """
        missing = {id(p): p for p in pixels if self._frame_cache.get(id(p), (None,))[0] is not p}
        if missing:
            pooled, means = self._video_features(list(missing.values()))
            for k, (key, tensor) in enumerate(missing.items()):
                self._frame_cache[key] = (tensor, pooled[k], means[k])
        entries = [self._frame_cache[id(p)] for p in pixels]
        return torch.stack([e[1] for e in entries]), torch.stack([e[2] for e in entries])

    def _prune_frames(self) -> None:
        held = {id(pixels) for state in self.slots.values() for pixels, _ in state.history}
        for key in [k for k in self._frame_cache if k not in held]:
            del self._frame_cache[key]

    # -- acting ----------------------------------------------------------------------------------------
    def _windows(self, slot_states: Sequence[Slot],
                 frames: Sequence[np.ndarray]) -> tuple[list[list[int]], list[list[torch.Tensor]]]:
        """Each slot's window ids and frame pixels with its new frame appended (:meth:`_window` per slot)."""
        pairs = [self._window(state, now) for state, now in zip(slot_states, self.model.pixels(frames), strict=True)]
        return [ids for ids, _ in pairs], [pixels for _, pixels in pairs]

    def _window(self, state: Slot, now: torch.Tensor) -> tuple[list[int], list[torch.Tensor]]:
        ids: list[int] = []
        pixels: list[torch.Tensor] = []
        frame = self.model.prompts.frame_ids()
        for past_pixels, action_ids in state.history:
            ids += frame + list(action_ids)
            pixels.append(past_pixels)
        return ids + frame, [*pixels, now]

    def _encode(self, states: Sequence[Slot], windows: Sequence[list[int]], pixels: list[torch.Tensor],
                prefix_cache: bool, trees: Sequence[ActionTree] | None = None,
                ) -> tuple[Any, dict[str, torch.Tensor], torch.Tensor, int]:
        """The forward over every row's context (and, prefix-cached, each row's ``trees`` tokens after it).

        Returns (output, the window's inputs for decoding on, frame means, index of the window's last position).
        """
        device = self.model.device
        if not prefix_cache:  # the reference: re-encode prompt + window, left-padded (GEAPolicy's layout)
            videos = torch.stack(pixels).to(device, next(self.backbone.parameters()).dtype)
            sequences = [TokenSequence(s.prompt_ids + w, [IGNORE] * (len(s.prompt_ids) + len(w)))
                         for s, w in zip(states, windows, strict=True)]
            batch = self.model.collate(sequences, [], pad_left=True)
            inputs = {k: batch[k].to(device) for k in ("input_ids", "attention_mask", "position_ids")}
            out, means = self._forward(**inputs, pixel_values_videos=videos, use_cache=True)
            return out, inputs, means, -1
        from transformers import DynamicCache
        from transformers.modeling_outputs import BaseModelOutputWithPooling

        prefixes = [self._prefix(s) for s in states]
        rows, p_max, w_max = len(states), max(len(s.prompt_ids) for s in states), max(map(len, windows))
        prompt_lengths = torch.tensor([len(s.prompt_ids) for s in states])[:, None]
        window_lengths = torch.tensor([len(w) for w in windows])[:, None]
        columns = torch.arange(p_max + w_max)[None]
        mask = (((columns >= p_max - prompt_lengths) & (columns < p_max))
                | (columns >= p_max + w_max - window_lengths)).long()
        ids = torch.tensor([[self.model.pad_id] * (w_max - len(w)) + w for w in windows], dtype=torch.long)
        positions = (mask.cumsum(1) - 1).clamp(min=0)[:, p_max:]
        layers = self._stack_prefixes(prefixes, p_max)
        pooled, means = self._frame_features(pixels)
        inputs = {"input_ids": ids.to(device), "attention_mask": mask.to(device), "position_ids": positions.to(device)}
        # The 4-D mask transformers would build from the 2-D one (causal over the padded layout, zero on pads),
        # made here in a few ops instead of its per-forward mask machinery, with the tree tokens' rows and
        # columns after the window's: each reads the row's context and its own prefix, nothing reads them.
        tree_len = max((len(t.prefixes) for t in trees), default=0) if trees is not None else 0
        keep = mask.bool()
        mask_4d = torch.zeros(rows, 1, w_max + tree_len, p_max + w_max + tree_len, dtype=torch.bool)
        mask_4d[:, 0, :w_max, :p_max + w_max] = window_attention(keep, p_max)
        all_ids, all_positions = ids, positions
        if tree_len:
            tree_ids, depths, ancestry = self._stack_trees(trees, tree_len)
            mask_4d[:, 0, w_max:, :p_max + w_max] = keep[:, None]
            mask_4d[:, 0, w_max:, p_max + w_max:] = ancestry
            all_ids = torch.cat([ids, tree_ids], 1)
            all_positions = torch.cat([positions, positions[:, -1:] + depths], 1)  # a prefix of length d: last + d
        # The visual tokens go in as the encoder's output (LLaVA-OV scatters them over the frame tokens as it
        # would its own), so the vision tower reads only the frames no earlier step read.
        out = self.backbone.model(input_ids=all_ids.to(device), attention_mask=mask_4d.to(device),
                                  position_ids=all_positions.to(device), mm_encoder_outputs={
                                      "video": BaseModelOutputWithPooling(pooler_output=pooled)},
                                  cache=DynamicCache(ddp_cache_data=layers), use_cache=True)
        return out, inputs, means, w_max - 1

    def _decode_reference(self, slot_states: list[Slot], out: Any, inputs: dict[str, torch.Tensor],
                          greedy: bool) -> tuple[list[list[int]], torch.Tensor, torch.Tensor]:
        """Constrained decoding row by row, one forward per token (the re-encoding mode's, as before)."""
        prefixes: list[list[int]] = [[] for _ in slot_states]
        log_probs = torch.zeros(len(slot_states))
        entropies = torch.zeros(len(slot_states))
        done = [s.constraint.is_complete([]) for s in slot_states]
        self.last_logits = []
        cache, hidden = out.cache, out.last_hidden_state[:, -1]
        for _ in range(MAX_ACTION_TOKENS):
            logits = self.backbone.lm_head(hidden).float().cpu() / self.temperature
            chosen = []
            step_logits = torch.full_like(logits, float("-inf"))
            for row, state in enumerate(slot_states):
                if not done[row]:
                    allowed = self.allowed(state.constraint, prefixes[row])
                    step_logits[row, allowed] = logits[row, allowed]
                    log_p = torch.log_softmax(logits[row, allowed], dim=-1)
                    pick = int(torch.argmax(log_p)) if greedy else int(
                        torch.multinomial(log_p.exp(), 1, generator=state.generator))
                    log_probs[row] += log_p[pick]
                    entropies[row] -= (log_p.exp() * log_p).sum()
                    prefixes[row].append(int(allowed[pick]))
                    done[row] = state.constraint.is_complete(prefixes[row])
                chosen.append(prefixes[row][-1] if prefixes[row] else self.model.pad_id)
            self.last_logits.append(step_logits)
            if all(done):
                break
            device = self.model.device
            step = torch.tensor(chosen, device=device)[:, None]
            position = inputs["position_ids"][:, -1:] + 1
            inputs["attention_mask"] = torch.cat([inputs["attention_mask"], torch.ones_like(step)], dim=1)
            inputs["position_ids"] = torch.cat([inputs["position_ids"], position], dim=1)
            out = self.backbone.model(input_ids=step, attention_mask=inputs["attention_mask"], position_ids=position,
                                      cache=cache, use_cache=True)
            cache, hidden = out.cache, out.last_hidden_state[:, -1]
        else:
            raise RuntimeError(f"an action took more than {MAX_ACTION_TOKENS} tokens")
        return prefixes, log_probs, entropies

    def _stack_trees(self, trees: Sequence[ActionTree], length: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The rows' tree tokens, depths and ancestry padded to ``length`` (reused while the rows' trees stay)."""
        key = (tuple(id(t) for t in trees), length)
        if self._stacked_trees is None or self._stacked_trees[0] != key:
            rows = len(trees)
            tokens = torch.full((rows, length), self.model.pad_id, dtype=torch.long)
            depths = torch.ones(rows, length, dtype=torch.long)
            ancestry = torch.eye(length, dtype=torch.bool).repeat(rows, 1, 1)  # a pad reads itself (no NaN)
            for row, tree in enumerate(trees):
                n = len(tree.prefixes)
                tokens[row, :n], depths[row, :n], ancestry[row, :n, :n] = tree.tokens, tree.depths, tree.ancestry
            self._stacked_trees = (key, (tokens, depths, ancestry))
        return self._stacked_trees[1]

    def _sample_step(self, slot_states: list[Slot], nodes: list[DecodeNode], logits: torch.Tensor, greedy: bool,
                     prefixes: list[list[int]], log_probs: torch.Tensor, entropies: torch.Tensor) -> None:
        """One token for every row still decoding, from its ``(rows, vocab)`` logits, over the whole batch at once.

        Same choices as :meth:`_decode_reference`: greedy takes the first maximum over the valid ids
        (their sorted order), sampling draws from each row's own generator over its valid ids only,
        so both consume the generators alike. Updates ``nodes``, ``prefixes``, the sums and ``last_logits``.
        """
        active = torch.tensor([not node.complete for node in nodes])
        valid = torch.stack([node.valid for node in nodes])  # an ended row has no valid id
        step_logits = (logits / self.temperature).masked_fill(~valid, float("-inf"))
        log_p = torch.log_softmax(step_logits, dim=-1)  # NaN on ended rows (all -inf): never read
        p = log_p.exp()
        if greedy:
            chosen = log_p.nan_to_num(float("-inf")).argmax(dim=-1)
        else:
            chosen = torch.zeros(len(nodes), dtype=torch.long)
            for row, node in enumerate(nodes):
                if not node.complete:
                    pick = torch.multinomial(p[row, node.allowed], 1, generator=slot_states[row].generator)
                    chosen[row] = node.allowed[pick]
        log_probs += torch.where(active, log_p.gather(1, chosen[:, None])[:, 0], 0.0)
        entropies -= torch.where(valid, p * log_p, 0.0).sum(dim=-1)
        for row, token in enumerate(chosen.tolist()):
            if not nodes[row].complete:
                prefixes[row].append(token)
                nodes[row] = self.node(slot_states[row].constraint, prefixes[row])
        if self.record_logits:
            self.last_logits.append(step_logits)

    def _decode_tree(self, slot_states: list[Slot], trees: Sequence[ActionTree], hidden: torch.Tensor,
                     last: int, greedy: bool) -> tuple[list[list[int]], torch.Tensor, torch.Tensor]:
        """Constrained decoding with no further forward: every prefix's logits came with the window's (``trees``)."""
        rows = len(slot_states)
        logits = self.backbone.lm_head(hidden[:, last:]).float().cpu()  # (rows, 1 + tree tokens, vocab)
        prefixes: list[list[int]] = [[] for _ in range(rows)]
        nodes = [self.node(s.constraint, ()) for s in slot_states]
        log_probs, entropies = torch.zeros(rows), torch.zeros(rows)
        self.last_logits = []
        for _ in range(MAX_ACTION_TOKENS):
            # A prefix the tree left out is forced (one valid id): any finite logits give it log-prob 0.
            columns = [0 if node.complete else tree.column.get(tuple(ids), 0)
                       for node, tree, ids in zip(nodes, trees, prefixes, strict=True)]
            if not self.record_logits and all(node.complete or len(node.allowed) == 1 for node in nodes):
                self._advance_forced(slot_states, nodes, prefixes, greedy)  # no choice this step: no tensor work
            else:
                self._sample_step(slot_states, nodes, logits[torch.arange(rows), torch.tensor(columns)], greedy,
                                  prefixes, log_probs, entropies)
            if all(node.complete for node in nodes):
                return prefixes, log_probs, entropies
        raise RuntimeError(f"an action took more than {MAX_ACTION_TOKENS} tokens")

    def _advance_forced(self, slot_states: list[Slot], nodes: list[DecodeNode], prefixes: list[list[int]],
                        greedy: bool) -> None:
        """One token for every row still decoding, each at a node with one valid id: log-prob and entropy 0
        (what the softmax over one id gives); sampling draws as the reference does over one id, so the
        generators stay in step."""
        one = torch.ones(1)
        for row, node in enumerate(nodes):
            if not node.complete:
                if not greedy:
                    torch.multinomial(one, 1, generator=slot_states[row].generator)
                prefixes[row].append(int(node.allowed[0]))
                nodes[row] = self.node(slot_states[row].constraint, prefixes[row])

    def _decode_fast(self, slot_states: list[Slot], out: Any, inputs: dict[str, torch.Tensor],
                     greedy: bool) -> tuple[list[list[int]], torch.Tensor, torch.Tensor]:
        """Token by token as :meth:`_decode_reference`, each step over the batch at once (action sets too large
        for an :class:`ActionTree`, e.g. continuous actions' M tokens)."""
        rows = len(slot_states)
        prefixes: list[list[int]] = [[] for _ in range(rows)]
        nodes = [self.node(s.constraint, ()) for s in slot_states]
        log_probs, entropies = torch.zeros(rows), torch.zeros(rows)
        self.last_logits = []
        cache, hidden = out.cache, out.last_hidden_state[:, -1]
        device = self.model.device
        for _ in range(MAX_ACTION_TOKENS):
            logits = self.backbone.lm_head(hidden).float().cpu()
            self._sample_step(slot_states, nodes, logits, greedy, prefixes, log_probs, entropies)
            if all(node.complete for node in nodes):
                return prefixes, log_probs, entropies
            step = torch.tensor([ids[-1] if ids else self.model.pad_id for ids in prefixes], device=device)[:, None]
            position = inputs["position_ids"][:, -1:] + 1
            inputs["attention_mask"] = torch.cat([inputs["attention_mask"], torch.ones_like(step)], dim=1)
            inputs["position_ids"] = torch.cat([inputs["position_ids"], position], dim=1)
            attend = inputs["attention_mask"].bool()[:, None, None, :]  # one query, the last: causal is the 2-D mask
            out = self.backbone.model(input_ids=step, attention_mask=attend, position_ids=position, cache=cache,
                                      use_cache=True)
            cache, hidden = out.cache, out.last_hidden_state[:, -1]
        raise RuntimeError(f"an action took more than {MAX_ACTION_TOKENS} tokens")

    @torch.no_grad()
    def act(self, slots: Sequence[int], frames: Sequence[np.ndarray], states: torch.Tensor | None = None,
            greedy: bool = False, prefix_cache: bool = True) -> StepOutput:
        """Sample (or, ``greedy``, take the argmax of) one constrained action per slot; advance the windows."""
        slot_states = [self.slots[s] for s in slots]
        windows, window_pixels = self._windows(slot_states, frames)
        pixels = [p for frame_pixels in window_pixels for p in frame_pixels]
        contexts = [(state.prompt_ids + window, frame_pixels)
                    for state, window, frame_pixels in zip(slot_states, windows, window_pixels, strict=True)]
        trees = [self.tree(s.constraint) for s in slot_states] if prefix_cache else []
        tree_batch = trees if trees and all(t is not None for t in trees) else None
        with self._folded_lora() if prefix_cache else nullcontext():
            out, inputs, means, last = self._encode(slot_states, windows, pixels, prefix_cache, tree_batch)
            if tree_batch is not None:
                prefixes, log_probs, entropies = self._decode_tree(slot_states, tree_batch, out.last_hidden_state,
                                                                   last, greedy)
            elif prefix_cache:
                prefixes, log_probs, entropies = self._decode_fast(slot_states, out, inputs, greedy)
            else:
                prefixes, log_probs, entropies = self._decode_reference(slot_states, out, inputs, greedy)
        frame_counts = torch.tensor([len(c[1]) for c in contexts])
        now_means = means[frame_counts.cumsum(0) - 1]  # the current frame is each row's last
        hidden = out.last_hidden_state[:, last]
        tasks = torch.tensor([s.task for s in slot_states])
        values = self.popart.unnormalize(self.popart(self.value_features(now_means, hidden, states), tasks), tasks)
        actions, samples = [], []
        for row, (state, ids) in enumerate(zip(slot_states, prefixes, strict=True)):
            now = contexts[row][1][-1]  # the tensor the window read (the frame cache knows it by its id)
            entropies[row] /= log_num_actions(state.constraint)
            actions.append(self.to_action(state, ids))
            samples.append(Sample(contexts[row][0], contexts[row][1], tuple(ids), state.constraint, state.task,
                                  None if states is None else states[row], len(state.prompt_ids)))
            if state.history.maxlen:
                state.history.append((now, tuple(ids)))
        if prefix_cache:
            self._prune_frames()
        return StepOutput(actions, samples, log_probs, entropies, values)

    @torch.no_grad()
    def value(self, slots: Sequence[int], frames: Sequence[np.ndarray],
              states: torch.Tensor | None = None) -> torch.Tensor:
        """Unnormalised values of each slot's new frame (for bootstrapping; the windows do not advance)."""
        slot_states = [self.slots[s] for s in slots]
        windows, window_pixels = self._windows(slot_states, frames)
        pixels = [p for frame_pixels in window_pixels for p in frame_pixels]
        counts = [len(frame_pixels) for frame_pixels in window_pixels]
        with self._folded_lora():
            out, _, means, _ = self._encode(slot_states, windows, pixels, prefix_cache=True)
        tasks = torch.tensor([s.task for s in slot_states])
        features = self.value_features(means[torch.tensor(counts).cumsum(0) - 1], out.last_hidden_state[:, -1], states)
        self._prune_frames()
        return self.popart.unnormalize(self.popart(features, tasks), tasks)

    def to_action(self, state: Slot, ids: Sequence[int]) -> Action:
        return ids_to_action(self.model, state.spec, state.constraint, ids)

    # -- scoring for the update ------------------------------------------------------------------------
    def evaluate(self, samples: Sequence[Sample]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """With gradients: (log-probs, normalised entropies, normalised values) of the samples' actions."""
        scores = self.score(samples)
        states = torch.stack([s.state for s in samples]) if self.state_dim else None
        values = self.popart(self.value_features(scores.frame_means, scores.obs_hidden, states), scores.tasks)
        return scores.log_probs, scores.entropies, values

    def score(self, samples: Sequence[Sample], share_prompts: bool = True) -> Scores:
        """One teacher-forced forward of each sample's ``context + action`` (with gradients): the
        action's constrained log-prob and entropy, and the features a critic reads (:class:`Scores`).

        ``share_prompts`` (when every sample knows its ``prompt_length``): each distinct prompt of the
        batch is encoded once and its keys and values are shared by the samples that start with it
        (:meth:`_shared_prompt_forward`); the same numbers as re-encoding every row, for a fraction of
        the LM's work (a BabyAI prompt is ~65 of a sample's ~88 tokens). With LoRA dropout on, a shared
        prompt draws one dropout mask for all its samples instead of one each.
        """
        device = self.model.device
        if share_prompts and all(s.prompt_length for s in samples):
            hidden, means = self._shared_prompt_forward(samples)
        else:
            sequences, pixels = [], []
            for s in samples:
                ids = s.context_ids + list(s.action_ids)
                sequences.append(TokenSequence(ids, [IGNORE] * len(ids)))
                pixels += s.pixels
            batch = self.model.collate(sequences, pixels, pad_left=True)
            inputs = {k: v.to(device) for k, v in batch.items() if k != "labels"}
            out, means = self._forward(**inputs)
            hidden = out.last_hidden_state
        length = hidden.shape[1]  # both layouts end every row at the last column: indices count from there
        rows, cols, allowed_rows, chosen = [], [], [], []
        vocab = self.backbone.lm_head.out_features
        for row, s in enumerate(samples):
            n = len(s.action_ids)
            for k in range(n):  # the token at length - n + k is predicted at the position before it
                rows.append(row)
                cols.append(length - n - 1 + k)
                mask = torch.zeros(vocab, dtype=torch.bool)
                mask[self.allowed(s.constraint, s.action_ids[:k])] = True
                allowed_rows.append(mask)
                chosen.append(s.action_ids[k])
        rows_t = torch.tensor(rows, device=device)
        logits = self.backbone.lm_head(hidden[rows_t, torch.tensor(cols, device=device)]) / self.temperature
        token_logp, token_entropy = constrained_token_stats(logits, torch.stack(allowed_rows).to(device),
                                                            torch.tensor(chosen, device=device))
        log_probs = torch.zeros(len(samples), device=device).index_add(0, rows_t, token_logp)
        entropy = torch.zeros(len(samples), device=device).index_add(0, rows_t, token_entropy)
        entropy = entropy / torch.tensor([log_num_actions(s.constraint) for s in samples], device=device)
        last_obs = torch.tensor([length - len(s.action_ids) - 1 for s in samples], device=device)
        obs_hidden = hidden[torch.arange(len(samples), device=device), last_obs]
        counts = torch.tensor([len(s.pixels) for s in samples])
        tasks = torch.tensor([s.task for s in samples])
        return Scores(log_probs, entropy, means[counts.cumsum(0) - 1], obs_hidden, hidden[:, -1], tasks)

    def _shared_prompt_forward(self, samples: Sequence[Sample]) -> tuple[torch.Tensor, torch.Tensor]:
        """Hidden states of every sample's window + action (right-aligned) and its frames' vision means.

        The distinct prompts go through the LM once, left-padded, with gradients; each sample then reads
        its prompt's keys and values (gathered, so the gradient of every sample reaches its prompt) in the
        ``[pad | prompt | pad | window]`` layout of the rollout's prefix cache (:meth:`_encode`). The vision
        side's outputs are handed to the LM as encoder outputs, with gradients only where it trains.
        """
        from transformers import DynamicCache
        from transformers.modeling_outputs import BaseModelOutputWithPooling

        device = self.model.device
        prompt_rows: dict[tuple[int, ...], int] = {}
        rows = [prompt_rows.setdefault(tuple(s.context_ids[:s.prompt_length]), len(prompt_rows)) for s in samples]
        prompts = self.model.collate([TokenSequence(list(p), [IGNORE] * len(p)) for p in prompt_rows], [],
                                     pad_left=True)
        out = self.backbone.model(**{k: prompts[k].to(device) for k in ("input_ids", "attention_mask", "position_ids")},
                                  use_cache=True)
        index = torch.tensor(rows, device=device)
        layers = [(layer.keys.index_select(0, index), layer.values.index_select(0, index))
                  for layer in out.cache.layers]

        windows = [s.context_ids[s.prompt_length:] + list(s.action_ids) for s in samples]
        p_max, w_max = prompts["input_ids"].shape[1], max(map(len, windows))
        prompt_mask = prompts["attention_mask"][rows]
        window_lengths = torch.tensor([len(w) for w in windows])[:, None]
        mask = torch.cat([prompt_mask, (torch.arange(w_max)[None] >= w_max - window_lengths).long()], 1)
        ids = torch.tensor([[self.model.pad_id] * (w_max - len(w)) + w for w in windows], dtype=torch.long)
        positions = (mask.cumsum(1) - 1).clamp(min=0)[:, p_max:]
        mask_4d = window_attention(mask.bool(), p_max)[:, None]
        pooled, means = self._video_features([p for s in samples for p in s.pixels])
        out = self.backbone.model(input_ids=ids.to(device), attention_mask=mask_4d.to(device),
                                  position_ids=positions.to(device), mm_encoder_outputs={
                                      "video": BaseModelOutputWithPooling(pooler_output=pooled)},
                                  cache=DynamicCache(ddp_cache_data=layers), use_cache=True)
        return out.last_hidden_state, means

    def _video_features(self, pixels: Sequence[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Pooled visual tokens ``(N, tokens_per_frame, D)`` and vision means ``(N, Dv)`` of ``pixels`` (no cache);
        with gradients only where the vision side trains (:attr:`vision_trains`)."""
        device, dtype = self.model.device, next(self.backbone.parameters()).dtype
        self._frame_means = []
        with torch.set_grad_enabled(torch.is_grad_enabled() and self.vision_trains):
            out = self.backbone.model.get_video_features(torch.stack(list(pixels)).to(device, dtype), return_dict=True)
        return out.pooler_output, torch.cat(self._frame_means)

    # -- persistence -----------------------------------------------------------------------------------
    def trainable_state(self) -> dict[str, torch.Tensor]:
        """LoRA, value MLP and PopArt tensors (parameters and statistics): all that training changes."""
        names = {n for n, p in self.named_parameters() if p.requires_grad}
        return {k: v.detach().clone() for k, v in self.state_dict().items()
                if k in names or k.startswith(("popart.", "value_mlp."))}

    def merged_model(self, base: GEAModel) -> GEAModel:
        """``base`` (a fresh load of the starting checkpoint) with this actor's LoRA folded into its LLM."""
        base.backbone.load_state_dict(merged_backbone_state(self.backbone), strict=True)
        return base


def all_text_actions_log_probs(actor: GEAActorCritic, sample: Sample) -> torch.Tensor:
    """Log-probs of every valid text action of ``sample``'s trie in its context (for checks: one forward each)."""
    trie = sample.constraint
    if not isinstance(trie, TokenTrie):
        raise TypeError("enumerating actions needs a text-action trie")
    others = [Sample(sample.context_ids, sample.pixels, ids, trie, sample.task, sample.state)
              for ids in trie.sequences.values()]
    with torch.no_grad():
        log_probs, _, _ = actor.evaluate(others)
    return log_probs

