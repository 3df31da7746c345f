"""Train the action tokenizer on the continuous actions of one or more datasets.

Usage::

    python -m gea_agent.tokenizer.train --data runs/data/metaworld-train [DIR ...] --config small \\
        --out runs/tokenizer/small [--updates N] [--seed 0] [--threads 1] [--val-fraction 0.1]

Every dataset directory (GEA, LeRobot or RLDS export; see :mod:`gea_api.datasets.loader`), or
action-only ``.npz`` file (:func:`write_action_file`), is read for its actions only; sources with
the same dataset name are merged. Text-action datasets are skipped. A fixed fraction of each
dataset's *episodes* (chosen by a hash of dataset/task/episode, see :func:`is_heldout`) is held
out: normalisation statistics come from the rest, and the log reports reconstruction MSE on the
held-out actions (in normalised units, the real dimensions only) per dataset. The tokenizer is saved to ``--out`` with
``train_log.jsonl`` and ``metrics.json``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gea_agent.tokenizer.config import BOUNDED_NORMALIZATIONS, CONFIGS, NORMALIZATIONS, TokenizerConfig, get_config
from gea_agent.tokenizer.tokenizer import ActionStats, ActionTokenizer


def is_heldout(dataset: str, task: str, episode: int, fraction: float) -> bool:
    """Whether an episode is in the held-out part (stable: a hash of its identity)."""
    digest = hashlib.sha256(f"{dataset}/{task}/{episode}".encode()).digest()
    return int.from_bytes(digest[:4], "little") / 2**32 < fraction


@dataclass
class ActionData:
    """The actions of one dataset, split by episode into train and held-out."""

    name: str
    train: np.ndarray  # float32 (N, d)
    heldout: np.ndarray  # float32 (M, d)
    episodes: tuple[int, int]  # (train, held-out) episode counts


def load_actions(paths: Sequence[str | Path], val_fraction: float = 0.1, log: Any = print) -> dict[str, ActionData]:
    """Continuous actions per dataset name from dataset directories (frames are not decoded)."""
    from gea_api.datasets.loader import open_source

    by_task: dict[tuple[str, str], dict[str, list[np.ndarray]]] = {}
    for path in paths:
        if str(path).endswith(".npz"):
            for dataset, task, episode, actions in read_action_file(path):
                split = "heldout" if is_heldout(dataset, task, episode, val_fraction) else "train"
                by_task.setdefault((dataset, task), {"train": [], "heldout": []})[split].append(actions)
            continue
        source = open_source(path)
        for index, ref in enumerate(source.refs):
            spec = source.spec_of(ref)
            if spec.action_type != "continuous":
                continue
            split = "heldout" if is_heldout(ref.dataset, ref.task, ref.episode, val_fraction) else "train"
            by_task.setdefault((ref.dataset, ref.task), {"train": [], "heldout": []})[split].append(
                np.asarray(source.read_actions(index), np.float32))
        if not any(s.spec_of(r).action_type == "continuous" for s in [source] for r in source.refs):
            log(f"skipping {path}: no continuous-action episodes")
    parts = _group_by_dataset(by_task)
    data = {}
    for name, split in sorted(parts.items()):
        if not split["train"]:
            raise ValueError(f"dataset {name!r}: every episode is held out; lower --val-fraction")
        dim = split["train"][0].shape[1]
        heldout = np.concatenate(split["heldout"]) if split["heldout"] else np.zeros((0, dim), np.float32)
        data[name] = ActionData(name, np.concatenate(split["train"]), heldout,
                                (len(split["train"]), len(split["heldout"])))
    if not data:
        raise ValueError(f"no continuous actions in {list(map(str, paths))}")
    return data


ACTION_FILE_KEYS = ("dataset", "task", "episode", "length", "actions")


def write_action_file(path: str | Path, dataset: str, episodes: Sequence[tuple[str, int, np.ndarray]]) -> Path:
    """Save episodes' continuous actions alone, ``(task, episode number, actions (T, d))`` each, as an
    ``.npz`` that ``--data`` reads like a dataset directory of those episodes (for action-only
    collections, e.g. ``scripts/maniskill_tracking_check.py --save-actions``: no frames)."""
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"an action file must end in .npz, got {path}")
    if not episodes:
        raise ValueError("no episodes to save")
    arrays = [np.asarray(a, np.float32) for _, _, a in episodes]
    if any(a.ndim != 2 or a.shape[1] != arrays[0].shape[1] or len(a) == 0 for a in arrays):
        raise ValueError("every episode needs a non-empty (T, d) array of actions with the same d")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, dataset=np.asarray(dataset), task=np.asarray([t for t, _, _ in episodes]),
             episode=np.asarray([e for _, e, _ in episodes], np.int64),
             length=np.asarray([len(a) for a in arrays], np.int64), actions=np.concatenate(arrays))
    return path


def read_action_file(path: str | Path) -> list[tuple[str, str, int, np.ndarray]]:
    """``(dataset, task, episode, actions)`` of every episode of a :func:`write_action_file` file."""
    with np.load(path, allow_pickle=False) as f:
        missing = [k for k in ACTION_FILE_KEYS if k not in f.files]
        if missing:
            raise ValueError(f"{path}: not an action file, missing {missing}")
        dataset, length, actions = str(f["dataset"]), f["length"], f["actions"].astype(np.float32)
        if length.sum() != len(actions) or len(length) != len(f["task"]) or len(length) != len(f["episode"]):
            raise ValueError(f"{path}: episode lengths {int(length.sum())} do not match {len(actions)} actions")
        ends = np.cumsum(length)
        return [(dataset, str(t), int(e), actions[end - n: end])
                for t, e, n, end in zip(f["task"], f["episode"], length, ends, strict=True)]


def _group_by_dataset(by_task: dict[tuple[str, str], dict[str, list[np.ndarray]]]) -> dict[str, dict[str, list]]:
    """One normaliser per dataset; a dataset whose tasks differ in action dim (dm-control: one
    embodiment per task) gets one per task, keyed ``dataset/task`` (``ActionTokenizer.dataset_key``)."""
    dims: dict[str, set[int]] = {}
    for (dataset, _), split in by_task.items():
        dims.setdefault(dataset, set()).update(a.shape[1] for a in split["train"] + split["heldout"])
    parts: dict[str, dict[str, list]] = {}
    for (dataset, task), split in sorted(by_task.items()):
        key = dataset if len(dims[dataset]) == 1 else f"{dataset}/{task}"
        merged = parts.setdefault(key, {"train": [], "heldout": []})
        merged["train"] += split["train"]
        merged["heldout"] += split["heldout"]
    return parts


def augment(x: np.ndarray, mask: np.ndarray, noise: float, normalization: str, rng: np.random.Generator) -> np.ndarray:
    """``x`` with Gaussian noise (std ``noise``) on the real dims of a random half of its rows;
    clipped to [-1, 1] under minmax and mulaw normalisation (the range decoding clips to)."""
    noisy = rng.random(len(x)) < 0.5
    out = x.copy()
    out[noisy] += (rng.standard_normal(x[noisy].shape) * noise).astype(np.float32) * mask[noisy]
    return np.clip(out, -1.0, 1.0) if normalization in BOUNDED_NORMALIZATIONS else out


def lr_factor(step: int, total: int, warmup_fraction: float) -> float:
    """Linear warm-up over the first ``warmup_fraction`` of updates, then cosine decay to 0."""
    warmup = max(1, int(round(total * warmup_fraction)))
    if step < warmup:
        return (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def evaluate(tokenizer: ActionTokenizer, data: dict[str, ActionData], which: str = "heldout",
             max_actions: int | None = 20_000) -> dict[str, Any]:
    """Reconstruction MSE per dataset (normalised units, real dims; and in raw action units) and code usage."""
    per_dataset: dict[str, dict[str, float]] = {}
    used = [np.zeros(tokenizer.codebook_size, bool) for _ in range(tokenizer.num_codebooks)]
    counts = [np.zeros(tokenizer.codebook_size, np.int64) for _ in range(tokenizer.num_codebooks)]
    for name, item in data.items():
        actions = getattr(item, which)
        if max_actions is not None and len(actions) > max_actions:
            actions = actions[np.random.default_rng(0).choice(len(actions), max_actions, replace=False)]
        if len(actions) == 0:
            continue
        codes = tokenizer.encode(actions, name)
        recon = tokenizer.decode(codes, name)
        stats = tokenizer.stats[name]
        per_dataset[name] = dict(
            mse=float(np.mean((stats.normalize(recon) - stats.normalize(actions)) ** 2)),
            mse_raw=float(np.mean((recon - actions) ** 2)),
            max_abs_err_raw=float(np.max(np.abs(recon - actions))),
            actions=int(len(actions)),
        )
        for m in range(tokenizer.num_codebooks):
            used[m][codes[:, m]] = True
            counts[m] += np.bincount(codes[:, m], minlength=tokenizer.codebook_size)
    usage = []
    for m in range(tokenizer.num_codebooks):
        p = counts[m] / max(1, counts[m].sum())
        nonzero = p[p > 0]
        usage.append(dict(codes_used=int(used[m].sum()), perplexity=float(np.exp(-(nonzero * np.log(nonzero)).sum()))))
    mses = [v["mse"] for v in per_dataset.values()]
    return dict(datasets=per_dataset, mse_avg=float(np.mean(mses)) if mses else float("nan"), codebooks=usage)


def train(data: dict[str, ActionData], config: TokenizerConfig, seed: int = 0, log_every: int = 500,
          log_file: Path | None = None, log: Any = print) -> tuple[ActionTokenizer, list[dict[str, Any]]]:
    """Fit normalisers on the train actions, then the RVQ autoencoder; return it and the log."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    stats = {name: ActionStats.compute(item.train, config.normalization, config.mulaw_mu)
             for name, item in data.items()}
    tokenizer = ActionTokenizer(config, stats)
    model = tokenizer.model
    prepared = {name: tokenizer.prepare(item.train, name) for name, item in data.items()}
    names = list(prepared)
    sizes = np.asarray([len(prepared[n][0]) for n in names], np.float64)
    dataset_p = np.full(len(names), 1 / len(names)) if config.balance == "dataset" else sizes / sizes.sum()
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda step: lr_factor(step, config.updates, config.warmup_fraction))
    history: list[dict[str, Any]] = []
    handle = log_file.open("w") if log_file is not None else None

    def batch(size: int) -> tuple[torch.Tensor, torch.Tensor]:
        which = rng.choice(len(names), size=size, p=dataset_p)
        xs, masks = [], []
        for k in np.unique(which):
            x, mask = prepared[names[k]]
            rows = rng.integers(len(x), size=int((which == k).sum()))
            xs.append(x[rows])
            masks.append(mask[rows])
        x, mask = np.concatenate(xs), np.concatenate(masks)
        if config.augment_noise > 0:
            x = augment(x, mask, config.augment_noise, config.normalization, rng)
        return torch.from_numpy(x), torch.from_numpy(mask)

    start = time.perf_counter()
    model.train()
    # k-means initialisation of the codebooks on a batch with more vectors than codes.
    with torch.no_grad():
        model(batch(max(config.batch_size, 4 * config.codebook_size))[0])
    running = []
    for step in range(config.updates):
        x, mask = batch(config.batch_size)
        recon, _, commit = model(x)
        mse = (((recon - x) ** 2) * mask).sum() / mask.sum()
        loss = mse + commit  # the library weights the commitment loss (commitment_weight)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        schedule.step()
        running.append(float(mse.detach()))
        if (step + 1) % log_every == 0 or step + 1 == config.updates:
            model.eval()
            metrics = evaluate(tokenizer, data, "heldout")
            model.train()
            entry = dict(update=step + 1, train_mse=float(np.mean(running)), commit=float(commit.detach()),
                         heldout_mse_avg=metrics["mse_avg"], heldout=metrics["datasets"],
                         codes_used=[c["codes_used"] for c in metrics["codebooks"]],
                         lr=schedule.get_last_lr()[0], seconds=round(time.perf_counter() - start, 1))
            history.append(entry)
            running = []
            log(f"update {entry['update']:>6}: train mse {entry['train_mse']:.5f}  held-out mse "
                f"{entry['heldout_mse_avg']:.5f}  codes used {entry['codes_used']}  ({entry['seconds']}s)")
            if handle is not None:
                handle.write(json.dumps(entry) + "\n")
                handle.flush()
    model.eval()
    if handle is not None:
        handle.close()
    tokenizer.info = dict(seed=seed, updates=config.updates, seconds=round(time.perf_counter() - start, 1),
                          datasets={n: dict(train_actions=int(len(d.train)), heldout_actions=int(len(d.heldout)),
                                            episodes=list(d.episodes)) for n, d in data.items()})
    return tokenizer, history


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gea_agent.tokenizer.train", description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", nargs="+", required=True,
                        help="dataset directories or action-only .npz files (write_action_file)")
    parser.add_argument("--config", default="small", choices=sorted(CONFIGS))
    parser.add_argument("--out", required=True, help="output directory of the tokenizer")
    parser.add_argument("--updates", type=int, help="override the config's number of updates")
    parser.add_argument("--batch-size", type=int, help="override the config's batch size")
    parser.add_argument("--lr", type=float, help="override the config's learning rate")
    parser.add_argument("--augment-noise", type=float,
                        help="override the config's augment_noise (normalised std on half of each batch)")
    parser.add_argument("--num-codebooks", type=int, help="override the config's codebooks (tokens per action)")
    parser.add_argument("--codebook-size", type=int, help="override the config's codes per codebook")
    parser.add_argument("--normalization", choices=NORMALIZATIONS,
                        help="override the config's normalisation (mulaw: finer codes for small actions)")
    parser.add_argument("--mulaw-mu", type=float, help="override the config's mulaw_mu (with --normalization mulaw)")
    parser.add_argument("--max-action-dim", type=int, help="pad actions to this many dims (default: config/data)")
    parser.add_argument("--val-fraction", type=float, default=0.1, help="held-out share of episodes (default 0.1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest on 2 cores)")
    parser.add_argument("--log-every", type=int, default=500)
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    torch.set_num_threads(args.threads)
    config = get_config(args.config).with_(updates=args.updates, batch_size=args.batch_size, lr=args.lr,
                                           max_action_dim=args.max_action_dim, augment_noise=args.augment_noise,
                                           normalization=args.normalization, mulaw_mu=args.mulaw_mu,
                                           num_codebooks=args.num_codebooks, codebook_size=args.codebook_size)
    data = load_actions(args.data, args.val_fraction)
    for name, item in data.items():
        print(f"{name}: {len(item.train)} train / {len(item.heldout)} held-out actions "
              f"({item.episodes[0]} / {item.episodes[1]} episodes), dim {item.train.shape[1]}", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tokenizer, history = train(data, config, seed=args.seed, log_every=args.log_every,
                               log_file=out / "train_log.jsonl", log=lambda m: print(m, flush=True))
    tokenizer.info.update(val_fraction=args.val_fraction, data=[str(p) for p in args.data], threads=args.threads)
    tokenizer.save(out)
    final = evaluate(tokenizer, data, "heldout", max_actions=None)
    final["train"] = evaluate(tokenizer, data, "train")["datasets"]
    (out / "metrics.json").write_text(json.dumps(final, indent=1, sort_keys=True))
    print("held-out reconstruction MSE: " + ", ".join(f"{k} {v['mse']:.5f}" for k, v in final["datasets"].items())
          + f"; average {final['mse_avg']:.5f}; codes used {[c['codes_used'] for c in final['codebooks']]}")
    print(f"saved {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
