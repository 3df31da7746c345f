"""``gea-bc``: behaviour cloning of a domain's expert data with a small CNN (one model per domain).

Usage::

    gea-bc --data runs/data/babyai-train-128 --val-data runs/data/babyai-heldout-128 --out runs/bc/babyai
    gea-leaderboard run --agent bc:runs/bc/babyai --benchmarks babyai --split test --out runs/lb/bc-babyai

The honest first reference beside the SB3 RL specialists and GEA: supervised learning on the same
expert episodes GEA's SFT reads, every task of the domain in one network. Read top to bottom
(CleanRL style): the hyperparameters are the :class:`Args` dataclass (``gea-bc --help`` shows the
defaults), then :func:`main` builds the data stream, the model and the optimiser and runs the loop.

Data: :class:`~gea_agent.data.sampler.SpanSampler` in ``every_target`` mode with context =
``frame_stack``: every action of the dataset is equally likely as a target within its episode,
and the input is the up-to-``frame_stack`` frames ending at it — short stacks (zero-padded) at an
episode's start, as the agent sees. Sample ``i`` is a pure function of ``(seed, i)`` and update
``k`` trains on samples ``[kB, (k+1)B)``, so a resumed run sees the same batches.

Resume: ``OUT/checkpoint.pt`` (model, optimiser, scheduler, update count, elapsed time) every
``--checkpoint-every`` updates, written to a temporary file and renamed. Rerunning the same
command continues from it and, on one torch thread, ends bit-identical to an uninterrupted run
(tested); other hyperparameters on an existing ``OUT`` are refused. ``OUT/log.jsonl`` holds one
row per ``--log-every`` updates (``"kind": "train"``) and per evaluation (``"kind": "val"``);
rows after the checkpoint (what a killed run leaves) are dropped on resume.

Outputs: ``config.json`` (these arguments + the model config), ``model.safetensors`` (final
weights, what ``--agent bc:OUT`` loads), ``summary.json`` (final held-out metrics).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import sys
import time
import typing
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gea_envs._deps import extra_imports

with extra_imports("gea-bc"):  # torch, safetensors, pyarrow: the 'agent' extra
    import torch
    import torch.nn.functional as F
    from safetensors.torch import save_file

    from gea_agent.bc.data import preload
    from gea_agent.bc.model import (
        BCPolicy,
        ModelConfig,
        collate_instructions,
        frames_to_input,
        instruction_to_input,
    )
    from gea_agent.data import EpisodeSource, open_source
    from gea_agent.data.sampler import Span, SpanDataset, SpanSampler

CONFIG_FILE, CHECKPOINT_FILE, MODEL_FILE = "config.json", "checkpoint.pt", "model.safetensors"
LOG_FILE, SUMMARY_FILE = "log.jsonl", "summary.json"
# Arguments that do not change what is trained (may differ when a run is resumed).
NOT_IDENTITY = ("out", "num_workers", "preload", "log_every", "eval_every", "checkpoint_every", "stop_after", "quiet")


@dataclass
class Args:
    """gea-bc: behaviour cloning with a small CNN, one model per domain (benchmark)."""

    data: str = field(default="", metadata={"help": "training dataset directory (gea-collect output; required)"})
    out: str = field(default="", metadata={"help": "run directory (created; an existing one is resumed; required)"})
    val_data: str = field(default="", metadata={"help": "held-out dataset for validation ('' = none)"})
    tasks: list[str] = field(default_factory=list, metadata={"help": "tasks to train on (default: all)"})
    seed: int = field(default=0, metadata={"help": "model init and data stream seed"})
    # optimisation
    steps: int = field(default=3000, metadata={"help": "updates"})
    batch_size: int = field(default=64, metadata={"help": "samples per update"})
    lr: float = field(default=1e-3, metadata={"help": "peak AdamW learning rate"})
    weight_decay: float = field(default=1e-4, metadata={"help": "AdamW weight decay"})
    warmup_steps: int = field(default=100, metadata={"help": "linear warm-up, then cosine decay to 0"})
    grad_clip: float = field(default=1.0, metadata={"help": "max gradient norm"})
    # model (gea_agent.bc.model)
    frame_stack: int = field(default=2, metadata={"help": "frames the policy sees (the last c, oldest first)"})
    image_size: int = field(default=64, metadata={"help": "frames are resized to this (px)"})
    extractor: str = field(default="small_cnn", metadata={"help": "small_cnn | patch_cnn (baselines.networks)"})
    patch: int = field(default=0, metadata={"help": "patch_cnn patch size (0 = its default)"})
    layer_norm: bool = field(default=False, metadata={"help": "patch_cnn: layer-norm the patch embeddings"})
    features_dim: int = field(default=128, metadata={"help": "CNN and instruction feature size"})
    instruction: str = field(default="gru", metadata={"help": "gru (hashed word ids, ordered) | bow (hashed bag)"})
    word_buckets: int = field(default=512, metadata={"help": "hash buckets of the word ids / bag of words"})
    hidden: int = field(default=256, metadata={"help": "MLP head width"})
    # bookkeeping
    val_episodes_per_task: int = field(default=50, metadata={"help": "held-out episodes per task (0 = all)"})
    log_every: int = field(default=50, metadata={"help": "updates between train log rows"})
    eval_every: int = field(default=500, metadata={"help": "updates between validations"})
    checkpoint_every: int = field(default=250, metadata={"help": "updates between checkpoints"})
    preload: bool = field(default=True, metadata={"help": "hold the dataset's PNG bytes in memory (bc.data)"})
    num_workers: int = field(default=0, metadata={"help": "DataLoader workers decoding frames (0 = in process)"})
    stop_after: int = field(default=0, metadata={"help": "checkpoint and exit after this many updates in all "
                                                         "(0 = run to --steps); rerun to continue"})
    quiet: bool = field(default=False, metadata={"help": "no progress lines on stdout"})

    def identity(self) -> dict[str, Any]:
        return {k: v for k, v in dataclasses.asdict(self).items() if k not in NOT_IDENTITY}


def parse_args(argv: list[str] | None) -> Args:
    """argparse built from :class:`Args`: one ``--flag`` per field, defaults shown in ``--help``."""
    parser = argparse.ArgumentParser(prog="gea-bc", description=Args.__doc__,
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    hints = typing.get_type_hints(Args)
    for f in dataclasses.fields(Args):
        flag, kind = "--" + f.name.replace("_", "-"), hints[f.name]
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if kind is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, help=f.metadata["help"])
        elif typing.get_origin(kind) is list:
            parser.add_argument(flag, nargs="+", default=default, help=f.metadata["help"])
        else:
            parser.add_argument(flag, type=kind, default=default, help=f.metadata["help"])
    args = Args(**vars(parser.parse_args(argv)))
    if not args.data or not args.out:
        parser.error("--data and --out are required")
    for name in ("steps", "batch_size", "frame_stack", "image_size", "log_every", "eval_every", "checkpoint_every"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    return args


# -- data ---------------------------------------------------------------------------------------
def model_config(args: Args, source: EpisodeSource) -> ModelConfig:
    """The network's config from the dataset's spec (one benchmark, one action space)."""
    specs = list(source.specs.values())
    first = specs[0]
    for spec in specs[1:]:
        if (spec.benchmark, spec.action_type, tuple(spec.text_actions), spec.action_dim) != (
                first.benchmark, first.action_type, tuple(first.text_actions), first.action_dim):
            raise ValueError(f"one BC model is one domain: {spec.benchmark}/{spec.task}'s action space differs "
                             f"from {first.benchmark}/{first.task}'s")
    text = first.action_type == "text"
    mean, std = [], []
    if not text:
        # Normalised targets, so every action dimension weighs the same in the MSE (no frames decoded).
        actions = np.concatenate([source.read_actions(i) for i in range(len(source))])
        mean = actions.mean(axis=0).tolist()
        std = np.maximum(actions.std(axis=0), 1e-3).tolist()  # a constant dimension would divide by 0
    kwargs: dict[str, Any] = {"patch": args.patch} if args.patch else {}
    if args.layer_norm:
        kwargs["layer_norm"] = True
    return ModelConfig(
        benchmark=first.benchmark, tasks=sorted(source.specs), action_type="text" if text else "continuous",
        text_actions=list(first.text_actions), action_dim=0 if text else int(first.action_dim),
        action_low=[] if text else np.broadcast_to(first.action_low, first.action_dim).tolist(),
        action_high=[] if text else np.broadcast_to(first.action_high, first.action_dim).tolist(),
        action_mean=mean, action_std=std, image_size=args.image_size, frame_stack=args.frame_stack,
        extractor=args.extractor, extractor_kwargs=kwargs, features_dim=args.features_dim,
        instruction=args.instruction, word_buckets=args.word_buckets, hidden=args.hidden,
    )


def target_of(action: Any, config: ModelConfig) -> Any:
    """The training target: the index of a text action, or the normalised action vector."""
    if config.action_type == "text":
        return config.text_actions.index(action)
    mean, std = np.asarray(config.action_mean), np.asarray(config.action_std)
    return ((np.asarray(action) - mean) / std).astype(np.float32)


def make_example(span: Span, config: ModelConfig) -> tuple[np.ndarray, np.ndarray, Any, str]:
    """A span (frames ending at the target step) -> (frame stack, instruction, target, task)."""
    return (frames_to_input(span.frames, config), instruction_to_input(span.instruction, config),
            target_of(span.actions[-1], config), span.task)


def collate(examples: list[tuple[np.ndarray, np.ndarray, Any, str]], config: ModelConfig) -> dict[str, Any]:
    text, lengths = collate_instructions([e[1] for e in examples], config)
    targets = np.asarray([e[2] for e in examples])
    return {"frames": torch.as_tensor(np.stack([e[0] for e in examples])), "text": text, "lengths": lengths,
            "targets": torch.as_tensor(targets), "tasks": [e[3] for e in examples]}


def heldout_examples(source: EpisodeSource, config: ModelConfig, per_task: int) -> list[tuple[Any, ...]]:
    """Every step of the first ``per_task`` held-out episodes of each task, as the agent would see it."""
    taken: Counter[str] = Counter()
    examples = []
    for index, ref in enumerate(source.refs):
        if ref.task not in config.tasks or (per_task and taken[ref.task] >= per_task):
            continue
        taken[ref.task] += 1
        episode = source.read(index)
        for t in range(len(episode.actions)):
            frames = episode.frames[max(0, t - config.frame_stack + 1): t + 1]
            examples.append((frames_to_input(frames, config), instruction_to_input(episode.instruction, config),
                             target_of(episode.actions[t], config), ref.task))
    return examples


# -- loss and validation ------------------------------------------------------------------------
def loss_and_hits(model: BCPolicy, batch: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean loss and per-sample correctness (text: argmax == target; continuous: squared error)."""
    outputs = model(batch["frames"], batch["text"], batch["lengths"])
    if model.config.action_type == "text":
        return F.cross_entropy(outputs, batch["targets"]), outputs.argmax(dim=1) == batch["targets"]
    errors = ((outputs - batch["targets"]) ** 2).mean(dim=1)
    return errors.mean(), errors


