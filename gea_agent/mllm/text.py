"""The LLM's text tokenizer: a byte-level BPE trained offline for the tiny configs, or a checkpoint's own.

No tokenizer can be downloaded here, so the tiny models get one trained with ``tokenizers`` in
milliseconds on the texts they will read (the paper's prompt filled from every embodiment spec, the
instructions and the text actions of the training data). Byte-level BPE encodes any string, so
unseen test instructions still tokenise. A real LLaVA-OneVision checkpoint brings its own Qwen2
tokenizer (``AutoTokenizer.from_pretrained(path)``) and its ``<video>`` token.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

PAD = "<pad>"
EOS = "<|endoftext|>"  # also ends every text action, so "pick up" and "pick up all" stay distinct
VIDEO = "<video>"  # LLaVA-OV's placeholder of one frame's visual tokens
IMAGE = "<image>"
SPECIAL_TOKENS = (PAD, EOS, VIDEO, IMAGE)


def _pre_tokenizer(split_digits: bool) -> Any:
    from tokenizers import pre_tokenizers

    byte_level = pre_tokenizers.ByteLevel(add_prefix_space=False)
    if not split_digits:
        return byte_level
    return pre_tokenizers.Sequence([pre_tokenizers.Digits(individual_digits=True), byte_level])


def train_bpe_tokenizer(texts: Iterable[str], vocab_size: int = 2048, split_digits: bool = True) -> Any:
    """A ``PreTrainedTokenizerFast`` with byte-level BPE merges learned from ``texts``.

    ``split_digits``: every digit is its own token and the space before a number its own, as in
    Qwen2's tokenizer (LLaVA-OV's). Why (docs/gea.md, session 23): without it the merges of a small
    corpus make ``" 24"`` the tokens ``" 2" "4"`` but ``" 37"`` the tokens ``" " "3" "7"``, so a UI
    tap's column is spelled two ways depending on its first digit. A tap probe of click-test's column
    (three seeds, the prior 0.27) read 0.40 / 0.28 / 0.20 with those merges, 0.78 / 0.28 / 0.49 with the
    digits split, and 0.74 / 0.52 / 0.78 through linear heads on the same hidden state.
    """
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    tokenizer = Tokenizer(models.BPE())
    tokenizer.pre_tokenizer = _pre_tokenizer(split_digits)
    tokenizer.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=vocab_size, special_tokens=list(SPECIAL_TOKENS), show_progress=False,
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet())
    tokenizer.train_from_iterator(list(texts), trainer)
    return PreTrainedTokenizerFast(tokenizer_object=tokenizer, pad_token=PAD, eos_token=EOS,
                                   extra_special_tokens={"video_token": VIDEO, "image_token": IMAGE})


DIGIT_CHECK = "tap 24 37 type 1905"


def splits_digits(tokenizer: Any) -> bool:
    """Whether ``tokenizer`` gives every digit its own token (Qwen2's and new tiny tokenizers do)."""
    tokens = tokenizer.convert_ids_to_tokens(tokenizer.encode(DIGIT_CHECK, add_special_tokens=False))
    digits = [t for t in tokens if any(c.isdigit() for c in t)]
    return len(digits) == sum(c.isdigit() for c in DIGIT_CHECK) and all(len(t) == 1 for t in digits)


def split_digits(tokenizer: Any) -> bool:
    """Make a byte-level BPE ``tokenizer`` (a tiny checkpoint's, trained before session 23) split digits
    as :func:`train_bpe_tokenizer` now does, in place. The vocabulary and every id stay; only texts with
    digits encode differently (into tokens that already exist: the ten digits and the space), and a merge
    such as ``" 2"`` is no longer produced. Returns False when it already splits them (nothing to do)."""
    if splits_digits(tokenizer):
        return False
    backend = getattr(tokenizer, "_tokenizer", None)
    if backend is None or type(backend.pre_tokenizer).__name__ != "ByteLevel":
        raise ValueError(f"split_digits: {type(tokenizer).__name__} is not a byte-level BPE tokenizer with a "
                         f"ByteLevel pre-tokenizer (has {getattr(backend, 'pre_tokenizer', None)!r})")
    backend.pre_tokenizer = _pre_tokenizer(True)
    if not splits_digits(tokenizer):
        raise ValueError("split_digits: the tokenizer still merges digits (its vocabulary lacks a single digit?)")
    return True


def load_text_tokenizer(path: str | Path) -> Any:
    from transformers import AutoTokenizer

    return AutoTokenizer.from_pretrained(str(path))


def special_ids(tokenizer: Any) -> dict[str, int]:
    """``pad``, ``eos``, ``video`` and ``image`` token ids (errors name a missing one)."""
    ids = {}
    for name, token in (("pad", tokenizer.pad_token or EOS), ("eos", tokenizer.eos_token),
                        ("video", VIDEO), ("image", IMAGE)):
        token_id = tokenizer.convert_tokens_to_ids(token) if token is not None else None
        if token_id is None or token_id == tokenizer.unk_token_id:
            raise ValueError(f"the text tokenizer has no {name} token {token!r}")
        ids[name] = int(token_id)
    return ids


def token_bytes(tokenizer: Any) -> list[bytes | None]:
    """Each text token id's bytes under byte-level BPE (the tiny models' and Qwen2's); None for special
    tokens and for ids whose token is not in the byte-level alphabet. Open-text decoding
    (:class:`~gea_agent.constrained.OpenTextConstraint`) checks the quotes of ``type "TEXT"`` on them."""
    from transformers.convert_slow_tokenizer import bytes_to_unicode

    byte_of = {char: byte for byte, char in bytes_to_unicode().items()}
    special = set(tokenizer.all_special_ids)
    table: list[bytes | None] = []
    for token_id, token in enumerate(tokenizer.convert_ids_to_tokens(list(range(len(tokenizer))))):
        if token_id in special or not token or any(char not in byte_of for char in token):
            table.append(None)
        else:
            table.append(bytes(byte_of[char] for char in token))
    return table

