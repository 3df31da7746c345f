"""Held-out reconstruction MSE of a trained action tokenizer, per dataset and averaged, and codebook usage.

Paper (appendix "Continuous Multi-Embodiment Tokenizer Details"): validation MSE on unseen
actions ~0.0038 averaged over datasets, 0.002-0.007 per dataset. MSE here is in normalised
units (each dataset's training range mapped to [-1, 1]) over the real action dimensions; raw
units are printed too. ``--split heldout`` (default) uses the episodes the trainer held out of
the given directories (same hash rule); ``--split all`` uses every episode (e.g. a directory
collected with another seed, never seen in training).

Usage:
    python benchmarks/tokenizer_reconstruction.py --tokenizer runs/tokenizer/small \\
        --data runs/data/metaworld-train-64 [--split heldout|all]
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import torch

from gea_agent.tokenizer import ActionTokenizer
from gea_agent.tokenizer.train import ActionData, evaluate, load_actions


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tokenizer", required=True)
    parser.add_argument("--data", nargs="+", required=True)
    parser.add_argument("--split", choices=("heldout", "all"), default="heldout")
    parser.add_argument("--json", help="also write the numbers to this file")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    tokenizer = ActionTokenizer.load(args.tokenizer)
    fraction = tokenizer.info.get("val_fraction", 0.1)
    data = load_actions(args.data, val_fraction=fraction if args.split == "heldout" else 0.0, log=lambda m: None)
    if args.split == "all":
        data = {n: ActionData(n, d.train, d.train, d.episodes) for n, d in data.items()}
    metrics = evaluate(tokenizer, data, "heldout", max_actions=None)
    print(f"tokenizer {args.tokenizer} ({tokenizer.config.name}: {tokenizer.num_codebooks} x "
          f"{tokenizer.codebook_size} codes, padded to {tokenizer.max_action_dim} dims); split: {args.split}")
    print(f"{'dataset':<20} {'actions':>8} {'MSE (norm.)':>12} {'MSE (raw)':>11} {'max |err|':>10}")
    for name, row in metrics["datasets"].items():
        print(f"{name:<20} {row['actions']:>8} {row['mse']:>12.5f} {row['mse_raw']:>11.5f} "
              f"{row['max_abs_err_raw']:>10.4f}")
    print(f"{'average':<20} {'':>8} {metrics['mse_avg']:>12.5f}   (paper: ~0.0038; 0.002-0.007 per dataset)")
    for m, usage in enumerate(metrics["codebooks"]):
        print(f"codebook {m}: {usage['codes_used']}/{tokenizer.codebook_size} codes used, "
              f"perplexity {usage['perplexity']:.1f}")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(metrics, handle, indent=1)
    return 0 if np.isfinite(metrics["mse_avg"]) else 1


if __name__ == "__main__":
    sys.exit(main())
