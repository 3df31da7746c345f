"""Does a GEA model see? Measurements of what the LM receives from its frames, and what it does with them.

Each answers one question on the raw tensors (no per-dimension z-scoring, which removes exactly the
shared component that the LM's RMSNorm cannot remove, and once hid a total collapse):

- :func:`visual_token_stats`: are the visual tokens of a frame different from each other
  (mean pairwise cosine within a frame) and from those of other frames (relative variation across
  frames)? A blind model had within-frame cosine 1.0000 and 0.2% variation across frames.
- :func:`token_norm_offsets`: where a ``"batch"`` model's shared token norm leaves one dataset's frames:
  the offset of that dataset's mean token from the norm's mean, and the spread of its tokens
  across the dataset and within one frame, in units of the norm's standard deviation. A domain
  whose frames the norm's statistics (all domains' together) do not fit shows a large offset;
  one whose patches look alike (MiniWoB's white pages) a small within-frame spread.
- :func:`synthetic_probe`: trains a fresh model on a one-frame task whose answer is only in the
  frame (a red square left or right), and reports held-out greedy accuracy (chance 0.5).
- :func:`babyai_probe`: the same on real BabyAI frames. ``"heading"``, the agent's direction (chance
  0.25), one small triangle among walls and objects: per-frame centring passes the synthetic probe
  and fails this one (the mean of a centred frame is zero, so an LM whose attention starts
  uniform gets nothing from the frame); ``"batch"`` normalisation passes both. ``"side"``, where
  the ball is relative to the agent's heading, a relation between two places.
- :func:`tap_probe`: can a model (a checkpoint, fine-tuned further) read *where* a UI element is?
  Fine-tunes on the first taps of UI episodes with one coordinate of the label held constant
  (``axis="x"``: the label is ``tap X 24``; ``"y"``: ``tap 24 Y``; ``"xy"``: the expert's tap) and
  scores held-out greedy taps within 3 patches (L1). :func:`tap_cnn_reference` is the same task
  for the small CNN; :func:`tap_head_probe` the same model with a 50-way linear head per coordinate
  on the LM's hidden state in place of the spelled-out digits: is the place in the state, however the
  tokenizer spells it? (Session 23, click-test's columns, mean of three seeds: 0.68, where the digits
  read 0.29 as the tiny tokenizer spelled them and 0.52 split one by one.)
- :func:`teacher_forced`: the greedy constrained prediction of the last action of held-out spans
  against the majority-action rate of those targets: a model that plays the action prior scores
  the majority rate.
- :func:`linear_probe`: a logistic-regression probe on raw features (the visual tokens, or the LM's
  last hidden state, which is what the action head reads).

``benchmarks/gea_grounding.py`` prints all of them for a checkpoint.
"""

from __future__ import annotations

import collections
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from gea_agent.mllm.model import TOKEN_NORM, GEAModel, recalibrate_visual_norm, small_frame_cnn
from gea_agent.mllm.prompt import IGNORE, TokenSequence, prompt_text
from gea_agent.mllm.text import train_bpe_tokenizer
from gea_envs.core import EmbodimentSpec

PROBE_SPEC = EmbodimentSpec("probe", "side", "navigation", "agent", "text", "discrete", "a probe agent",
                            "one of: turn left, turn right", "synthetic", "top-down",
                            text_actions=("turn left", "turn right"))


@torch.no_grad()
def visual_tokens(model: GEAModel, frames: Sequence[np.ndarray]) -> torch.Tensor:
    """``(N, T, d)``: the ``T`` visual tokens the LM reads for each frame (the newline embedding excluded)."""
    pixels = model.pixels(frames).to(model.device, next(model.backbone.parameters()).dtype)
    tokens = [model.backbone.model.get_video_features(p[None]).pooler_output[0, :-1] for p in pixels]
    return torch.stack(tokens).float().cpu()


@dataclass
class TokenStats:
    within_frame_cosine: float  # mean cosine between two different tokens of one frame (1.0: all the same)
    across_frame_variation: float  # mean |tokens(frame) - mean over frames| / |mean over frames|
    token_norm: float  # mean L2 norm of a token

    def __str__(self) -> str:
        return (f"within-frame token cosine {self.within_frame_cosine:.4f}, across-frame variation "
                f"{self.across_frame_variation:.4f}, token norm {self.token_norm:.3f}")


