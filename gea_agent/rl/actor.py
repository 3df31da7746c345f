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
  actions ending in EOS, or exactly ``M`` action-token ids. Sampling at temperature 1 returns each
  action's log-prob among the valid actions (the sum of the constrained token log-probs along its
  path) and the summed token entropies.
* **Prefix cache**: the prompt (embodiment + instruction) is constant within an episode, so its KV
  cache is computed once per episode (and again after each PPO update, since LoRA changed the
  weights) and every step encodes only the rolling window of frames and actions after it.
  Rows of different prompt and window lengths are laid out ``[pad | prompt | pad | window]`` with
  the attention mask zero on pads and positions counted over real tokens, which is exactly what
  the left-padded full re-encoding computes (a test checks the logits within 1e-4).
* **Scoring** (:meth:`GEAActorCritic.evaluate`): one teacher-forced forward of ``context + action``
  with gradients, the same masks, so the PPO ratio compares like with like.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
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

LORA_TARGET = r".*language_model.*\.(q_proj|k_proj|v_proj|o_proj|gate_proj|up_proj|down_proj)"
MAX_ACTION_TOKENS = 64


def add_lora(model: GEAModel, r: int, alpha: int, dropout: float, target: str = LORA_TARGET) -> Any:
    """Freeze every weight of ``model`` and inject LoRA adapters into the modules matching ``target``.

    ``peft`` injects in place: ``model.backbone`` keeps its identity (and GEAModel's hooks), its
    matched ``Linear`` layers become ``lora.Linear``. Returns the ``PeftModel`` (for merging).
    """
    from peft import LoraConfig, get_peft_model

    for p in model.parameters():
        p.requires_grad_(False)
    peft_model = get_peft_model(model.backbone, LoraConfig(r=r, lora_alpha=alpha, lora_dropout=dropout,
                                                           target_modules=target, bias="none"))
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


@dataclass
class StepOutput:
    actions: list[Action]
    samples: list[Sample]
    log_probs: torch.Tensor  # (B,) of each action among the valid actions
    entropies: torch.Tensor  # (B,) normalised: summed token entropies / log |A|
    values: torch.Tensor  # (B,) unnormalised (PopArt statistics of now)


