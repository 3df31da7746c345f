"""gea-sft update speed on a mix of datasets: one padded LM forward a batch vs length-grouped forwards.

A batch pads every row to its longest (GEAModel.collate); where the datasets' prompts differ in
length (a LangR prompt is ~500 text tokens, BabyAI's ~70) most of a mixed batch is padding. With
``group_by_length`` (gea-sft's default) the vision tower still sees all frames at once and the LM
runs once per group of similar-length rows (gea_agent.mllm.model.length_groups). Both modes run
forward + backward on the same batches (spans drawn as gea-sft draws them, ``--weights`` as its
flag), alternating in rounds so load from other jobs hits both alike; each mode reports the
median of its rounds. Also printed: the largest difference between the two modes' batch losses
(float rounding only) and the tokens each mode pushes through the LM.

Usage:
    python benchmarks/gea_sft_throughput.py --data runs/data/babyai-train-128-17k runs/data/langr-train-128
    python benchmarks/gea_sft_throughput.py --init generalist --data D1 D2 D3 --weights babyai=2 --rounds 5
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch

from gea_agent.checkpoints import resolve_checkpoint
from gea_agent.data.sampler import SpanSampler
from gea_agent.mllm import GEAModel
from gea_agent.mllm.model import GROUP_OVERHEAD_TOKENS, length_groups
from gea_agent.mllm.sft import make_batch, open_sources, parse_weights


def step_seconds(model: GEAModel, batches: list[dict[str, torch.Tensor]], grouped: bool,
                 overhead: int) -> tuple[float, list[float]]:
    """Seconds of forward + backward over ``batches`` and each batch's mean loss."""
    losses = []
    started = time.perf_counter()
    for batch in batches:
        model.zero_grad(set_to_none=True)
        token_losses, _ = model.token_losses(batch, group_by_length=grouped, group_overhead=overhead)
        loss = token_losses.mean()
        loss.backward()
        losses.append(float(loss.detach()))
    return time.perf_counter() - started, losses


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--init", default="generalist", help="GEA checkpoint (a directory or a shipped name)")
    parser.add_argument("--data", nargs="+", required=True, help="gea-collect dataset directories")
    parser.add_argument("--weights", help="dataset weights as gea-sft's --weights")
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--batches", type=int, default=8, help="batches a round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--overhead", type=int, default=GROUP_OVERHEAD_TOKENS,
                        help="length_groups' per-forward cost in tokens")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    model = GEAModel.load(resolve_checkpoint("gea", args.init))
    model.train()
    sampler = SpanSampler(open_sources(args.data), weights=parse_weights(args.weights),
                          context=model.config.context, seed=args.seed, mode="every_target")
    started = time.perf_counter()
    batches, names = [], []
    for b in range(args.batches):
        spans = [sampler.sample(i) for i in range(b * args.batch_size, (b + 1) * args.batch_size)]
        batch, datasets = make_batch(model, spans)
        batches.append(batch)
        names.extend(datasets)
    build_s = time.perf_counter() - started
    samples = args.batches * args.batch_size
    padded = sum(b["attention_mask"].numel() for b in batches) / len(batches)
    real = sum(int(b["attention_mask"].sum()) for b in batches) / len(batches)
    grouped_tokens, forwards = 0.0, 0
    for b in batches:
        lengths = b["attention_mask"].sum(1).tolist()
        groups = length_groups(lengths, args.overhead)
        grouped_tokens += sum(len(g) * max(lengths[r] for r in g) for g in groups) / len(batches)
        forwards += len(groups)
    shares = {name: round(names.count(name) / len(names), 3) for name in sorted(set(names))}
    print(f"model {args.init}: {sum(p.numel() for p in model.parameters()) / 1e6:.2f}M parameters, "
          f"batch {args.batch_size}, {args.batches} batches a round, {args.rounds} rounds, {args.threads} thread(s)")
    print(f"rows by dataset: {shares}; building the batches: {samples / build_s:.1f} samples/s")
    print(f"LM tokens a batch: real {real:.0f}, padded batch {padded:.0f}, grouped {grouped_tokens:.0f} "
          f"({forwards / len(batches):.2f} forwards a batch)")

    times: dict[str, list[float]] = {"padded": [], "grouped": []}
    losses: dict[str, list[float]] = {}
    for _ in range(args.rounds):
        for mode in times:
            seconds, round_losses = step_seconds(model, batches, mode == "grouped", args.overhead)
            times[mode].append(seconds)
            losses[mode] = round_losses
    rates = {mode: samples / statistics.median(values) for mode, values in times.items()}
    for mode, rate in rates.items():
        print(f"{mode:8s} forward + backward: {rate:6.1f} samples/s (median of {args.rounds} rounds)")
    print(f"speed-up: {rates['grouped'] / rates['padded']:.2f}x; largest batch-loss difference "
          f"{max(abs(a - b) for a, b in zip(losses['padded'], losses['grouped'], strict=True)):.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