def visual_token_stats(tokens: torch.Tensor) -> TokenStats:
    """Statistics of ``(N, T, d)`` visual tokens (see the module docstring)."""
    unit = torch.nn.functional.normalize(tokens, dim=-1)
    gram = unit @ unit.transpose(1, 2)  # (N, T, T)
    count = tokens.shape[1]
    off_diagonal = (gram.sum(dim=(1, 2)) - gram.diagonal(dim1=1, dim2=2).sum(-1)) / (count * (count - 1))
    mean_frame = tokens.mean(0, keepdim=True)
    variation = (tokens - mean_frame).flatten(1).norm(dim=1) / mean_frame.flatten(1).norm().clamp_min(1e-12)
    return TokenStats(float(off_diagonal.mean()), float(variation.mean()), float(tokens.norm(dim=-1).mean()))


@dataclass
class NormOffsets:
    offset: float  # RMS over channels of the normalised tokens' mean over the set (0: centred on the set)
    across_set: float  # mean over channels of the normalised tokens' std over all tokens of the set
    within_frame: float  # the same std within each frame, averaged over frames

    def __str__(self) -> str:
        return (f"after the token norm: the set's offset {self.offset:.3f}, spread across the set "
                f"{self.across_set:.3f}, within a frame {self.within_frame:.3f} (units of the norm's std)")


@torch.no_grad()
def token_norm_offsets(model: GEAModel, frames: Sequence[np.ndarray]) -> NormOffsets | None:
    """The projector's tokens of ``frames`` (every patch, before pooling) normalised as the model's
    :class:`~gea_agent.mllm.model.VisualTokenNorm` normalises them (the shared running statistics, or
    each frame's domain's); None for a model without one.

    Per-domain statistics would make ``offset`` 0 and ``across_set`` 1 for every domain; they help a
    domain only where its offset is large. A small ``within_frame`` spread is a different defect:
    the frame's patches map to nearly the same token (high within-frame cosine) whatever the norm.
    """
    projector = model.backbone.model.multi_modal_projector
    norm = getattr(projector, TOKEN_NORM, None)
    if norm is None:
        return None
    captured: list[torch.Tensor] = []
    hook = projector.linear_2.register_forward_hook(lambda _m, _i, out: captured.append(out.float()))
    try:
        visual_tokens(model, frames)
    finally:
        hook.remove()
    tokens = torch.cat(captured)  # (frames, patches, d), the projector's output before the norm
    mean, var = norm.statistics(tokens)  # each frame's domain's, or the shared running ones
    z = (tokens - mean.float()) / (var.float() + norm.norm.eps).sqrt()
    flat = z.reshape(-1, z.shape[-1])
    return NormOffsets(offset=float(flat.mean(0).pow(2).mean().sqrt()), across_set=float(flat.std(0).mean()),
                       within_frame=float(z.std(1).mean()))


