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


def _mask_of(allowed: set[int], vocab_size: int) -> np.ndarray:
    mask = np.zeros(vocab_size, dtype=bool)
    if allowed:
        mask[list(allowed)] = True
    return mask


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
        return _mask_of(self.allowed_next(prefix_ids), vocab_size)


_EMPTY, _TEXT, _ESCAPE, _CLOSED = range(4)  # where an open action's quoted text stands
_QUOTE, _BACKSLASH = ord('"'), ord("\\")


def _advance(state: int, data: bytes) -> int | None:
    """The quoted-text state after ``data`` (None: not a valid continuation, e.g. text after the closing quote)."""
    for byte in data:
        if state == _CLOSED:
            return None
        if state == _ESCAPE:
            state = _TEXT
        elif byte == _BACKSLASH:
            state = _ESCAPE
        elif byte == _QUOTE:
            if state == _EMPTY:  # the grammar refuses empty text
                return None
            state = _CLOSED
        else:
            state = _TEXT
    return state


class OpenTextConstraint:
    """A :class:`TokenTrie` of the closed actions plus open forms ``VERB "TEXT"`` (MiniWoB's ``type``).

    The closed part of a UI action language (every ``tap X Y``, ``press KEY``, ...) is finite and a
    trie enumerates it; ``type "TEXT"`` is not. Its text is decoded byte by byte: any token whose
    bytes keep the sequence a prefix of ``VERB "`` + text + ``"`` is allowed (``\\"`` and ``\\\\``
    escape inside the quotes, as the grammar parses them), then EOS. The text's tokens are the LLM
    tokenizer's own, so the model can copy an instruction's words in the tokens it read them in.

    Args:
        closed: the trie of the closed actions, ending in ``eos_id``.
        verbs: the open verbs (``("type",)``; AndroidControl adds ``"open"``).
        token_bytes: each text token id's bytes (None for special tokens: never inside text).
        eos_id: ends an open action after its closing quote.
        max_tokens: an open action's token budget, EOS included: near it only the closing quote is allowed,
            so decoding always ends.
    """

    def __init__(self, closed: TokenTrie, verbs: Sequence[str], token_bytes: Sequence[bytes | None], eos_id: int,
                 max_tokens: int = 48):
        if closed.eos_id != eos_id:
            raise ValueError("the closed trie must end its actions with the same eos_id")
        if not verbs:
            raise ValueError("an open-text constraint needs at least one open verb")
        if max_tokens < 8:
            raise ValueError(f"max_tokens {max_tokens} leaves no room for a verb, quotes and text")
        self.closed, self.eos_id, self.max_tokens = closed, eos_id, max_tokens
        self.headers = tuple(f'{verb} "'.encode() for verb in verbs)
        self.token_bytes = {i: b for i, b in enumerate(token_bytes) if b and i != eos_id}
        if b'"' not in self.token_bytes.values():
            raise ValueError('the tokenizer has no token for a lone \'"\': an open action could not be closed')
        self._body = {state: {i: nxt for i, b in self.token_bytes.items() if (nxt := _advance(state, b)) is not None}
                      for state in (_EMPTY, _TEXT, _ESCAPE)}
        self._header_cache: dict[bytes, set[int]] = {}

    def _open_state(self, prefix_ids: Sequence[int]) -> tuple[str, Any] | None:
        """``("header", bytes)`` inside ``VERB "``, ``("body", state)`` after it, or None off the open forms."""
        parts = [self.token_bytes.get(int(t)) for t in prefix_ids]
        if any(p is None for p in parts):
            return None
        return self._open_state_of(b"".join(parts))  # type: ignore[arg-type]

    def _open_next(self, prefix_ids: Sequence[int]) -> set[int]:
        if prefix_ids and int(prefix_ids[-1]) == self.eos_id:
            return set()
        where = self._open_state(prefix_ids)
        if where is None:
            return set()
        kind, value = where
        if kind == "header":
            if value not in self._header_cache:
                self._header_cache[value] = {i for i, b in self.token_bytes.items()
                                             if self._open_state_of(value + b) is not None}
            return set(self._header_cache[value])
        if value == _CLOSED:
            return {self.eos_id}
        allowed = self._body[value]
        room = self.max_tokens - len(prefix_ids) - 1  # tokens left before EOS
        if room <= 1:  # only a closing token now
            return {i for i, nxt in allowed.items() if nxt == _CLOSED}
        if room <= 3:  # no escape that could leave the text unclosable
            return {i for i, nxt in allowed.items() if nxt != _ESCAPE}
        return set(allowed)

    def _open_state_of(self, data: bytes) -> tuple[str, Any] | None:
        """The open-form state of the bytes decoded so far (see :meth:`_open_state`)."""
        for header in self.headers:
            if len(data) < len(header) and header.startswith(data):
                return "header", data
            if data.startswith(header):
                state = _advance(_EMPTY, data[len(header):])
                return None if state is None else ("body", state)
        return None

    def allowed_next(self, prefix_ids: Sequence[int]) -> set[int]:
        return self.closed.allowed_next(prefix_ids) | self._open_next(prefix_ids)

    def is_complete(self, prefix_ids: Sequence[int]) -> bool:
        return self.closed.is_complete(prefix_ids) or self._open_complete(prefix_ids)

    def _open_complete(self, prefix_ids: Sequence[int]) -> bool:
        if not prefix_ids or int(prefix_ids[-1]) != self.eos_id:
            return False
        return self._open_state(prefix_ids[:-1]) == ("body", _CLOSED)

    def is_valid_prefix(self, prefix_ids: Sequence[int]) -> bool:
        return (self.closed.is_valid_prefix(prefix_ids) or self._open_state(prefix_ids) is not None
                or self._open_complete(prefix_ids))

    def action(self, ids: Sequence[int]) -> str | None:
        """The action ``ids`` spell: a closed action, the decoded open one, else None."""
        closed = self.closed.action(ids)
        if closed is not None or not self._open_complete(ids):
            return closed
        return b"".join(self.token_bytes[int(t)] for t in ids[:-1]).decode("utf-8", errors="replace")

    def mask(self, prefix_ids: Sequence[int], vocab_size: int) -> np.ndarray:
        return _mask_of(self.allowed_next(prefix_ids), vocab_size)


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