@torch.no_grad()
def validate(model: BCPolicy, examples: list[tuple[Any, ...]], batch_size: int = 256) -> dict[str, Any]:
    """Teacher-forced held-out metrics (the expert's own frames as history), per task and overall.

    Text: accuracy beside the majority-action rate (what always answering the most frequent
    held-out action scores); continuous: normalised MSE beside predicting the training mean.
    """
    model.eval()
    config = model.config
    losses, scores = [], []
    for first in range(0, len(examples), batch_size):
        batch = collate(examples[first: first + batch_size], config)
        loss, hits = loss_and_hits(model, batch)
        losses.append(float(loss) * len(hits))
        scores.extend(hits.float().tolist())
    model.train()
    tasks = [e[3] for e in examples]
    per_task = {t: float(np.mean([s for s, u in zip(scores, tasks, strict=True) if u == t]))
                for t in sorted(set(tasks))}
    result: dict[str, Any] = {"samples": len(examples), "loss": sum(losses) / len(examples)}
    if config.action_type == "text":
        counts = Counter(e[2] for e in examples)
        action, count = counts.most_common(1)[0]
        result.update(acc=float(np.mean(scores)), task_mean_acc=float(np.mean(list(per_task.values()))),
                      majority_action=config.text_actions[action], majority_rate=count / len(examples),
                      per_task_acc=per_task)
    else:
        result.update(mse=float(np.mean(scores)), mean_predictor_mse=float(np.mean([np.mean(e[2] ** 2)
                                                                                  for e in examples])),
                      per_task_mse=per_task)
    return result