class GEAActorCritic(nn.Module):
    def __init__(self, model: GEAModel, num_tasks: int, lora_r: int = 128, lora_alpha: int = 32,
                 lora_dropout: float = 0.1, lora_target: str = LORA_TARGET, value_hidden: int = 2048,
                 value_layers: int = 4, state_dim: int = 0, popart_beta: float = 0.01):
        super().__init__()
        if value_layers < 2:
            raise ValueError(f"the value MLP needs >= 2 layers (hidden + PopArt output), got {value_layers}")
        self.model = model
        self.peft = [add_lora(model, lora_r, lora_alpha, lora_dropout, lora_target)]  # a list: not a submodule twice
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
        self.last_logits: list[torch.Tensor] = []  # each decoded token's logits restricted to the valid ids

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
        """Drop every cached prompt: the weights changed (a PPO update), so the caches are stale."""
        for state in self.slots.values():
            state.prefix = None

    # -- acting ----------------------------------------------------------------------------------------
    def _window(self, state: Slot, now: torch.Tensor) -> tuple[list[int], list[torch.Tensor]]:
        ids: list[int] = []
        pixels: list[torch.Tensor] = []
        frame = self.model.prompts.frame_ids()
        for past_pixels, action_ids in state.history:
            ids += frame + list(action_ids)
            pixels.append(past_pixels)
        return ids + frame, [*pixels, now]

    def _encode(self, states: Sequence[Slot], windows: Sequence[list[int]], pixels: list[torch.Tensor],
                prefix_cache: bool) -> tuple[Any, dict[str, torch.Tensor], torch.Tensor]:
        """The forward over every row's context; returns (output, inputs for decoding on, frame means)."""
        device = self.model.device
        dtype = next(self.backbone.parameters()).dtype
        videos = torch.stack(pixels).to(device, dtype)
        if not prefix_cache:  # the reference: re-encode prompt + window, left-padded (GEAPolicy's layout)
            sequences = [TokenSequence(s.prompt_ids + w, [IGNORE] * (len(s.prompt_ids) + len(w)))
                         for s, w in zip(states, windows, strict=True)]
            batch = self.model.collate(sequences, [], pad_left=True)
            inputs = {k: batch[k].to(device) for k in ("input_ids", "attention_mask", "position_ids")}
            out, means = self._forward(**inputs, pixel_values_videos=videos, use_cache=True)
            return out, inputs, means
        from transformers import DynamicCache

        prefixes = [self._prefix(s) for s in states]
        rows, p_max, w_max = len(states), max(len(s.prompt_ids) for s in states), max(map(len, windows))
        mask = torch.zeros(rows, p_max + w_max, dtype=torch.long)
        ids = torch.full((rows, w_max), self.model.pad_id, dtype=torch.long)
        for row, (state, window) in enumerate(zip(states, windows, strict=True)):
            mask[row, p_max - len(state.prompt_ids): p_max] = 1
            mask[row, p_max + w_max - len(window):] = 1
            ids[row, w_max - len(window):] = torch.tensor(window)
        positions = (mask.cumsum(1) - 1).clamp(min=0)[:, p_max:]
        layers = []
        for layer in range(len(prefixes[0])):
            keys, values = prefixes[0][layer]
            k_pad = keys.new_zeros(rows, keys.shape[1], p_max, keys.shape[3])
            v_pad = values.new_zeros(rows, values.shape[1], p_max, values.shape[3])
            for row, prefix in enumerate(prefixes):
                length = prefix[layer][0].shape[2]
                k_pad[row, :, p_max - length:] = prefix[layer][0][0]
                v_pad[row, :, p_max - length:] = prefix[layer][1][0]
            layers.append((k_pad, v_pad))
        inputs = {"input_ids": ids.to(device), "attention_mask": mask.to(device), "position_ids": positions.to(device)}
        out, means = self._forward(**inputs, pixel_values_videos=videos, cache=DynamicCache(ddp_cache_data=layers),
                                   use_cache=True)
        return out, inputs, means

    @torch.no_grad()
    def act(self, slots: Sequence[int], frames: Sequence[np.ndarray], states: torch.Tensor | None = None,
            greedy: bool = False, prefix_cache: bool = True) -> StepOutput:
        """Sample (or, ``greedy``, take the argmax of) one constrained action per slot; advance the windows."""
        current = self.model.pixels(frames)
        slot_states = [self.slots[s] for s in slots]
        windows, pixels, contexts = [], [], []
        for state, now in zip(slot_states, current, strict=True):
            window, window_pixels = self._window(state, now)
            windows.append(window)
            pixels += window_pixels
            contexts.append((state.prompt_ids + window, window_pixels))
        out, inputs, means = self._encode(slot_states, windows, pixels, prefix_cache)
        frame_counts = torch.tensor([len(c[1]) for c in contexts])
        now_means = means[frame_counts.cumsum(0) - 1]  # the current frame is each row's last
        hidden = out.last_hidden_state[:, -1]
        values = self.popart.unnormalize(
            self.popart(self.value_features(now_means, hidden, states), torch.tensor([s.task for s in slot_states])),
            torch.tensor([s.task for s in slot_states]))
        prefixes: list[list[int]] = [[] for _ in slots]
        log_probs = torch.zeros(len(slots))
        entropies = torch.zeros(len(slots))
        done = [s.constraint.is_complete([]) for s in slot_states]
        self.last_logits = []
        cache = out.cache
        for _ in range(MAX_ACTION_TOKENS):
            logits = self.backbone.lm_head(hidden).float().cpu()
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
        actions, samples = [], []
        for row, (state, ids, now) in enumerate(zip(slot_states, prefixes, current, strict=True)):
            entropies[row] /= log_num_actions(state.constraint)
            actions.append(self.to_action(state, ids))
            samples.append(Sample(contexts[row][0], contexts[row][1], tuple(ids), state.constraint, state.task,
                                  None if states is None else states[row]))
            if state.history.maxlen:
                state.history.append((now, tuple(ids)))
        return StepOutput(actions, samples, log_probs, entropies, values)

    @torch.no_grad()
    def value(self, slots: Sequence[int], frames: Sequence[np.ndarray],
              states: torch.Tensor | None = None) -> torch.Tensor:
        """Unnormalised values of each slot's new frame (for bootstrapping; the windows do not advance)."""
        current = self.model.pixels(frames)
        slot_states = [self.slots[s] for s in slots]
        windows, pixels, counts = [], [], []
        for state, now in zip(slot_states, current, strict=True):
            window, window_pixels = self._window(state, now)
            windows.append(window)
            pixels += window_pixels
            counts.append(len(window_pixels))
        out, _, means = self._encode(slot_states, windows, pixels, prefix_cache=True)
        tasks = torch.tensor([s.task for s in slot_states])
        features = self.value_features(means[torch.tensor(counts).cumsum(0) - 1], out.last_hidden_state[:, -1], states)
        return self.popart.unnormalize(self.popart(features, tasks), tasks)

    def to_action(self, state: Slot, ids: Sequence[int]) -> Action:
        return ids_to_action(self.model, state.spec, state.constraint, ids)

    # -- scoring for the update ------------------------------------------------------------------------
    def evaluate(self, samples: Sequence[Sample]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """With gradients: (log-probs, normalised entropies, normalised values) of the samples' actions."""
        sequences, pixels = [], []
        for s in samples:
            ids = s.context_ids + list(s.action_ids)
            sequences.append(TokenSequence(ids, [IGNORE] * len(ids)))
            pixels += s.pixels
        batch = self.model.collate(sequences, pixels, pad_left=True)
        device = self.model.device
        inputs = {k: v.to(device) for k, v in batch.items() if k != "labels"}
        out, means = self._forward(**inputs)
        hidden = out.last_hidden_state
        length = hidden.shape[1]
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
        logits = self.backbone.lm_head(hidden[rows_t, torch.tensor(cols, device=device)])
        token_logp, token_entropy = constrained_token_stats(logits, torch.stack(allowed_rows).to(device),
                                                            torch.tensor(chosen, device=device))
        log_probs = torch.zeros(len(samples), device=device).index_add(0, rows_t, token_logp)
        entropy = torch.zeros(len(samples), device=device).index_add(0, rows_t, token_entropy)
        entropy = entropy / torch.tensor([log_num_actions(s.constraint) for s in samples], device=device)
        last_obs = torch.tensor([length - len(s.action_ids) - 1 for s in samples], device=device)
        obs_hidden = hidden[torch.arange(len(samples), device=device), last_obs]
        counts = torch.tensor([len(s.pixels) for s in samples])
        states = torch.stack([s.state for s in samples]) if self.state_dim else None
        tasks = torch.tensor([s.task for s in samples])
        values = self.popart(self.value_features(means[counts.cumsum(0) - 1], obs_hidden, states), tasks)
        return log_probs, entropy, values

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

