"""Does a GEA model see its frames? The grounding diagnostics of ``gea_agent.mllm.diagnostics``, printed.

1. ``--checkpoint DIR --data HELDOUT [HELDOUT ...]``: for a trained model,
   - the visual tokens the LM reads for held-out frames of each dataset: mean within-frame token
     cosine (1.0 = every token the same vector) and across-frame variation; for a "batch" model,
     where the token norm leaves the dataset (its offset, and its spread across the set and within a frame);
     ``--domain-norm``: all of it after switching the norm to per-dataset statistics, no update made;
   - teacher-forced accuracy of the greedy constrained last action of held-out spans, against the
     majority-action rate of those targets (a model that plays the prior scores the majority rate);
   - linear probes on raw features (no per-dimension z-scoring) of the synthetic left/right frames:
     the visual tokens, and the LM's last hidden state (what the action head reads).
2. ``--synthetic``: trains fresh models of ``--backbone`` for each ``--modes`` on the left/right probe
   and prints held-out greedy accuracy (chance 0.5).
3. ``--babyai heading,side``: the same on real BabyAI frames (``diagnostics.babyai_probe``), each
   beside a small CNN trained on the same frames for the same updates (``--cnn``): the reference
   for how hard the probe is.
4. ``--taps DATA [DATA ...] --checkpoint DIR``: can the checkpoint, fine-tuned ``--updates`` more on
   the first taps of UI episodes (``--tap-tasks``), read where an element is? One fine-tune per
   ``--axes`` entry from the checkpoint (``x``: labels ``tap X 24``; ``y``: ``tap 24 Y``; ``xy``: the
   expert's taps), held-out greedy taps within 3 patches, beside the small CNN on the same frames
   (``--cnn``) and the constant tap; ``--head``: the same fine-tune with linear heads on the LM state
   in place of the digits; ``--split-digits``: the checkpoint's tokenizer made to split digits first.

Usage:
    python benchmarks/gea_grounding.py --checkpoint checkpoints/gea-tiny --data runs/data/babyai-heldout-128
    python benchmarks/gea_grounding.py --synthetic --backbone tiny --modes none,center,standardize --updates 500
    python benchmarks/gea_grounding.py --babyai heading,side --backbone tiny --modes standardize,batch \
        --vision-stem conv --updates 1000 --batch-size 16 --cnn
    python benchmarks/gea_grounding.py --checkpoint runs/gea/ft-miniwob --taps runs/data/miniwob-train-128-200 \
        --tap-tasks focus-text,click-test --axes x,y,xy --updates 600 --batch-size 16 --cnn
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import numpy as np
import torch

from gea_agent.data import load_episodes, open_source
from gea_agent.data.sampler import SpanSampler
from gea_agent.mllm import GEAModel
from gea_agent.mllm.diagnostics import (
    babyai_probe,
    babyai_probe_frames,
    last_hidden_state,
    linear_probe,
    reference_cnn,
    synthetic_frame,
    synthetic_probe,
    tap_cnn_reference,
    tap_head_probe,
    tap_probe,
    teacher_forced,
    token_norm_offsets,
    ui_tap_frames,
    unit_pixels,
    visual_token_stats,
    visual_tokens,
)
from gea_agent.mllm.model import apply_visual_token_mode
from gea_agent.mllm.sft import calibrate
from gea_agent.mllm.text import split_digits


def with_domain_norm(model: GEAModel, data: list[str], spans: int = 256) -> GEAModel:
    """``model`` (a "batch" checkpoint) switched to per-domain token statistics ("batch_domain", what
    ``gea-sft --init-visual-tokens batch_domain`` starts from), calibrated on ``data``, no update made."""
    if model.config.visual_tokens != "batch":
        raise ValueError(f"--domain-norm needs a checkpoint with visual tokens 'batch', not "
                         f"{model.config.visual_tokens!r}")
    model.config = replace(model.config, visual_tokens="batch_domain")
    apply_visual_token_mode(model.backbone, "batch_domain")
    sources = {source.name: source for source in map(open_source, data)}
    calibrate(model, SpanSampler(sources, context=model.config.context, seed=0, mode="every_target"), spans, 16)
    return model


def checkpoint_report(checkpoint: str, data: list[str], samples: int, domain_norm: bool = False) -> None:
    model = GEAModel.load(checkpoint)
    if domain_norm:
        model = with_domain_norm(model, data)
    print(f"{checkpoint}: visual tokens {model.config.visual_tokens!r}, backbone {model.config.backbone.name} "
          f"{model.config.backbone.image_size}px / {model.config.backbone.patch_size}px patches")
    for path in data:
        sampler = SpanSampler([open_source(path)], context=model.config.context, seed=5, mode="every_target")
        frames = [sampler.sample(i).frames[-1] for i in range(64)]
        print(f"  {path}: {visual_token_stats(visual_tokens(model, frames))}")
        offsets = token_norm_offsets(model, frames)
        if offsets is not None:
            print(f"  {offsets}")
        print(f"  {teacher_forced(model, sampler, samples)}")
    rng = np.random.default_rng(1)
    labels = rng.integers(0, 2, 400)
    frames = [synthetic_frame(int(k), rng, model.config.backbone.image_size) for k in labels]
    on_tokens = linear_probe(visual_tokens(model, frames), labels)
    on_hidden = linear_probe(last_hidden_state(model, frames), labels)
    print(f"  linear probe, left/right square: raw visual tokens {on_tokens:.3f}, "
          f"raw LM last hidden state {on_hidden:.3f}")


def cnn_reference(task: str, updates: int, batch_size: int, lr: float, train_frames: int = 2000,
                  held_out: int = 200, seed: int = 0) -> float:
    """Held-out accuracy of a small CNN (8x8/8 conv, 3x3 conv, flatten, MLP) on the same probe frames."""
    torch.manual_seed(seed)
    frames, labels = babyai_probe_frames(task, train_frames + held_out, seed)
    x = unit_pixels(frames)
    y = torch.as_tensor(labels)
    net = reference_cnn(int(y.max()) + 1)
    optimizer = torch.optim.Adam(net.parameters(), lr=lr)
    generator = torch.Generator().manual_seed(seed)
    for _ in range(updates):
        rows = torch.randint(0, train_frames, (batch_size,), generator=generator)
        loss = torch.nn.functional.cross_entropy(net(x[rows]), y[rows])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        return float((net(x[train_frames:]).argmax(1) == y[train_frames:]).float().mean())


def load_for_taps(args: argparse.Namespace) -> GEAModel:
    model = GEAModel.load(args.checkpoint)
    if args.split_digits:
        split_digits(model.text_tokenizer)
    return model


def tap_report(args: argparse.Namespace) -> None:
    items = ui_tap_frames(load_episodes(args.taps), args.tap_tasks.split(",") if args.tap_tasks else None)
    print(f"tap probe: {len(items)} first taps of {args.taps} ({args.tap_tasks or 'all tasks'}), the last 100 held out")
    for axis in args.axes.split(","):
        for seed in map(int, args.seeds.split(",")):
            t0 = time.perf_counter()
            result = tap_probe(load_for_taps(args), items, axis, args.updates, args.batch_size, args.lr, seed=seed)
            print(f"  {args.checkpoint}{' (digits split)' if args.split_digits else ''} + {args.updates} updates of "
                  f"{args.batch_size}, seed {seed}: {result} ({time.perf_counter() - t0:.0f} s)")
            if args.head:
                t0 = time.perf_counter()
                result = tap_head_probe(GEAModel.load(args.checkpoint), items, axis, args.updates, args.batch_size,
                                        args.lr, seed=seed)
                print(f"  the same with linear heads on the LM state in place of the digits, seed {seed}: {result} "
                      f"({time.perf_counter() - t0:.0f} s)")
        if args.cnn:
            reference = tap_cnn_reference(items, axis, args.updates, args.batch_size, args.lr)
            print(f"  CNN reference, same updates: {reference}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--checkpoint", help="a GEA checkpoint directory")
    parser.add_argument("--data", nargs="*", default=[], help="held-out dataset directories")
    parser.add_argument("--samples", type=int, default=300, help="held-out spans per dataset")
    parser.add_argument("--domain-norm", action="store_true",
                        help="with --checkpoint --data: first switch the checkpoint's token norm to statistics "
                        "per dataset of --data ('batch_domain'), calibrated on them, no update made")
    parser.add_argument("--synthetic", action="store_true", help="train fresh models on the left/right probe")
    parser.add_argument("--babyai", help="comma-separated BabyAI probes to train fresh models on (heading, side)")
    parser.add_argument("--cnn", action="store_true", help="with --babyai: also train the CNN reference")
    parser.add_argument("--vision-stem", choices=["patch", "conv"], help="stem of the fresh models (default: config's)")
    parser.add_argument("--frame-summary", choices=["none", "cnn"],
                        help="frame summary of the fresh models (default: config's; cnn: FrameSummary at the newline)")
    parser.add_argument("--taps", nargs="*", default=[],
                        help="UI dataset directories for the tap probe (with --checkpoint)")
    parser.add_argument("--tap-tasks", help="comma-separated tasks of --taps to probe (none: all)")
    parser.add_argument("--axes", default="x,y,xy", help="tap probes to run: x, y, xy")
    parser.add_argument("--split-digits", action="store_true",
                        help="tap probe: make the checkpoint's text tokenizer split digits first (gea-sft's "
                        "--init-split-digits)")
    parser.add_argument("--seeds", default="0", help="tap probe: comma-separated seeds (the fine-tune's batches)")
    parser.add_argument("--head", action="store_true",
                        help="tap probe: also read the coordinates with linear heads on the LM's hidden state")
    parser.add_argument("--backbone", default="tiny")
    parser.add_argument("--modes", default="none,center,standardize", help="visual-token modes to compare")
    parser.add_argument("--updates", type=int, default=500)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--lr", type=float, default=1e-3)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.taps and not args.checkpoint:
        parser.error("--taps fine-tunes a checkpoint: give --checkpoint")
    if args.checkpoint and (args.data or not args.taps):
        checkpoint_report(args.checkpoint, args.data, args.samples, args.domain_norm)
    if args.taps:
        tap_report(args)
    if args.synthetic:
        for mode in args.modes.split(","):
            t0 = time.perf_counter()
            accuracy = synthetic_probe(args.backbone, mode, args.updates, args.batch_size, args.lr)
            print(f"synthetic left/right probe, {args.backbone} backbone, visual tokens {mode!r}: held-out "
                  f"accuracy {accuracy:.3f} after {args.updates} updates of {args.batch_size} "
                  f"({time.perf_counter() - t0:.0f} s)")
    for task in args.babyai.split(",") if args.babyai else []:
        for mode in args.modes.split(","):
            t0 = time.perf_counter()
            accuracy = babyai_probe(task, args.backbone, mode, args.updates, args.batch_size, args.lr,
                                    vision_stem=args.vision_stem, frame_summary=args.frame_summary)
            print(f"BabyAI {task!r} probe, {args.backbone} backbone ({args.vision_stem or 'default'} stem, frame "
                  f"summary {args.frame_summary or 'default'}), visual "
                  f"tokens {mode!r}: held-out accuracy {accuracy:.3f} after {args.updates} updates of "
                  f"{args.batch_size} ({time.perf_counter() - t0:.0f} s)")
        if args.cnn:
            t0 = time.perf_counter()
            accuracy = cnn_reference(task, args.updates, args.batch_size, args.lr)
            print(f"BabyAI {task!r} probe, CNN reference: held-out accuracy {accuracy:.3f} after {args.updates} "
                  f"updates of {args.batch_size} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
