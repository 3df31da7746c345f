"""The tiny models' text tokenizer spells numbers one digit at a time (as Qwen2 does), and an older
checkpoint's tokenizer can be made to (``split_digits``) without changing any id."""

from __future__ import annotations

import pytest

pytest.importorskip("tokenizers")

from gea_agent.mllm.text import load_text_tokenizer, split_digits, splits_digits, train_bpe_tokenizer  # noqa: E402

# A UI corpus where " 2x" is frequent enough for BPE to merge " 2" (MiniWoB's taps centre on the 50-patch grid).
CORPUS = [f"tap {x} {y}" for x in range(18, 30) for y in range(20, 28)] + ["go to the red ball", "tap 37 41"]
DIGIT_FREE = ["go to the red ball", "pick up the key", 'type "hello"', "scroll up"]


def tokens(tokenizer, text: str) -> list[str]:
    return tokenizer.convert_ids_to_tokens(tokenizer.encode(text, add_special_tokens=False))


def test_a_new_tokenizer_spells_every_number_the_same_way():
    tokenizer = train_bpe_tokenizer(CORPUS, vocab_size=300)
    assert splits_digits(tokenizer)
    assert tokens(tokenizer, "tap 24 37")[-6:] == ["Ġ", "2", "4", "Ġ", "3", "7"]


def test_without_splitting_the_merges_spell_a_column_two_ways():
    # What the tiny checkpoints before session 23 do (theirs: " 24" is " 2" "4" but " 37" is " " "3" "7";
    # this corpus's merges go further): a frequent number is one token, a rare one is spelled out.
    tokenizer = train_bpe_tokenizer(CORPUS, vocab_size=300, split_digits=False)
    assert not splits_digits(tokenizer)
    assert tokens(tokenizer, "tap 24 37") == ["tap", "Ġ24", "Ġ37"]
    assert tokens(tokenizer, "tap 48 49")[-3:] != ["Ġ48", "Ġ49"]


def test_split_digits_respells_numbers_only_and_survives_saving(tmp_path):
    old = train_bpe_tokenizer(CORPUS, vocab_size=300, split_digits=False)
    before = {text: old.encode(text, add_special_tokens=False) for text in DIGIT_FREE}
    vocab = old.get_vocab()
    assert split_digits(old) is True
    assert split_digits(old) is False  # already splits: nothing to do
    assert old.get_vocab() == vocab
    assert {text: old.encode(text, add_special_tokens=False) for text in DIGIT_FREE} == before
    assert tokens(old, "tap 24 37")[-6:] == ["Ġ", "2", "4", "Ġ", "3", "7"]
    assert old.decode(old.encode("tap 24 37", add_special_tokens=False)) == "tap 24 37"
    old.save_pretrained(tmp_path)
    assert splits_digits(load_text_tokenizer(tmp_path))
