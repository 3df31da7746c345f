"""The multi-embodiment action tokenizer: continuous action <-> ``M`` codes <-> LLM token ids.

``encode(actions, dataset)``: normalise with the dataset's statistics (computed on its training
actions), pad with zeros to ``max_action_dim``, encode and quantise -> int64 codes ``(B, M)`` in
``[0, codebook_size)``. ``decode(codes, dataset, action_dim)``: decode, clip to the normalised
range, un-normalise, truncate from the right to ``action_dim`` (paper: "the 21 dimension
continuous vector is truncated from the right").

Token ids (``token_ids``): the paper maps "these 512 tokens for both of the 2 codebooks to tokens
30000 - 30512": one shared range, ``id = base + code`` whatever the codebook; the position in
the action's token sequence tells the codebook. ``token_layout="per_codebook"`` instead gives
codebook ``m`` its own range, ``id = base + m * codebook_size + code``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gea_agent.tokenizer.config import BOUNDED_NORMALIZATIONS, TokenizerConfig
from gea_agent.tokenizer.model import RVQAutoencoder

FORMAT = "gea-action-tokenizer/1"
CONFIG_FILE = "tokenizer.json"
WEIGHTS_FILE = "model.safetensors"
EPS = 1e-6


@dataclass
class ActionStats:
    """Per-dimension statistics of one dataset's training actions (the normaliser)."""

    dim: int
    kind: str  # "minmax" | "zscore" | "mulaw"
    low: np.ndarray
    high: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    count: int
    mu: float = 0.0  # the companding constant of "mulaw"

    @classmethod
    def compute(cls, actions: np.ndarray, kind: str, mu: float = 0.0) -> ActionStats:
        actions = np.asarray(actions, dtype=np.float64)
        if actions.ndim != 2 or len(actions) == 0:
            raise ValueError(f"need a non-empty (N, d) array of actions, got shape {actions.shape}")
        if not np.all(np.isfinite(actions)):
            raise ValueError("actions must be finite")
        if kind == "mulaw" and not mu > 0:
            raise ValueError(f"mulaw normalisation needs mu > 0, got {mu}")
        return cls(actions.shape[1], kind, actions.min(0), actions.max(0), actions.mean(0), actions.std(0),
                   len(actions), float(mu) if kind == "mulaw" else 0.0)

    @property
    def bounded(self) -> bool:
        """Whether the training actions normalise into [-1, 1] (what decoding clips to)."""
        return self.kind in BOUNDED_NORMALIZATIONS

    def _scale(self) -> tuple[np.ndarray, np.ndarray]:
        """``normalised = (x - center) / half_range`` (mulaw: ``x / max|x|``, then companded);
        constant dimensions get scale 1."""
        if self.kind == "minmax":
            center, scale = (self.high + self.low) / 2, (self.high - self.low) / 2
        elif self.kind == "mulaw":
            center, scale = np.zeros_like(self.low), np.maximum(np.abs(self.low), np.abs(self.high))
        else:
            center, scale = self.mean, self.std
        return center, np.where(scale > EPS, scale, 1.0)

    def normalize(self, actions: np.ndarray) -> np.ndarray:
        center, scale = self._scale()
        z = (np.asarray(actions, np.float64) - center) / scale
        if self.kind == "mulaw":
            z = np.sign(z) * np.log1p(self.mu * np.abs(z)) / np.log1p(self.mu)
        return z.astype(np.float32)

    def unnormalize(self, values: np.ndarray) -> np.ndarray:
        center, scale = self._scale()
        z = np.asarray(values, np.float64)
        if self.kind == "mulaw":
            z = np.sign(z) * np.expm1(np.abs(z) * np.log1p(self.mu)) / self.mu
        return (z * scale + center).astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        extra = dict(mu=self.mu) if self.kind == "mulaw" else {}  # files of the other kinds stay as they were
        return dict(dim=self.dim, kind=self.kind, count=self.count, **extra,
                    **{k: getattr(self, k).tolist() for k in ("low", "high", "mean", "std")})

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ActionStats:
        return cls(dim=int(data["dim"]), kind=data["kind"], count=int(data["count"]), mu=float(data.get("mu", 0.0)),
                   **{k: np.asarray(data[k], dtype=np.float64) for k in ("low", "high", "mean", "std")})


