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


def train_bpe_tokenizer(texts: Iterable[str], vocab_size: int = 2048) -> Any:
    """A ``PreTrainedTokenizerFast`` with byte-level BPE merges learned from ``texts``."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    tokenizer = Tokenizer(models.BPE())
    tokenizer.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tokenizer.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=vocab_size, special_tokens=list(SPECIAL_TOKENS), show_progress=False,
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet())
    tokenizer.train_from_iterator(list(texts), trainer)
    return PreTrainedTokenizerFast(tokenizer_object=tokenizer, pad_token=PAD, eos_token=EOS,
                                   extra_special_tokens={"video_token": VIDEO, "image_token": IMAGE})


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