def describe_validation(metrics: dict[str, Any]) -> str:
    if "acc" in metrics:
        return (f"held-out teacher-forced acc {metrics['acc']:.3f} (task mean {metrics['task_mean_acc']:.3f}) "
                f"vs majority-action rate {metrics['majority_rate']:.3f} ('{metrics['majority_action']}'), "
                f"loss {metrics['loss']:.4f}, {metrics['samples']} steps")
    return (f"held-out normalised MSE {metrics['mse']:.4f} vs {metrics['mean_predictor_mse']:.4f} for the "
            f"training mean, {metrics['samples']} steps")


# -- files --------------------------------------------------------------------------------------
def atomic_write(path: Path, write: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def append_log(out: Path, row: dict[str, Any]) -> None:
    with (out / LOG_FILE).open("a") as log:
        log.write(json.dumps(row) + "\n")
        log.flush()
        os.fsync(log.fileno())


def truncate_log(out: Path, step: int) -> None:
    """Keep the rows up to the checkpoint's update (a killed run may have logged past it)."""
    path = out / LOG_FILE
    if not path.exists():
        return
    rows = []
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:  # a half-written last line
            continue
        if row["step"] <= step:
            rows.append(line)
    atomic_write(path, lambda p: p.write_text("".join(r + "\n" for r in rows)))


def lr_factor(step: int, args: Args) -> float:
    if step < args.warmup_steps:
        return (step + 1) / args.warmup_steps
    progress = (step - args.warmup_steps) / max(1, args.steps - args.warmup_steps)
    return 0.5 * (1.0 + float(np.cos(np.pi * min(1.0, progress))))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    torch.set_num_threads(1)  # 2 shared cores; one thread is also what makes resume bit-identical
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    # 1. Data and the model config (action space and statistics come from the dataset).
    source = open_source(args.data, tasks=args.tasks or None)
    if len(source) == 0:
        print(f"gea-bc: no episodes in {args.data}", file=sys.stderr)
        return 2
    if args.preload:
        source = preload(source)  # ~10x less CPU per sample than re-reading Parquet row groups
    config = model_config(args, source)
    saved = json.loads((out / CONFIG_FILE).read_text()) if (out / CONFIG_FILE).exists() else None
    if saved is not None and saved["args"] != args.identity():
        changed = sorted(k for k in args.identity() if saved["args"].get(k) != args.identity()[k])
        print(f"gea-bc: {out} holds a run with other arguments ({', '.join(changed)}); use another --out",
              file=sys.stderr)
        return 2
    if saved is None:
        atomic_write(out / CONFIG_FILE, lambda p: p.write_text(json.dumps(
            {"args": args.identity(), "model": config.to_dict(), "data": str(args.data),
             "episodes": len(source), "steps_in_data": int(sum(r.length for r in source.refs))}, indent=2)))

    # 2. Model, optimiser, schedule; resumed from the checkpoint if one exists.
    torch.manual_seed(args.seed)
    model = BCPolicy(config)
    optimizer = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, functools.partial(lr_factor, args=args))
    step, elapsed = 0, 0.0
    if (out / CHECKPOINT_FILE).exists():
        state = torch.load(out / CHECKPOINT_FILE, weights_only=True)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        step, elapsed = int(state["step"]), float(state["elapsed_s"])
        truncate_log(out, step)
        say(f"resumed {out} at update {step}")
    else:
        truncate_log(out, -1)
    n_params = sum(p.numel() for p in model.parameters())
    say(f"{config.benchmark}: {len(source)} episodes of {len(config.tasks)} tasks, {n_params:,} parameters, "
        f"{args.steps} updates x {args.batch_size}")

    heldout = []
    if args.val_data:
        heldout = heldout_examples(open_source(args.val_data), config, args.val_episodes_per_task)
        say(f"held-out: {len(heldout)} steps from {args.val_data}")

    def checkpoint() -> None:
        state = {"model": model.state_dict(), "optimizer": optimizer.state_dict(),
                 "scheduler": scheduler.state_dict(), "step": step, "elapsed_s": elapsed + time.time() - started}
        atomic_write(out / CHECKPOINT_FILE, lambda p: torch.save(state, p))

    def evaluate() -> dict[str, Any] | None:
        if not heldout:
            return None
        metrics = validate(model, heldout)
        append_log(out, {"kind": "val", "step": step, "elapsed_s": elapsed + time.time() - started, **metrics})
        say(f"update {step}: {describe_validation(metrics)}")
        return metrics

    # 3. The stream: update k trains on samples [kB, (k+1)B) of the (seed, i) -> span function.
    sampler = SpanSampler({config.benchmark: source}, context=args.frame_stack, seed=args.seed, mode="every_target")
    stream = SpanDataset(sampler, num_samples=(args.steps - step) * args.batch_size, start=step * args.batch_size,
                         batch_size=args.batch_size, transform=functools.partial(make_example, config=config),
                         collate=functools.partial(collate, config=config))
    loader = torch.utils.data.DataLoader(stream, batch_size=None, num_workers=args.num_workers)

    # 4. The loop.
    started = time.time()
    if 0 < args.stop_after <= step:
        say(f"update {step} >= --stop-after {args.stop_after}: nothing to do")
        return 0
    window_loss, window_hits, window_count, window_start = 0.0, 0.0, 0, time.time()
    for batch in loader:
        loss, hits = loss_and_hits(model, batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), args.grad_clip)
        optimizer.step()
        scheduler.step()
        step += 1
        window_loss += float(loss.detach()) * len(hits)
        window_hits += float(hits.float().sum())
        window_count += len(hits)
        if step % args.log_every == 0 or step == args.steps:
            now = time.time()
            row = {"kind": "train", "step": step, "samples": step * args.batch_size,
                   "loss": window_loss / window_count, "lr": scheduler.get_last_lr()[0],
                   "samples_per_s": window_count / (now - window_start), "elapsed_s": elapsed + now - started}
            row["acc" if config.action_type == "text" else "mse"] = window_hits / window_count
            append_log(out, row)
            say(f"update {step}/{args.steps}: train loss {row['loss']:.4f}, "
                f"{'acc' if 'acc' in row else 'mse'} {window_hits / window_count:.3f}, "
                f"{row['samples_per_s']:.0f} samples/s")
            window_loss, window_hits, window_count, window_start = 0.0, 0.0, 0, time.time()
        if step % args.eval_every == 0 and step < args.steps:
            evaluate()
        if step % args.checkpoint_every == 0 or step == args.steps or step == args.stop_after:
            checkpoint()
        if step == args.stop_after:
            say(f"stopped at update {step} (--stop-after); rerun without it (or with a larger one) to continue")
            return 0

    # 5. Final weights and metrics.
    atomic_write(out / MODEL_FILE, lambda p: save_file(model.state_dict(), str(p)))
    final = evaluate()
    total = elapsed + time.time() - started
    summary = {"steps": step, "samples": step * args.batch_size, "elapsed_s": total, "parameters": n_params,
               "heldout": final}
    atomic_write(out / SUMMARY_FILE, lambda p: p.write_text(json.dumps(summary, indent=2)))
    say(f"done: {step} updates in {total / 60:.1f} min -> {out / MODEL_FILE}")
    if final:
        say(describe_validation(final))
    return 0


if __name__ == "__main__":
    sys.exit(main())
