"""The paper's training sequence: embodiment prompt, instruction, then interleaved frames and actions.

Appendix "SFT Training Additional Details" gives the prompt, with per-domain strings from the
env's :class:`~gea_envs.EmbodimentSpec`::

    User:
    Agent: <agent description>.
    Actions: <actions description>
    Simulator: <simulation platform>
    Camera: <camera details>
    Instruction: <task instruction>

    Agent: <frame 1> <action 1> <frame 2> <action 2> ... <frame c> <action c>

A frame is ``tokens_per_frame`` ``<video>`` placeholders (filled with its visual tokens by
LLaVA-OV). A text action is its words plus EOS; a continuous action is exactly ``M`` action
tokens (the residual-VQ codes mapped into the LLM vocabulary). Labels are -100 everywhere except
on action tokens: "the model is only trained to predict the action tokens; the loss for the
prompt, instruction, and image tokens is masked out".
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gea_agent.mllm.text import token_bytes as byte_table
from gea_envs.core import EmbodimentSpec, normalize_text_action

IGNORE = -100


def prompt_text(spec: EmbodimentSpec, instruction: str) -> str:
    return (f"User:\nAgent: {spec.agent_description.rstrip('.')}.\nActions: {spec.actions_description}\n"
            f"Simulator: {spec.simulator}\nCamera: {spec.camera}\nInstruction: {instruction}\n\nAgent: ")


@dataclass
class TokenSequence:
    input_ids: list[int]
    labels: list[int]


class PromptBuilder:
    """Token ids of prompts, frames and actions for one text tokenizer and action tokenizer."""

    def __init__(self, text_tokenizer: Any, action_tokenizer: Any | None, tokens_per_frame: int, video_id: int,
                 eos_id: int):
        self.text_tokenizer = text_tokenizer
        self.action_tokenizer = action_tokenizer
        self.tokens_per_frame = tokens_per_frame
        self.video_id = video_id
        self.eos_id = eos_id

    def encode_text(self, text: str) -> list[int]:
        return list(self.text_tokenizer.encode(text, add_special_tokens=False))

    def prompt_ids(self, spec: EmbodimentSpec, instruction: str) -> list[int]:
        return self.encode_text(prompt_text(spec, instruction))

    def frame_ids(self) -> list[int]:
        return [self.video_id] * self.tokens_per_frame

    @functools.cached_property
    def token_bytes(self) -> list[bytes | None]:
        """Each text token's bytes (open-text decoding of ``type "TEXT"``)."""
        return byte_table(self.text_tokenizer)

    def text_action_ids(self, action: str) -> list[int]:
        return self.encode_text(normalize_text_action(action)) + [self.eos_id]

    def continuous_action_ids(self, spec: EmbodimentSpec, actions: np.ndarray) -> np.ndarray:
        """``(n, d)`` actions -> ``(n, M)`` LLM ids (statistics: ``ActionTokenizer.dataset_key(spec)``)."""
        if self.action_tokenizer is None:
            raise ValueError(f"{spec.benchmark}/{spec.task} has continuous actions but the model has no "
                             "action tokenizer")
        codes = self.action_tokenizer.encode(np.asarray(actions, np.float32).reshape(len(actions), -1),
                                              self.action_tokenizer.dataset_key(spec))
        return self.action_tokenizer.token_ids(codes)

    def action_ids(self, spec: EmbodimentSpec, actions: Sequence[Any] | np.ndarray) -> list[list[int]]:
        if spec.action_type == "text":
            return [self.text_action_ids(str(a)) for a in actions]
        return [list(map(int, row)) for row in self.continuous_action_ids(spec, np.asarray(actions))]

    def build(self, spec: EmbodimentSpec, instruction: str, num_frames: int,
              actions: Sequence[Any] | np.ndarray, loss_on: str = "all") -> TokenSequence:
        """Prompt + ``num_frames`` frames, each followed by its action (``len(actions)`` may be one
        less: the sequence then ends on a frame, as at inference). ``loss_on``: ``"all"`` actions or
        the ``"last"`` one."""
        if not num_frames - 1 <= len(actions) <= num_frames:
            raise ValueError(f"{num_frames} frames need {num_frames - 1} or {num_frames} actions, got {len(actions)}")
        ids = self.prompt_ids(spec, instruction)
        labels = [IGNORE] * len(ids)
        action_ids = self.action_ids(spec, actions) if len(actions) else []
        for k in range(num_frames):
            frame = self.frame_ids()
            ids += frame
            labels += [IGNORE] * len(frame)
            if k < len(action_ids):
                supervised = loss_on == "all" or k == len(action_ids) - 1
                ids += action_ids[k]
                labels += action_ids[k] if supervised else [IGNORE] * len(action_ids[k])
        return TokenSequence(ids, labels)


def check_action_range_free(text_tokenizer: Any, texts: Sequence[str], action_range: range) -> None:
    """Raise if any of ``texts`` tokenises to an id inside the action vocabulary ``action_range``."""
    for text in texts:
        clash = sorted({i for i in text_tokenizer.encode(text, add_special_tokens=False) if i in action_range})
        if clash:
            tokens = text_tokenizer.convert_ids_to_tokens(clash[:5])
            raise ValueError(f"text {text[:60]!r} uses ids {clash[:5]} ({tokens}) inside the action token range "
                             f"[{action_range.start}, {action_range.stop}); choose another action_token_base")