# -- the synthetic left/right probe ------------------------------------------------------------------------
def synthetic_frame(label: int, rng: np.random.Generator, size: int = 64) -> np.ndarray:
    """A black frame with an 8-px red square in its left (``label`` 0) or right (1) half."""
    frame = np.zeros((size, size, 3), np.uint8)
    x = int(rng.integers(0, size // 2 - 8)) + label * size // 2
    y = int(rng.integers(0, size - 8))
    frame[y: y + 8, x: x + 8, 0] = 255
    return frame


def _probe_model(backbone: str, visual_tokens_mode: str, seed: int) -> GEAModel:
    text = train_bpe_tokenizer([prompt_text(PROBE_SPEC, "turn"), *PROBE_SPEC.text_actions], 300)
    config = GEAModel.build_config(backbone, context=1, visual_tokens=visual_tokens_mode)
    return GEAModel.build(config, text, seed=seed)


@torch.no_grad()
def _greedy_accuracy(model: GEAModel, frames: Sequence[np.ndarray], labels: np.ndarray) -> float:
    """Share of frames whose greedy constrained action is the labelled one (``labels`` index the actions)."""
    from gea_agent.mllm.policy import GEAPolicy

    policy = GEAPolicy(model)
    slots = list(range(len(frames)))
    for slot in slots:
        policy.start(slot, PROBE_SPEC, "turn")
    actions = policy.act(slots, list(frames))
    return float(np.mean([a == PROBE_SPEC.text_actions[k] for a, k in zip(actions, labels, strict=True)]))


def synthetic_probe(backbone: str = "tiny", visual_tokens_mode: str = "center", updates: int = 500,
                    batch_size: int = 8, lr: float = 1e-3, seed: int = 0, held_out: int = 200) -> float:
    """Held-out accuracy after ``updates`` SFT steps on the left/right probe (0.5 is chance)."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = _probe_model(backbone, visual_tokens_mode, seed)
    size = model.config.backbone.image_size
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr)
    model.train()
    for _ in range(updates):
        labels = rng.integers(0, 2, batch_size)
        sequences = [model.example(PROBE_SPEC, "turn", np.zeros((1, 1, 1, 3), np.uint8),
                                   [PROBE_SPEC.text_actions[k]]) for k in labels]
        frames = [synthetic_frame(int(k), rng, size) for k in labels]
        loss = model(model.collate(sequences, frames))
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
    model.eval()
    calibration = [model.pixels([synthetic_frame(int(k), rng, size) for k in rng.integers(0, 2, 32)])[:, 0]
                   for _ in range(8)]
    recalibrate_visual_norm(model, calibration)  # "batch" mode: statistics of the final weights
    test_rng = np.random.default_rng(seed + 10_000)
    labels = test_rng.integers(0, 2, held_out)
    return _greedy_accuracy(model, [synthetic_frame(int(k), test_rng, size) for k in labels], labels)


# -- probes on real BabyAI frames -----------------------------------------------------------------------------
# task -> the answers (text actions). "heading": the agent's direction (MiniGrid's agent_dir 0..3),
# one small triangle among walls and objects. "side": where the ball is relative to where the agent
# faces, a relation between two places (what "go to the ball" needs after finding both).
BABYAI_PROBES = {"heading": ("east", "south", "west", "north"), "side": ("left", "right", "ahead")}


def babyai_probe_spec(task: str) -> EmbodimentSpec:
    answers = BABYAI_PROBES[task]
    return EmbodimentSpec("probe", task, "navigation", "agent", "text", "discrete", "a probe agent",
                          "one of: " + ", ".join(answers), "BabyAI", "top-down", text_actions=answers)


def _ball_side(level: Any, rng: np.random.Generator) -> int:
    ball = next(obj for obj in level.grid.grid if obj is not None and obj.type == "ball")
    dx, dy = np.asarray(ball.cur_pos) - np.asarray(level.agent_pos)
    fx, fy = level.dir_vec
    ahead, right = dx * fx + dy * fy, dx * -fy + dy * fx  # grid y points down, so (-fy, fx) is "right"
    if right == 0:
        return 2 if ahead > 0 else int(rng.integers(0, 2))  # behind: either turn is right
    return 1 if right > 0 else 0


def babyai_probe_frames(task: str, count: int, seed: int, level: str = "GoToRedBallNoDists",
                        render_size: int = 128) -> tuple[list[np.ndarray], np.ndarray]:
    """``count`` real BabyAI frames (the env's full-grid render) and the ``task``'s answer index for each."""
    import gymnasium as gym

    import gea_envs  # noqa: F401  (registers the ids)

    if task not in BABYAI_PROBES:
        raise ValueError(f"unknown BabyAI probe {task!r}; known: {sorted(BABYAI_PROBES)}")
    env = gym.make(f"gea/BabyAI-{level}-v0", render_size=render_size)
    rng = np.random.default_rng(seed)
    frames, labels = [], []
    for _ in range(count):
        observation, _ = env.reset(seed=int(rng.integers(1 << 30)))
        for _ in range(int(rng.integers(0, 4))):  # the level's start heading is not uniform
            observation, *_ = env.step("turn left")
        level_state = env.unwrapped.level
        frames.append(observation["rgb"])
        labels.append(int(level_state.agent_dir) if task == "heading" else _ball_side(level_state, rng))
    env.close()
    return frames, np.asarray(labels)


def babyai_probe(task: str = "heading", backbone: str = "tiny", visual_tokens_mode: str = "batch",
                 updates: int = 600, batch_size: int = 16, lr: float = 1e-3, seed: int = 0,
                 train_frames: int = 2000, held_out: int = 200, vision_stem: str | None = None,
                 frame_summary: str | None = None) -> float:
    """Held-out greedy accuracy after ``updates`` SFT steps of a fresh model on a BabyAI probe."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    spec = babyai_probe_spec(task)
    frames, labels = babyai_probe_frames(task, train_frames + held_out, seed)
    text = train_bpe_tokenizer([prompt_text(spec, "which way"), *spec.text_actions], 300)
    model = GEAModel.build(GEAModel.build_config(backbone, vision_stem=vision_stem, frame_summary=frame_summary,
                                                 context=1, visual_tokens=visual_tokens_mode), text, seed=seed)
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr)
    model.train()
    for _ in range(updates):
        rows = rng.integers(0, train_frames, batch_size)
        sequences = [model.example(spec, "which way", np.zeros((1, 1, 1, 3), np.uint8),
                                   [spec.text_actions[labels[k]]]) for k in rows]
        loss = model(model.collate(sequences, [frames[k] for k in rows]))
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
    model.eval()
    recalibrate_visual_norm(model, [model.pixels(frames[k: k + 32])[:, 0] for k in range(0, 256, 32)])
    from gea_agent.mllm.policy import GEAPolicy

    policy = GEAPolicy(model)
    test = list(range(train_frames, train_frames + held_out))
    for slot in range(len(test)):
        policy.start(slot, spec, "which way")
    actions = policy.act(list(range(len(test))), [frames[k] for k in test])
    return float(np.mean([a == spec.text_actions[labels[k]] for a, k in zip(actions, test, strict=True)]))


def reference_cnn(outputs: int) -> torch.nn.Module:
    """The small CNN the probes are compared with (:func:`~gea_agent.mllm.model.small_frame_cnn`, 64-px frames)."""
    return small_frame_cnn(outputs)


def unit_pixels(frames: Sequence[np.ndarray], size: int = 64) -> torch.Tensor:
    """uint8 frames -> ``(N, 3, size, size)`` floats in [0, 1], resized as the envs resize."""
    from PIL import Image

    resized = [np.asarray(Image.fromarray(f).resize((size, size), Image.BILINEAR)) for f in frames]
    return torch.from_numpy(np.stack(resized)).permute(0, 3, 1, 2).float() / 255


# -- UI taps: can the model read where an element is? ----------------------------------------------------------
TAP_AXES = ("x", "y", "xy")
FIXED_COORDINATE = 24  # the coordinate a one-axis probe holds constant (the middle of the 50-patch grid)
TAP_TOLERANCE = 3  # patches (L1) within which a probe tap counts as a hit


@dataclass
class TapFrame:
    spec: EmbodimentSpec
    instruction: str
    frame: np.ndarray
    task: str
    x: int
    y: int


@dataclass
class TapProbeResult:
    axis: str
    hit_rate: float  # held-out greedy taps within TAP_TOLERANCE patches of the label (L1 over the probed axes)
    median_error: float
    distinct: int  # distinct held-out taps: 1-2 is a model that plays a constant
    per_task: dict[str, float]
    constant_hit_rate: float  # the hit rate of the training labels' most common tap (the prior)

    def __str__(self) -> str:
        tasks = ", ".join(f"{t} {r:.2f}" for t, r in sorted(self.per_task.items()))
        return (f"axis {self.axis}: held-out hit rate {self.hit_rate:.3f} (within {TAP_TOLERANCE} patches; the "
                f"constant tap scores {self.constant_hit_rate:.3f}), median error {self.median_error:.1f}, "
                f"{self.distinct} distinct taps; per task {tasks}")


def ui_tap_frames(episodes: Iterable[Any], tasks: Sequence[str] | None = None) -> list[TapFrame]:
    """The frame and expert tap of the first ``tap`` of every UI :class:`~gea_agent.data.Episode`
    (``tasks``: of those tasks only)."""
    from gea_envs.ui_actions import grammar_from_spec

    items = []
    for episode in episodes:
        if tasks and episode.task not in tasks:
            continue
        grammar = grammar_from_spec(episode.spec)
        for frame, action in zip(episode.frames, episode.actions, strict=False):  # frames: one more than actions
            parsed = grammar.parse(str(action))
            if parsed.verb == "tap":
                items.append(TapFrame(episode.spec, episode.instruction, np.asarray(frame), episode.task,
                                      int(parsed.x), int(parsed.y)))
                break
    if not items:
        raise ValueError("no tap in the episodes" + (f" of tasks {list(tasks)}" if tasks else ""))
    return items


def _tap_label(item: TapFrame, axis: str) -> tuple[int, int]:
    if axis not in TAP_AXES:
        raise ValueError(f"axis must be one of {TAP_AXES}, got {axis!r}")
    return (item.x if axis != "y" else FIXED_COORDINATE, item.y if axis != "x" else FIXED_COORDINATE)


def _tap_error(axis: str, predicted: tuple[int, int], label: tuple[int, int]) -> int:
    dx, dy = abs(predicted[0] - label[0]), abs(predicted[1] - label[1])
    return dx if axis == "x" else dy if axis == "y" else dx + dy


def _tap_result(axis: str, predicted: list[tuple[int, int]], labels: list[tuple[int, int]], tasks: list[str],
                prior: tuple[int, int]) -> TapProbeResult:
    if axis not in TAP_AXES:
        raise ValueError(f"axis must be one of {TAP_AXES}, got {axis!r}")
    errors = np.array([_tap_error(axis, p, t) for p, t in zip(predicted, labels, strict=True)])
    hits = errors <= TAP_TOLERANCE
    constant = np.array([_tap_error(axis, prior, t) for t in labels]) <= TAP_TOLERANCE
    per_task = {task: float(hits[[t == task for t in tasks]].mean()) for task in sorted(set(tasks))}
    return TapProbeResult(axis, float(hits.mean()), float(np.median(errors)), len(set(predicted)), per_task,
                          float(constant.mean()))


def _split(items: Sequence[TapFrame], held_out: int) -> tuple[list[TapFrame], list[TapFrame]]:
    if len(items) <= held_out:
        raise ValueError(f"{len(items)} tap frames cannot spare {held_out} for held-out")
    return list(items[:-held_out]), list(items[-held_out:])


def _to_eval(model: GEAModel, train: Sequence[TapFrame]) -> None:
    """Eval mode, the visual-token norm's statistics those of (up to 256 of) the probe's training frames."""
    model.eval()
    recalibrate_visual_norm(model, [model.pixels([i.frame for i in train[k: k + 32]])[:, 0]
                                    for k in range(0, min(len(train), 256), 32)])


def tap_probe(model: GEAModel, items: Sequence[TapFrame], axis: str = "xy", updates: int = 600,
              batch_size: int = 16, lr: float = 1e-3, held_out: int = 100, seed: int = 0) -> TapProbeResult:
    """Fine-tune ``model`` (in place) on ``items``' first taps with the ``axis`` labels, then score
    held-out greedy taps (the last ``held_out`` items; see the module docstring)."""
    from gea_agent.mllm.policy import GEAPolicy

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    train, test = _split(items, held_out)
    labels = [_tap_label(item, axis) for item in train]
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr)
    model.train()
    for _ in range(updates):
        rows = rng.integers(0, len(train), batch_size)
        sequences = [model.example(train[k].spec, train[k].instruction, np.zeros((1, 1, 1, 3), np.uint8),
                                   ["tap {} {}".format(*labels[k])]) for k in rows]
        loss = model(model.collate(sequences, [train[k].frame for k in rows]))
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
    _to_eval(model, train)
    policy = GEAPolicy(model)
    slots = list(range(len(test)))
    for slot, item in zip(slots, test, strict=True):
        policy.start(slot, item.spec, item.instruction)
    predicted = []
    for action in policy.act(slots, [item.frame for item in test]):
        words = str(action).split()
        # a model may answer with another verb (type, press): no tap, an error beyond any tolerance
        predicted.append((int(words[1]), int(words[2])) if words[0] == "tap" else (10_000, 10_000))
    prior = collections.Counter(labels).most_common(1)[0][0]
    return _tap_result(axis, predicted, [_tap_label(i, axis) for i in test], [i.task for i in test], prior)


def tap_head_probe(model: GEAModel, items: Sequence[TapFrame], axis: str = "xy", updates: int = 600,
                   batch_size: int = 16, lr: float = 1e-3, held_out: int = 100, seed: int = 0,
                   grid: int = 50) -> TapProbeResult:
    """:func:`tap_probe` with ``grid``-way linear heads (x, y) on the LM's hidden state where the action's
    first token is predicted, trained with ``model`` (in place): what the state holds, not how it is spelled."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    train, test = _split(items, held_out)
    heads = torch.nn.Linear(model.backbone.config.text_config.hidden_size, 2 * grid)
    optimizer = torch.optim.AdamW([*model.parameters(), *heads.parameters()], lr=lr)
    probed = [k for k, name in enumerate("xy") if name in axis]

    def logits(batch_items: Sequence[TapFrame]) -> torch.Tensor:
        # any tap as the label: only the position before the action's first token is read
        sequences = [model.example(i.spec, i.instruction, np.zeros((1, 1, 1, 3), np.uint8),
                                   [f"tap {FIXED_COORDINATE} {FIXED_COORDINATE}"]) for i in batch_items]
        batch = model.collate(sequences, [i.frame for i in batch_items])
        before_action = (batch["labels"] != -100).int().argmax(1) - 1
        hidden = model.hidden_states(batch)[torch.arange(len(batch_items)), before_action.to(model.device)]
        return heads(hidden.float()).reshape(len(batch_items), 2, grid)

    model.train()
    for _ in range(updates):
        batch_items = [train[k] for k in rng.integers(0, len(train), batch_size)]
        targets = torch.tensor([_tap_label(i, axis) for i in batch_items])
        out = logits(batch_items)
        loss = sum(torch.nn.functional.cross_entropy(out[:, k], targets[:, k]) for k in probed)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
    _to_eval(model, train)
    with torch.no_grad():
        out = torch.cat([logits(test[k: k + 32]) for k in range(0, len(test), 32)])
    best = out.argmax(2).tolist()
    predicted = [(b[0] if 0 in probed else FIXED_COORDINATE, b[1] if 1 in probed else FIXED_COORDINATE)
                 for b in best]
    prior = collections.Counter(_tap_label(i, axis) for i in train).most_common(1)[0][0]
    return _tap_result(axis, predicted, [_tap_label(i, axis) for i in test], [i.task for i in test], prior)


def tap_cnn_reference(items: Sequence[TapFrame], axis: str = "xy", updates: int = 600, batch_size: int = 16,
                      lr: float = 1e-3, held_out: int = 100, seed: int = 0, grid: int = 50) -> TapProbeResult:
    """The small CNN (two ``grid``-way heads, x and y; frames only, no instruction) on :func:`tap_probe`'s task."""
    torch.manual_seed(seed)
    train, test = _split(items, held_out)
    net = reference_cnn(2 * grid)
    x_train, x_test = unit_pixels([i.frame for i in train]), unit_pixels([i.frame for i in test])
    labels = torch.tensor([_tap_label(i, axis) for i in train])
    optimizer = torch.optim.Adam(net.parameters(), lr=lr)
    generator = torch.Generator().manual_seed(seed)
    for _ in range(updates):
        rows = torch.randint(0, len(train), (batch_size,), generator=generator)
        out = net(x_train[rows])
        loss = (torch.nn.functional.cross_entropy(out[:, :grid], labels[rows, 0])
                + torch.nn.functional.cross_entropy(out[:, grid:], labels[rows, 1]))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        out = net(x_test)
    predicted = list(zip(out[:, :grid].argmax(1).tolist(), out[:, grid:].argmax(1).tolist(), strict=True))
    prior = collections.Counter(map(tuple, labels.tolist())).most_common(1)[0][0]
    return _tap_result(axis, predicted, [_tap_label(i, axis) for i in test], [i.task for i in test], prior)


# -- teacher-forced accuracy on held-out spans ---------------------------------------------------------------
@dataclass
class TeacherForced:
    dataset: str
    samples: int
    accuracy: float  # the predicted last action equals the expert's (text: same action; continuous: same codes)
    majority_rate: float  # the most frequent target's share: what playing the prior scores
    first_token_accuracy: float  # continuous: the first code only
    predicted: list[tuple[Any, int]]
    targets: list[tuple[Any, int]]

    def __str__(self) -> str:
        return (f"{self.dataset}: teacher-forced accuracy {self.accuracy:.3f} (majority rate {self.majority_rate:.3f}, "
                f"first token {self.first_token_accuracy:.3f}) over {self.samples} held-out spans")


@torch.no_grad()
def teacher_forced(model: GEAModel, sampler: Any, samples: int, batch_size: int = 16) -> TeacherForced:
    """Greedy constrained prediction of the last action of ``samples`` spans of ``sampler`` (one dataset)."""
    from gea_agent.mllm.policy import GEAPolicy

    policy = GEAPolicy(model)
    predicted: collections.Counter = collections.Counter()
    targets: collections.Counter = collections.Counter()
    hits = first_hits = 0
    name = ""
    for first in range(0, samples, batch_size):
        spans = [sampler.sample(i) for i in range(first, min(first + batch_size, samples))]
        slots = list(range(len(spans)))
        for slot, span in zip(slots, spans, strict=True):
            name = span.dataset
            policy.start(slot, span.spec, span.instruction)
            past = model.prompts.action_ids(span.spec, span.actions[:-1]) if len(span.actions) > 1 else []
            for frame, ids in zip(span.frames[:-1], past, strict=True):
                policy.slots[slot].history.append((model.pixels([frame])[0], tuple(ids)))
        decoded = policy.decode(slots, [span.frames[-1] for span in spans])
        for span, ids in zip(spans, decoded, strict=True):
            target = model.prompts.action_ids(span.spec, span.actions[-1:])[0]
            if span.spec.action_type == "text":
                ids = ids[:-1] if ids and ids[-1] == model.eos_id else ids
                target = target[:-1]
                key_pred, key_target = model.text_tokenizer.decode(ids), str(span.actions[-1])
            else:
                key_pred, key_target = tuple(ids), tuple(target)
            hits += list(ids) == list(target)
            first_hits += bool(ids) and ids[0] == target[0]
            predicted[key_pred] += 1
            targets[key_target] += 1
    majority = targets.most_common(1)[0][1] / samples
    return TeacherForced(name, samples, hits / samples, majority, first_hits / samples,
                         predicted.most_common(8), targets.most_common(8))


# -- a linear probe on raw features ----------------------------------------------------------------------------
def linear_probe(features: torch.Tensor, labels: np.ndarray, steps: int = 500, lr: float = 1e-2) -> float:
    """Held-out accuracy (second half) of logistic regression trained on the first half of raw ``features``.

    No per-dimension standardisation: a shared offset stays in the input, as it does for the LM.
    """
    x = features.flatten(1).float()
    y = torch.as_tensor(labels).float()
    n = len(x) // 2
    w = torch.zeros(x.shape[1], requires_grad=True)
    b = torch.zeros(1, requires_grad=True)
    optimizer = torch.optim.Adam([w, b], lr=lr)
    for _ in range(steps):
        loss = torch.nn.functional.binary_cross_entropy_with_logits(x[:n] @ w + b, y[:n])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        return float((((x[n:] @ w + b) > 0).float() == y[n:]).float().mean())


@torch.no_grad()
def last_hidden_state(model: GEAModel, frames: Sequence[np.ndarray], spec: EmbodimentSpec = PROBE_SPEC,
                      instruction: str = "turn") -> torch.Tensor:
    """``(N, d)``: the LM's final hidden state at the prediction position of a one-frame prompt per frame."""
    prompt = model.prompts.prompt_ids(spec, instruction) + model.prompts.frame_ids()
    sequences = [TokenSequence(list(prompt), [IGNORE] * len(prompt)) for _ in frames]
    return model.hidden_states(model.collate(sequences, list(frames)))[:, -1].float().cpu()
