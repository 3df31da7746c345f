"""Constrained decoding of actions: only token sequences of valid actions can be generated.

Paper, Stage 2: *"we use constrained decoding to force the autoregressive action sampling to be
within the action space for the environment. For continuous action tasks, this amounts to
constraining the output to the learned continuous action tokens. For the discrete control tasks
this amounts to constraining the output to the valid language actions."*

* :class:`TokenTrie` -- a prefix trie over the token ids of a spec's valid text actions, built
  with any tokenizer callable ``encode(str) -> list[int]``.
* :class:`ContinuousConstraint` -- exactly ``M`` action tokens, position ``m`` from codebook ``m``'s ids.

Both answer ``allowed_next(prefix_ids) -> set[int]`` and ``is_complete(prefix_ids)``;
:func:`greedy_decode` runs either against a scoring function.

>>> words = {"turn": 1, "left": 2, "right": 3, "pick": 4, "up": 5}
>>> trie = TokenTrie.from_strings(["turn left", "turn right", "pick up"], lambda s: [words[w] for w in s.split()])
>>> sorted(trie.allowed_next([])), sorted(trie.allowed_next([1])), trie.is_complete([1, 3])
([1, 4], [2, 3], True)
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from gea_envs.core import EmbodimentSpec, normalize_text_action


class ActionConstraint(Protocol):
    def allowed_next(self, prefix_ids: Sequence[int]) -> set[int]: ...

    def is_complete(self, prefix_ids: Sequence[int]) -> bool: ...


def valid_action_strings(spec: EmbodimentSpec) -> tuple[str, ...]:
    """The text actions of a spec in their canonical (normalised) form, the strings the agent emits."""
    if spec.action_type != "text":
        raise ValueError(f"{spec.benchmark}/{spec.task} has continuous actions, not text actions")
    return tuple(normalize_text_action(a) for a in spec.text_actions)


class TokenTrie:
    """A prefix trie of token-id sequences, each standing for one action string.

    Args:
        sequences: ``{action: token ids}``.
        eos_id: if given, appended to every sequence, so an action that is a prefix of another
            ("pick up" / "pick up all") ends unambiguously when the model emits ``eos_id``.
            Without it such a prefix is both complete and extendable (``allowed_next`` non-empty).
    """

    _END = -1  # key of the action stored at a node

    def __init__(self, sequences: Mapping[str, Sequence[int]], eos_id: int | None = None):
        if not sequences:
            raise ValueError("a trie needs at least one action")
        self.eos_id = eos_id
        self.root: dict[int, Any] = {}
        self.sequences: dict[str, tuple[int, ...]] = {}
        for action, ids in sequences.items():
            ids = tuple(int(i) for i in ids) + ((eos_id,) if eos_id is not None else ())
            if not ids:
                raise ValueError(f"action {action!r} has no tokens")
            node = self.root
            for token in ids:
                node = node.setdefault(token, {})
            if self._END in node:
                raise ValueError(f"actions {node[self._END]!r} and {action!r} have the same tokens {list(ids)}")
            node[self._END] = action
            self.sequences[action] = ids

    @classmethod
    def from_strings(cls, actions: Iterable[str], encode: Callable[[str], Sequence[int]],
                     eos_id: int | None = None) -> TokenTrie:
        """Tokenise each action with ``encode`` (e.g. ``lambda s: tok.encode(s, add_special_tokens=False)``)."""
        return cls({a: list(encode(a)) for a in actions}, eos_id=eos_id)

    @classmethod
    def for_spec(cls, spec: EmbodimentSpec, encode: Callable[[str], Sequence[int]],
                 eos_id: int | None = None) -> TokenTrie:
        return cls.from_strings(valid_action_strings(spec), encode, eos_id)

    def _node(self, prefix_ids: Sequence[int]) -> dict[int, Any] | None:
        node = self.root
        for token in prefix_ids:
            node = node.get(int(token))
            if node is None:
                return None
        return node

    def allowed_next(self, prefix_ids: Sequence[int]) -> set[int]:
        """Token ids that extend ``prefix_ids`` towards a valid action (empty if it is not a valid prefix)."""
        node = self._node(prefix_ids)
        return set() if node is None else {t for t in node if t != self._END}

    def is_complete(self, prefix_ids: Sequence[int]) -> bool:
        """Whether ``prefix_ids`` is exactly the token sequence of a valid action."""
        node = self._node(prefix_ids)
        return node is not None and self._END in node

    def is_valid_prefix(self, prefix_ids: Sequence[int]) -> bool:
        return self._node(prefix_ids) is not None

    def action(self, ids: Sequence[int]) -> str | None:
        """The action whose tokens are ``ids``, else None."""
        node = self._node(ids)
        return None if node is None else node.get(self._END)

    def mask(self, prefix_ids: Sequence[int], vocab_size: int) -> np.ndarray:
        """Boolean ``(vocab_size,)`` of the allowed next ids (to add ``-inf`` to the logits elsewhere)."""
        mask = np.zeros(vocab_size, dtype=bool)
        allowed = list(self.allowed_next(prefix_ids))
        if allowed:
            mask[allowed] = True
        return mask


class ContinuousConstraint:
    """Exactly ``num_codebooks`` tokens; token ``m`` from ``allowed(m)`` (an action tokenizer's ids)."""

    def __init__(self, allowed: Sequence[range]):
        self.positions = [range(r.start, r.stop) for r in allowed]

    @classmethod
    def from_tokenizer(cls, tokenizer: Any) -> ContinuousConstraint:
        """From an :class:`~gea_agent.tokenizer.ActionTokenizer` (``allowed_token_ids(m)``)."""
        return cls([tokenizer.allowed_token_ids(m) for m in range(tokenizer.num_codebooks)])

    def _valid(self, prefix_ids: Sequence[int]) -> bool:
        return len(prefix_ids) <= len(self.positions) and all(
            int(t) in self.positions[m] for m, t in enumerate(prefix_ids))

    def allowed_next(self, prefix_ids: Sequence[int]) -> set[int]:
        if not self._valid(prefix_ids) or len(prefix_ids) == len(self.positions):
            return set()
        return set(self.positions[len(prefix_ids)])

    def is_complete(self, prefix_ids: Sequence[int]) -> bool:
        return len(prefix_ids) == len(self.positions) and self._valid(prefix_ids)

    def mask(self, prefix_ids: Sequence[int], vocab_size: int) -> np.ndarray:
        mask = np.zeros(vocab_size, dtype=bool)
        if self._valid(prefix_ids) and len(prefix_ids) < len(self.positions):
            r = self.positions[len(prefix_ids)]
            mask[r.start: r.stop] = True
        return mask


def constraint_for_spec(spec: EmbodimentSpec, encode: Callable[[str], Sequence[int]] | None = None,
                        action_tokenizer: Any = None, eos_id: int | None = None) -> TokenTrie | ContinuousConstraint:
    """The constraint of an embodiment: a :class:`TokenTrie` of its text actions (needs ``encode``) or a
    :class:`ContinuousConstraint` of the action tokenizer's ids (needs ``action_tokenizer``)."""
    if spec.action_type == "text":
        if encode is None:
            raise ValueError("text actions need the LLM tokenizer's encode callable")
        return TokenTrie.for_spec(spec, encode, eos_id)
    if action_tokenizer is None:
        raise ValueError("continuous actions need the action tokenizer")
    return ContinuousConstraint.from_tokenizer(action_tokenizer)


def greedy_decode(score: Callable[[list[int]], np.ndarray], constraint: ActionConstraint, max_tokens: int = 64,
                  stop_when_complete: bool = True) -> list[int]:
    """Pick the best-scoring allowed token until the sequence is complete (or no token is allowed).

    ``score(prefix) -> (vocab,)`` logits. With ``stop_when_complete`` (default) a complete
    sequence ends decoding even if it could be extended (use an ``eos_id`` trie to let the model choose).
    """
    prefix: list[int] = []
    for _ in range(max_tokens):
        if stop_when_complete and constraint.is_complete(prefix):
            break
        allowed = constraint.allowed_next(prefix)
        if not allowed:
            break
        logits = np.asarray(score(prefix), dtype=np.float64)
        candidates = sorted(allowed)
        prefix.append(candidates[int(np.argmax(logits[candidates]))])
    return prefix
