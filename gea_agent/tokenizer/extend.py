"""Give a trained action tokenizer the statistics of new datasets, its weights unchanged.

Usage::

    python -m gea_agent.tokenizer.extend --tokenizer gea_agent/checkpoints/gea-generalist/action_tokenizer \\
        --data runs/data/home_pick-train-128 [DIR ...] --out runs/tokenizer/generalist-home [--declared-range]

A GEA model that learned a tokenizer's codes cannot take a retrained tokenizer without relearning
them; a new dataset whose actions the existing codebooks already reconstruct can join through its
normaliser alone: the statistics of its train actions (the tokenizer's own normalisation, the same
held-out episodes as training would choose) are added and every code keeps its meaning for the
datasets the tokenizer had. The log reports each new dataset's held-out reconstruction MSE, which
says whether the codebooks fit it (``benchmarks/tokenizer_closed_loop.py`` says whether the expert
still succeeds through them). ``gea-sft --init CKPT --action-tokenizer OUT`` accepts the result
for a checkpoint whose tokenizer it extends (:func:`extends`).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gea_agent.tokenizer.tokenizer import ActionStats, ActionTokenizer
from gea_agent.tokenizer.train import ActionData, evaluate, load_actions


def declared_ranges(paths: list[str]) -> dict[str, tuple[float, float]]:
    """``{dataset: (action_low, action_high)}`` of the embodiments recorded in dataset directories."""
    from gea_api.datasets.loader import open_source

    ranges: dict[str, tuple[float, float]] = {}
    for path in paths:
        if str(path).endswith(".npz"):
            raise ValueError(f"{path}: an action file records no embodiment, so no declared action range; "
                             "give dataset directories or leave out --declared-range")
        source = open_source(path)
        for ref in source.refs:
            spec = source.spec_of(ref)
            if spec.action_type == "continuous":
                ranges[ref.dataset] = (float(spec.action_low), float(spec.action_high))
    return ranges


def with_datasets(tokenizer: ActionTokenizer, data: dict[str, ActionData],
                  ranges: dict[str, tuple[float, float]] | None = None) -> tuple[ActionTokenizer, list[str]]:
    """A copy of ``tokenizer`` (weights shared) holding statistics for the datasets of ``data`` it lacks,
    and the names added. A dataset it already has keeps its statistics.

    ``ranges`` (minmax normalisation only): normalise a dataset over its declared action range instead
    of its actions' min and max. Where the data span part of a dimension, min/max stretches it onto
    the whole of [-1, 1]: Home's Place grasps only in [-1, 0], so its "hold" (0) would become +1 and
    the codebooks, fitted to another domain, would return it with errors up to 0.49, next to the
    release threshold (-0.5). Over the declared [-1, 1] it stays 0.
    """
    if ranges and tokenizer.config.normalization != "minmax":
        raise ValueError(f"declared action ranges replace minmax statistics; this tokenizer normalises with "
                         f"{tokenizer.config.normalization!r}")
    stats = dict(tokenizer.stats)
    added = []
    for name, item in sorted(data.items()):
        if name in stats:
            continue
        dim = item.train.shape[1]
        if dim > tokenizer.max_action_dim:
            raise ValueError(f"dataset {name!r} has {dim}-dim actions; this tokenizer encodes at most "
                             f"{tokenizer.max_action_dim} (train a new one: python -m gea_agent.tokenizer.train)")
        config = tokenizer.config
        stats[name] = ActionStats.compute(item.train, config.normalization,
                                          config.mulaw_mu if config.normalization == "mulaw" else 0.0)
        if ranges and name in ranges:
            low, high = ranges[name]
            stats[name].low, stats[name].high = np.full(dim, low), np.full(dim, high)
        added.append(name)
    extended = copy.copy(tokenizer)
    extended.stats = stats
    extended.info = dict(tokenizer.info, extended_with={
        name: dict(train_actions=int(len(data[name].train)), heldout_actions=int(len(data[name].heldout)),
                   episodes=list(data[name].episodes)) for name in added})
    return extended, added


def extends(new: ActionTokenizer, old: ActionTokenizer) -> str | None:
    """``None`` when ``new`` is ``old`` plus statistics of other datasets (same config but for the token
    base, same codebooks and weights; every dataset of ``old`` with the same statistics), else the first
    difference found."""
    # token_base is where a model places the codes among its ids (GEAModel rebases it), not part of the codes.
    new_config, old_config = (dict(t.config.to_dict(), token_base=None) for t in (new, old))
    if new_config != old_config:
        return "the configs differ"
    if new.max_action_dim != old.max_action_dim:
        return f"max_action_dim {new.max_action_dim} != {old.max_action_dim}"
    for name, stats in old.stats.items():
        if name not in new.stats:
            return f"it lacks the statistics of {name!r}"
        if new.stats[name].to_dict() != stats.to_dict():
            return f"its statistics of {name!r} differ"
    new_state, old_state = new.model.state_dict(), old.model.state_dict()
    if new_state.keys() != old_state.keys():
        return "the weights' names differ"
    for key, value in old_state.items():
        if not torch.equal(new_state[key], value):
            return f"the weights differ ({key})"
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gea_agent.tokenizer.extend", description=__doc__.split("\n\n")[0])
    parser.add_argument("--tokenizer", required=True, help="the trained tokenizer's directory")
    parser.add_argument("--data", nargs="+", required=True,
                        help="dataset directories or action-only .npz files, as python -m gea_agent.tokenizer.train")
    parser.add_argument("--out", required=True, help="output directory of the extended tokenizer")
    parser.add_argument("--declared-range", action="store_true",
                        help="normalise the new datasets over the action range their embodiment declares "
                             "(EmbodimentSpec.action_low/high) instead of their actions' min and max")
    parser.add_argument("--val-fraction", type=float, help="held-out share of episodes (default: the tokenizer's)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    tokenizer = ActionTokenizer.load(args.tokenizer)
    val_fraction = args.val_fraction if args.val_fraction is not None else tokenizer.info.get("val_fraction", 0.1)
    data = load_actions(args.data, val_fraction)
    extended, added = with_datasets(tokenizer, data, declared_ranges(args.data) if args.declared_range else None)
    if not added:
        raise SystemExit(f"every dataset of {args.data} is already in {args.tokenizer}: nothing to add")
    out = Path(args.out)
    extended.save(out)
    metrics: dict[str, Any] = evaluate(extended, data, "heldout", max_actions=None)
    metrics.update(added=added, base=str(args.tokenizer), val_fraction=val_fraction, declared_range=args.declared_range)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1, sort_keys=True))
    for name, item in metrics["datasets"].items():
        kind = "added" if name in added else "had"
        print(f"{name} ({kind}, {data[name].train.shape[1]}-dim): held-out reconstruction MSE {item['mse']:.5f} "
              f"(normalised), max |error| {item['max_abs_err_raw']:.4f} (raw), {item['actions']} actions")
    print(f"codes used {[c['codes_used'] for c in metrics['codebooks']]}; saved {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
