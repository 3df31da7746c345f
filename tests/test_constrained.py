"""Constrained decoding: a prefix trie over text-action token ids, and continuous action tokens."""

from __future__ import annotations

import numpy as np
import pytest

from gea_agent.constrained import (
    ContinuousConstraint,
    TokenTrie,
    constraint_for_spec,
    greedy_decode,
    valid_action_strings,
)
from gea_envs.core import EmbodimentSpec

BABYAI_ACTIONS = ("turn left", "turn right", "move forward", "pick up", "drop", "toggle", "done")


class ToyTokenizer:
    """Greedy longest-match over a small subword vocabulary (multi-token words, shared prefixes)."""

    def __init__(self):
        pieces = ["turn", " left", " right", "move", " forward", "pick", " up", " up all", "dr", "op", "to", "ggle",
                  "done", " ", "d", "o", "n", "e", "p", "t", "g", "l", "a"]
        self.vocab = {p: i + 10 for i, p in enumerate(pieces)}

    def encode(self, text: str) -> list[int]:
        ids, i = [], 0
        while i < len(text):
            piece = max((p for p in self.vocab if text.startswith(p, i)), key=len)
            ids.append(self.vocab[piece])
            i += len(piece)
        return ids


def babyai_spec() -> EmbodimentSpec:
    return EmbodimentSpec("babyai", "GoToRedBall", "navigation", "agent", "text", "discrete", "a", "x", "BabyAI",
                          "top-down", text_actions=tuple(a.title() for a in BABYAI_ACTIONS))


def test_valid_action_strings_are_the_specs_normalised_text_actions():
    assert valid_action_strings(babyai_spec()) == BABYAI_ACTIONS
    with pytest.raises(ValueError, match="continuous"):
        valid_action_strings(EmbodimentSpec("m", "t", "d", "e", "continuous", "c", "a", "x", "s", "c", action_dim=4))


def test_trie_allows_exactly_the_continuations_of_valid_actions():
    tok = ToyTokenizer()
    trie = TokenTrie.for_spec(babyai_spec(), tok.encode)
    v = tok.vocab
    assert trie.allowed_next([]) == {v["turn"], v["move"], v["pick"], v["dr"], v["to"], v["done"]}
    assert trie.allowed_next([v["turn"]]) == {v[" left"], v[" right"]}
    assert trie.allowed_next([v["dr"]]) == {v["op"]}
    assert trie.is_complete([v["turn"], v[" left"]]) and not trie.is_complete([v["turn"]])
    assert trie.allowed_next([v["turn"], v[" left"]]) == set()
    assert trie.action([v["to"], v["ggle"]]) == "toggle" and trie.action([v["to"]]) is None
    assert trie.allowed_next([v["move"], v[" left"]]) == set() and not trie.is_valid_prefix([v["move"], v[" left"]])
    mask = trie.mask([v["turn"]], 40)
    assert mask.dtype == bool and set(np.flatnonzero(mask)) == {v[" left"], v[" right"]}


def test_every_constrained_greedy_decode_is_a_valid_action():
    tok = ToyTokenizer()
    trie = TokenTrie.for_spec(babyai_spec(), tok.encode)
    rng = np.random.default_rng(0)
    decoded = set()
    for _ in range(300):
        table = rng.normal(size=(8, 40))
        ids = greedy_decode(lambda prefix, table=table: table[len(prefix)], trie)
        assert trie.is_complete(ids)
        decoded.add(trie.action(ids))
    assert decoded == set(BABYAI_ACTIONS)


def test_an_action_that_prefixes_another_needs_an_end_token():
    tok = ToyTokenizer()
    v = tok.vocab
    plain = TokenTrie.from_strings(["pick up", "pick up all"], tok.encode)
    prefix = [v["pick"], v[" up"]]
    assert tok.encode("pick up all") == [v["pick"], v[" up all"]]
    trie = TokenTrie({"pick up": [1, 2], "pick up all": [1, 2, 3]})
    assert trie.is_complete([1, 2]) and trie.allowed_next([1, 2]) == {3}  # complete yet extendable
    assert plain.is_complete(prefix)
    eos = TokenTrie({"pick up": [1, 2], "pick up all": [1, 2, 3]}, eos_id=0)
    assert not eos.is_complete([1, 2]) and eos.allowed_next([1, 2]) == {0, 3}
    assert eos.is_complete([1, 2, 0]) and eos.action([1, 2, 3, 0]) == "pick up all"
    chosen = greedy_decode(lambda p: np.array([0.0, 0, 0, 5.0]) if len(p) == 2 else np.ones(4), eos)
    assert chosen == [1, 2, 3, 0]


def test_trie_rejects_ambiguous_or_empty_actions():
    with pytest.raises(ValueError, match="same tokens"):
        TokenTrie({"a": [1], "b": [1]})
    with pytest.raises(ValueError, match="no tokens"):
        TokenTrie({"a": []})
    with pytest.raises(ValueError, match="at least one action"):
        TokenTrie({})


