"""Open any supported dataset as an :class:`EpisodeSource`; load episodes in the common schema.

>>> episodes = load_episodes("data/babyai-train")          # GEA shards (gea-collect)
>>> dataset = EpisodeDataset(["data/babyai-train", "data/lerobot-pusht"])
>>> len(dataset), dataset[0].frames.shape

Layouts (``layout="auto"`` picks by what the directory holds):

* ``"gea"``: a ``gea-collect`` directory (``manifest.json``, ``data/<task>/attempts-*.parquet``);
* ``"lerobot"``: a LeRobot v2.x directory (``meta/info.json``);
* ``"rlds"``: RLDS-style step exports (``.npz`` / ``.parquet`` with ``steps/...`` keys).
"""

from __future__ import annotations

import bisect
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gea_envs._deps import extra_imports

with extra_imports("The episode dataset format (Parquet)"):
    import pyarrow.parquet as pq

from gea_api.datasets.episode import Episode
from gea_api.datasets.external import LeRobotSource, RLDSSource
from gea_api.datasets.native import DatasetFormatError, NativeSource, is_native
from gea_api.datasets.sources import EpisodeRef, EpisodeSource

LAYOUTS = ("auto", "gea", "lerobot", "rlds")


def detect_layout(path: str | Path) -> str:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such dataset")
    if path.is_dir() and (path / "meta" / "info.json").is_file():
        return "lerobot"
    if path.is_dir() and is_native(path):
        return "gea"
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.suffix in (".npz", ".parquet"))
    for file in files[:1]:
        keys = list(np.load(file).keys()) if file.suffix == ".npz" else pq.read_schema(file).names
        if any(k.startswith("steps/") for k in keys):
            return "rlds"
    raise DatasetFormatError(
        f"{path}: not a GEA dataset (manifest.json), a LeRobot v2 dataset (meta/info.json) or an RLDS export "
        "(.npz/.parquet with steps/... keys)"
    )


def open_source(path: str | Path, layout: str = "auto", name: str | None = None, **kwargs: Any) -> EpisodeSource:
    """The :class:`EpisodeSource` of ``path``; ``kwargs`` go to the reader (e.g. ``image_key``, ``spec``)."""
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    layout = detect_layout(path) if layout == "auto" else layout
    if layout == "gea":
        return NativeSource(path, name=name, **kwargs)
    if layout == "lerobot":
        return LeRobotSource(path, name=name, **kwargs)
    return RLDSSource(path, name=name, **kwargs)


class EpisodeDataset:
    """Episodes of one or more datasets, indexable without loading them (``dataset[i]`` decodes one)."""

    def __init__(self, paths: str | Path | EpisodeSource | Sequence[str | Path | EpisodeSource], layout: str = "auto",
                 **kwargs: Any):
        items = [paths] if isinstance(paths, str | Path | EpisodeSource) else list(paths)
        self.sources = [p if isinstance(p, EpisodeSource) else open_source(p, layout, **kwargs) for p in items]
        self._ends = []
        total = 0
        for source in self.sources:
            total += len(source)
            self._ends.append(total)

    def __len__(self) -> int:
        return self._ends[-1] if self._ends else 0

    def _locate(self, index: int) -> tuple[EpisodeSource, int]:
        if not 0 <= index < len(self):
            raise IndexError(f"episode {index} of {len(self)}")
        which = bisect.bisect_right(self._ends, index)
        return self.sources[which], index - (self._ends[which - 1] if which else 0)

    def __getitem__(self, index: int) -> Episode:
        source, local = self._locate(index)
        return source.read(local)

    def __iter__(self) -> Iterator[Episode]:
        for source in self.sources:
            yield from source

    @property
    def refs(self) -> list[EpisodeRef]:
        return [r for s in self.sources for r in s.refs]


def load_episodes(path: str | Path | Sequence[str | Path], layout: str = "auto", **kwargs: Any) -> list[Episode]:
    """Every episode of ``path`` (one dataset or several) decoded into memory."""
    return list(EpisodeDataset(path, layout, **kwargs))