class ActionTokenizer:
    """Residual-VQ tokenizer shared by every continuous-action dataset (see the module docstring)."""

    def __init__(self, config: TokenizerConfig, stats: Mapping[str, ActionStats], max_action_dim: int | None = None,
                 info: dict[str, Any] | None = None):
        if not stats:
            raise ValueError("a tokenizer needs the statistics of at least one dataset")
        largest = max(s.dim for s in stats.values())
        self.max_action_dim = int(max_action_dim or config.max_action_dim or largest)
        if largest > self.max_action_dim:
            raise ValueError(f"a dataset has {largest}-dim actions, more than max_action_dim {self.max_action_dim}")
        self.config = config
        self.stats = dict(stats)
        self.info = dict(info or {})
        self.model = RVQAutoencoder(config, self.max_action_dim)
        self.model.eval()

    # -- shapes and normalisation ----------------------------------------------------------------
    @property
    def num_codebooks(self) -> int:
        return self.config.num_codebooks

    @property
    def codebook_size(self) -> int:
        return self.config.codebook_size

    def dataset_key(self, spec: Any) -> str:
        """The statistics key of an :class:`~gea_envs.EmbodimentSpec`: its benchmark, or
        ``benchmark/task`` for a benchmark whose tasks have different action dims (dm-control's
        embodiments), which the trainer normalises per task."""
        for key in (spec.benchmark, f"{spec.benchmark}/{spec.task}"):
            if key in self.stats:
                return key
        raise KeyError(f"no normalisation statistics for {spec.benchmark}/{spec.task}; known: {sorted(self.stats)}")

    def _stats(self, dataset: str) -> ActionStats:
        if dataset not in self.stats:
            raise KeyError(f"no normalisation statistics for dataset {dataset!r}; known: {sorted(self.stats)}")
        return self.stats[dataset]

    def prepare(self, actions: np.ndarray, dataset: str) -> tuple[np.ndarray, np.ndarray]:
        """Normalised actions padded to ``max_action_dim`` and the mask of their real dimensions."""
        stats = self._stats(dataset)
        actions = np.asarray(actions, dtype=np.float32)
        if actions.ndim != 2 or actions.shape[1] != stats.dim:
            raise ValueError(f"dataset {dataset!r} has {stats.dim}-dim actions, got shape {actions.shape}")
        padded = np.zeros((len(actions), self.max_action_dim), np.float32)
        padded[:, : stats.dim] = stats.normalize(actions)
        mask = np.zeros_like(padded)
        mask[:, : stats.dim] = 1.0
        return padded, mask

    # -- the API ------------------------------------------------------------------------------
    def encode(self, actions: np.ndarray | torch.Tensor, dataset: str) -> np.ndarray:
        """Actions ``(B, d)`` (or ``(d,)``) of ``dataset`` -> int64 codes ``(B, M)`` (or ``(M,)``)
        in ``[0, codebook_size)``."""
        array = actions.detach().cpu().numpy() if isinstance(actions, torch.Tensor) else np.asarray(actions)
        single = array.ndim == 1
        padded, _ = self.prepare(array[None] if single else array, dataset)
        self.model.eval()
        codes = self.model.encode(torch.from_numpy(padded)).cpu().numpy().astype(np.int64)
        return codes[0] if single else codes

    def decode(self, codes: np.ndarray | torch.Tensor, dataset: str, action_dim: int | None = None,
               clip: bool = True) -> np.ndarray:
        """Codes ``(B, M)`` (or ``(M,)``) -> float32 actions ``(B, action_dim)`` of ``dataset``.

        ``action_dim`` defaults to the dataset's; ``clip`` limits the output to the range its
        training actions spanned (minmax and mulaw normalisation) before un-normalising.
        """
        array = codes.detach().cpu().numpy() if isinstance(codes, torch.Tensor) else np.asarray(codes)
        single = array.ndim == 1
        array = array[None] if single else array
        self._check_codes(array)
        stats = self._stats(dataset)
        action_dim = stats.dim if action_dim is None else action_dim
        if not 1 <= action_dim <= self.max_action_dim:
            raise ValueError(f"action_dim must be in [1, {self.max_action_dim}], got {action_dim}")
        self.model.eval()
        values = self.model.decode(torch.from_numpy(array.astype(np.int64))).cpu().numpy()
        out = values[:, : max(action_dim, stats.dim)]
        real = out[:, : stats.dim]
        if clip and stats.bounded:
            real = np.clip(real, -1.0, 1.0)
        out = np.concatenate([stats.unnormalize(real), out[:, stats.dim:]], axis=1)[:, :action_dim]
        out = out.astype(np.float32)
        return out[0] if single else out

    def _check_codes(self, codes: np.ndarray) -> None:
        if codes.ndim != 2 or codes.shape[1] != self.num_codebooks:
            raise ValueError(f"codes must be (B, {self.num_codebooks}), got shape {codes.shape}")
        if codes.size and (codes.min() < 0 or codes.max() >= self.codebook_size):
            raise ValueError(f"codes must be in [0, {self.codebook_size}), got [{codes.min()}, {codes.max()}]")

    def token_ids(self, codes: np.ndarray | torch.Tensor) -> np.ndarray:
        """Codes ``(..., M)`` -> LLM token ids of the same shape (see the module docstring)."""
        array = codes.detach().cpu().numpy() if isinstance(codes, torch.Tensor) else np.asarray(codes)
        self._check_codes(array.reshape(-1, self.num_codebooks))
        offsets = self._offsets()
        return (array.astype(np.int64) + offsets).astype(np.int64)

    def codes_from_token_ids(self, ids: np.ndarray | torch.Tensor) -> np.ndarray:
        """The inverse of :meth:`token_ids`; raises ``ValueError`` on an id outside the action range."""
        array = ids.detach().cpu().numpy() if isinstance(ids, torch.Tensor) else np.asarray(ids)
        if array.shape[-1:] != (self.num_codebooks,):
            raise ValueError(f"token ids must be (..., {self.num_codebooks}), got shape {array.shape}")
        codes = array.astype(np.int64) - self._offsets()
        if codes.size and (codes.min() < 0 or codes.max() >= self.codebook_size):
            raise ValueError(f"token ids outside the action vocabulary {self.vocab_range}: {array.tolist()}")
        return codes

    def _offsets(self) -> np.ndarray:
        base = self.config.token_base
        if self.config.token_layout == "shared":
            return np.full(self.num_codebooks, base, dtype=np.int64)
        return base + self.codebook_size * np.arange(self.num_codebooks, dtype=np.int64)

    def allowed_token_ids(self, position: int) -> range:
        """LLM ids allowed at position ``position`` (``0 .. M-1``) of an action's tokens."""
        if not 0 <= position < self.num_codebooks:
            raise IndexError(f"an action has {self.num_codebooks} tokens, got position {position}")
        start = int(self._offsets()[position])
        return range(start, start + self.codebook_size)

    @property
    def vocab_range(self) -> range:
        """Every LLM id the tokenizer uses (``[30000, 30512)`` for the paper's shared layout)."""
        ends = self._offsets() + self.codebook_size
        return range(int(self._offsets().min()), int(ends.max()))

    def reconstruct(self, actions: np.ndarray, dataset: str) -> np.ndarray:
        return self.decode(self.encode(actions, dataset), dataset)

    # -- persistence ----------------------------------------------------------------------------
    def save(self, directory: str | Path) -> Path:
        from safetensors.torch import save_model

        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        save_model(self.model, str(directory / WEIGHTS_FILE))
        meta = dict(format=FORMAT, config=self.config.to_dict(), max_action_dim=self.max_action_dim,
                    datasets={k: v.to_dict() for k, v in sorted(self.stats.items())}, info=self.info)
        (directory / CONFIG_FILE).write_text(json.dumps(meta, indent=1, sort_keys=True))
        return directory

    @classmethod
    def load(cls, directory: str | Path) -> ActionTokenizer:
        from safetensors.torch import load_model

        directory = Path(directory)
        meta = json.loads((directory / CONFIG_FILE).read_text())
        if meta.get("format") != FORMAT:
            raise ValueError(f"{directory / CONFIG_FILE}: format {meta.get('format')!r}, expected {FORMAT!r}")
        stats = {k: ActionStats.from_dict(v) for k, v in meta["datasets"].items()}
        tokenizer = cls(TokenizerConfig.from_dict(meta["config"]), stats, meta["max_action_dim"], meta.get("info"))
        load_model(tokenizer.model, str(directory / WEIGHTS_FILE))
        tokenizer.model.eval()
        return tokenizer
