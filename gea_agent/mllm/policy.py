"""Acting with a GEA model: a rolling context per env, batched constrained decoding with a KV cache.

Each step, every env's sequence (prompt, the last ``c - 1`` frames with the actions taken, the new
frame) is left-padded into one batch and encoded once; the action tokens are then decoded one at
a time against the KV cache, each restricted by the env's constraint (a prefix trie over its
text actions ending in EOS, or exactly ``M`` action-tokenizer ids), so the output is always a
valid action: the paper's constrained decoding. Greedy by default; ``temperature > 0`` samples.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from gea_agent.constrained import ContinuousConstraint, OpenTextConstraint, TokenTrie
from gea_agent.mllm.model import GEAModel
from gea_agent.mllm.prompt import IGNORE, TokenSequence
from gea_envs.core import Action, EmbodimentSpec
from gea_envs.ui_actions import open_text_verbs


@dataclass
class SlotState:
    spec: EmbodimentSpec
    prompt_ids: list[int]
    constraint: TokenTrie | OpenTextConstraint | ContinuousConstraint
    history: deque = field(default_factory=deque)  # (pixels, action token ids) of earlier steps
    generator: torch.Generator | None = None


def ids_to_action(model: GEAModel, spec: EmbodimentSpec,
                  constraint: TokenTrie | OpenTextConstraint | ContinuousConstraint, ids: Sequence[int]) -> Action:
    """The env action of decoded ``ids``: the text action they spell, or the de-tokenized vector in the box."""
    if spec.action_type == "text":
        action = constraint.action(ids)
        if action is None:  # the trie makes this unreachable; kept as a loud check
            raise RuntimeError(f"decoded ids {list(ids)} are not an action of {spec.benchmark}/{spec.task}")
        return action
    tokenizer = model.action_tokenizer
    codes = tokenizer.codes_from_token_ids(np.asarray(ids)[None])
    vector = tokenizer.decode(codes, tokenizer.dataset_key(spec), action_dim=spec.action_dim)[0]
    return np.clip(vector, spec.action_low, spec.action_high).astype(np.float32)


class GEAPolicy:
    def __init__(self, model: GEAModel, temperature: float = 0.0, use_cache: bool = True):
        self.model = model.eval()
        self.temperature = temperature
        self.use_cache = use_cache
        self.slots: dict[int, SlotState] = {}
        self._constraints: dict[tuple[str, str], TokenTrie | OpenTextConstraint | ContinuousConstraint] = {}
        self.last_logits: list[torch.Tensor] = []  # masked logits of each decoded token (for tests)

    def constraint(self, spec: EmbodimentSpec) -> TokenTrie | OpenTextConstraint | ContinuousConstraint:
        key = (spec.benchmark, spec.task)
        if key not in self._constraints:
            if spec.action_type == "text":
                prompts = self.model.prompts
                trie = TokenTrie.for_spec(spec, prompts.encode_text, self.model.eos_id)
                verbs = open_text_verbs(spec)  # MiniWoB's type "TEXT": decoded token by token, not enumerable
                self._constraints[key] = (OpenTextConstraint(trie, verbs, prompts.token_bytes, self.model.eos_id)
                                          if verbs else trie)
            else:
                if self.model.action_tokenizer is None:
                    raise ValueError(f"{spec.benchmark}/{spec.task} has continuous actions; the model has no "
                                     "action tokenizer")
                if spec.benchmark not in self.model.action_tokenizer.stats:
                    raise ValueError(f"the action tokenizer has no statistics for {spec.benchmark!r} "
                                     f"(trained on {sorted(self.model.action_tokenizer.stats)})")
                self._constraints[key] = ContinuousConstraint.from_tokenizer(self.model.action_tokenizer)
        return self._constraints[key]

    def start(self, slot: int, spec: EmbodimentSpec, instruction: str, seed: int | None = None) -> None:
        generator = torch.Generator().manual_seed(int(seed)) if seed is not None else None
        self.slots[slot] = SlotState(spec, self.model.prompts.prompt_ids(spec, instruction), self.constraint(spec),
                                     deque(maxlen=self.model.config.context - 1), generator)

    # -- one step for a batch of envs ---------------------------------------------------------------
    def _batch(self, slots: Sequence[int],
               frames: Sequence[np.ndarray]) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """The left-padded batch of every slot's context + new frame, and the new frames' pixels."""
        current = self.model.pixels(frames)  # earlier frames are kept as pixels in the history
        sequences, pixels = [], []
        frame_ids = self.model.prompts.frame_ids()
        for slot, now in zip(slots, current, strict=True):
            state = self.slots[slot]
            ids = list(state.prompt_ids)
            for past_pixels, action_ids in state.history:
                ids += frame_ids + list(action_ids)
                pixels.append(past_pixels)
            ids += frame_ids
            pixels.append(now)
            sequences.append(TokenSequence(ids, [IGNORE] * len(ids)))
        return self.model.collate(sequences, pixels, pad_left=True), current

    def _choose(self, logits: torch.Tensor, state: SlotState, prefix: list[int]) -> int:
        allowed = sorted(state.constraint.allowed_next(prefix))
        if not allowed:
            raise RuntimeError(f"no valid continuation of {prefix} for {state.spec.benchmark}/{state.spec.task}")
        masked = torch.full_like(logits, float("-inf"))
        masked[allowed] = logits[allowed]
        self.last_logits.append(masked)
        if self.temperature > 0:
            probs = torch.softmax(masked / self.temperature, dim=-1)
            return int(torch.multinomial(probs, 1, generator=state.generator))
        return int(torch.argmax(masked))

    @torch.no_grad()
    def decode(self, slots: Sequence[int], frames: Sequence[np.ndarray]) -> list[list[int]]:
        """The action token ids chosen for each slot's new frame (does not advance the history)."""
        return self._decode(slots, frames)[0]

    def _decode(self, slots: Sequence[int], frames: Sequence[np.ndarray]) -> tuple[list[list[int]], torch.Tensor]:
        batch, current = self._batch(slots, frames)
        backbone, device = self.model.backbone, self.model.device
        inputs = {k: v.to(device) for k, v in batch.items() if k != "labels"}
        states = [self.slots[s] for s in slots]
        prefixes: list[list[int]] = [[] for _ in slots]
        done = [s.constraint.is_complete([]) for s in states]
        self.last_logits = []
        out = backbone(**inputs, use_cache=self.use_cache, logits_to_keep=1)
        for _ in range(64):
            logits = out.logits[:, -1].float().cpu()
            chosen = []
            for row, state in enumerate(states):
                if not done[row]:
                    prefixes[row].append(self._choose(logits[row], state, prefixes[row]))
                    done[row] = state.constraint.is_complete(prefixes[row])
                chosen.append(prefixes[row][-1] if prefixes[row] else self.model.pad_id)
            if all(done):
                return prefixes, current
            step = torch.tensor(chosen, device=device)[:, None]
            position = inputs["position_ids"][:, -1:] + 1
            inputs["attention_mask"] = torch.cat([inputs["attention_mask"], torch.ones_like(step)], dim=1)
            inputs["position_ids"] = torch.cat([inputs["position_ids"], position], dim=1)
            if self.use_cache:
                out = backbone(input_ids=step, attention_mask=inputs["attention_mask"], position_ids=position,
                               cache=out.cache, use_cache=True, logits_to_keep=1)
            else:  # recompute everything: the reference that the cached path must equal
                inputs["input_ids"] = torch.cat([inputs["input_ids"], step], dim=1)
                out = backbone(**inputs, use_cache=False, logits_to_keep=1)
        raise RuntimeError("an action took more than 64 tokens")

    def to_action(self, state: SlotState, ids: Sequence[int]) -> Action:
        return ids_to_action(self.model, state.spec, state.constraint, ids)

    def act(self, slots: Sequence[int], frames: Sequence[np.ndarray]) -> list[Action]:
        """One action per slot for its new frame; the frame and action join that slot's context."""
        with torch.no_grad():
            decoded, pixels = self._decode(slots, frames)
        actions = []
        for slot, ids, now in zip(slots, decoded, pixels, strict=True):
            state = self.slots[slot]
            actions.append(self.to_action(state, ids))
            if state.history.maxlen:
                state.history.append((now, tuple(ids)))
        return actions