def test_continuous_constraint_takes_one_token_per_codebook():
    constraint = ContinuousConstraint([range(30000, 30512), range(30000, 30512)])
    assert constraint.allowed_next([]) == set(range(30000, 30512))
    assert constraint.allowed_next([30001]) == set(range(30000, 30512))
    assert constraint.allowed_next([30001, 30002]) == set() and constraint.is_complete([30001, 30002])
    assert not constraint.is_complete([30001]) and constraint.allowed_next([5]) == set()
    assert constraint.mask([30001], 30600)[30000:30512].all() and not constraint.mask([30001], 30600)[:30000].any()
    ids = greedy_decode(lambda p: np.random.default_rng(len(p)).normal(size=30600), constraint)
    assert len(ids) == 2 and constraint.is_complete(ids)


def test_constraint_for_spec_picks_the_kind(tmp_path):
    from gea_agent.tokenizer import TINY, ActionStats, ActionTokenizer

    tok = ToyTokenizer()
    assert isinstance(constraint_for_spec(babyai_spec(), tok.encode), TokenTrie)
    arm = EmbodimentSpec("m", "t", "d", "e", "continuous", "c", "a", "x", "s", "c", action_dim=4)
    stats = ActionStats.compute(np.random.default_rng(0).normal(size=(10, 4)), "minmax")
    action_tokenizer = ActionTokenizer(TINY.with_(token_layout="per_codebook"), {"m": stats})
    constraint = constraint_for_spec(arm, action_tokenizer=action_tokenizer)
    assert constraint.allowed_next([]) == set(range(30000, 30064))
    assert constraint.allowed_next([30000]) == set(range(30064, 30128))
    with pytest.raises(ValueError, match="encode"):
        constraint_for_spec(babyai_spec())
    with pytest.raises(ValueError, match="action tokenizer"):
        constraint_for_spec(arm)


# -- open text: MiniWoB's type "TEXT" -------------------------------------------------------------

@pytest.fixture(scope="module")
def ui_text():
    """A byte-level BPE (the tiny models' kind) trained on UI actions, its EOS and its byte table."""
    from gea_agent.mllm.text import token_bytes, train_bpe_tokenizer

    tokenizer = train_bpe_tokenizer(['tap 3 4', 'type "Kasie"', 'press enter', 'Enter "Kasie" into the field'],
                                    vocab_size=300)
    encode = lambda s: tokenizer.encode(s, add_special_tokens=False)  # noqa: E731
    return encode, tokenizer.eos_token_id, token_bytes(tokenizer)


def ui_constraint(ui_text, max_tokens: int = 48):
    from gea_agent.constrained import OpenTextConstraint
    from gea_envs.ui_actions import UIActionGrammar

    encode, eos, table = ui_text
    trie = TokenTrie.from_strings(UIActionGrammar(grid=(5, 5)).closed_vocabulary(), encode, eos)
    return OpenTextConstraint(trie, ("type",), table, eos, max_tokens=max_tokens)


def test_open_text_allows_typed_text_with_its_case_and_escapes(ui_text):
    encode, eos, _ = ui_text
    constraint = ui_constraint(ui_text)
    for action in ['type "Kasie"', 'type "say \\"hi\\" twice"', 'type "ünïcode"', "tap 3 4", "press enter"]:
        ids = encode(action) + [eos]
        assert all(ids[i] in constraint.allowed_next(ids[:i]) for i in range(len(ids))), action
        assert constraint.is_complete(ids) and constraint.action(ids) == action
    quoted = encode('type "Kasie"')
    assert not constraint.is_complete(quoted)  # EOS still to come
    assert constraint.allowed_next(quoted) == {eos}  # nothing after the closing quote but EOS
    assert eos not in constraint.allowed_next(encode('type "Kas'))  # no EOS inside the text
    empty = encode('type "')
    assert encode('"')[0] not in constraint.allowed_next(empty)  # the grammar refuses type ""
    assert not constraint.is_valid_prefix(encode('type Kasie'))  # the text must be quoted
    assert constraint.action(encode("tap 3") + [eos]) is None  # not an action of either part


def test_every_sampled_open_text_action_parses_and_ends_within_its_budget(ui_text):
    from gea_envs.ui_actions import UIActionGrammar

    constraint, grammar = ui_constraint(ui_text, max_tokens=12), UIActionGrammar(grid=(5, 5))
    rng, typed = np.random.default_rng(0), 0
    for _ in range(400):
        prefix: list[int] = []
        while not constraint.is_complete(prefix):
            prefix.append(int(rng.choice(sorted(constraint.allowed_next(prefix)))))
        parsed = grammar.parse(constraint.action(prefix))  # raises on anything the env would refuse
        if parsed.verb == "type":  # the budget bounds open actions (the trie bounds the closed ones)
            assert len(prefix) <= 12
            typed += 1
    assert typed > 50  # the open branch is reached, not only the closed vocabulary


def test_open_text_verbs_come_from_the_ui_grammar():
    from gea_envs.ui_actions import UIActionGrammar, open_text_verbs

    ui = EmbodimentSpec("miniwob", "enter-text", "ui", "agent", "text", "ui", "a", 'tap X Y, type "TEXT"', "Chromium",
                        "screen", text_actions=UIActionGrammar(grid=(5, 5)).closed_vocabulary())
    assert open_text_verbs(ui) == ("type",)
    assert open_text_verbs(babyai_spec()) == ()
