"""GEA's own episode format: Parquet shards with one row per step, RLDS-style.

Layout of a dataset directory (one benchmark, one split)::

    manifest.json                                   what was asked for and what is there
    data/<task>/attempts-<start>-<stop>.parquet     the successful episodes of attempts [start, stop)

A shard holds whole episodes of one task: the expert episodes numbered ``start .. stop-1``
(the *attempts*) that succeeded, each as ``T + 1`` rows ``step = 0 .. T``. Row ``t < T`` holds
observation ``o_t`` (PNG), the action taken there and the reward that followed; row ``T``
(``is_last``) holds the final observation and no action/reward (null), as in RLDS. The file
footer (Parquet key-value metadata) carries the spec, an index of the episodes (row offsets,
lengths, seeds) and every attempt of the chunk, failed ones included, so a reader builds its
index from footers alone. Shards are written to a temporary name and renamed: a shard that
exists is complete. See ``docs/datasets.md``.
"""

from __future__ import annotations

import io
import json
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from gea_envs._deps import extra_imports

with extra_imports("The episode dataset format (Parquet)"):
    import pyarrow as pa
    import pyarrow.parquet as pq

from gea_api.datasets.episode import Episode
from gea_api.datasets.sources import EpisodeRef, EpisodeSource, LRUCache, validate_span
from gea_envs.core import EmbodimentSpec

FORMAT = "gea-episodes/1"
MANIFEST = "manifest.json"
DATA_DIR = "data"
ROW_GROUP_SIZE = 64  # steps per Parquet row group: a 3-step span reads at most 2 groups
SHARD_RE = re.compile(r"^attempts-(\d{6,})-(\d{6,})\.parquet$")

SCHEMA = pa.schema(
    [
        ("task", pa.string()),
        ("episode", pa.int32()),  # the attempt number within the task
        ("step", pa.int32()),
        ("instruction", pa.string()),
        ("frame", pa.binary()),  # PNG of observation o_step
        ("action", pa.list_(pa.float32())),  # continuous action a_step; null for text and on the last row
        ("action_text", pa.string()),  # text action a_step; null for continuous and on the last row
        ("reward", pa.float32()),  # reward after a_step; null on the last row
        ("is_first", pa.bool_()),
        ("is_last", pa.bool_()),  # the final observation o_T: no action, no reward
        ("is_terminal", pa.bool_()),  # the episode ended in success at this observation
    ]
)


class DatasetFormatError(ValueError):
    """A dataset directory or file is not in the layout its reader expects; the message says why."""


def encode_png(frame: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(frame).save(buffer, format="PNG")
    return buffer.getvalue()


def decode_image(data: bytes) -> np.ndarray:
    """PNG/JPEG bytes -> uint8 (H, W, 3)."""
    image = Image.open(io.BytesIO(data))
    if image.mode != "RGB":
        image = image.convert("RGB")
    return np.asarray(image, dtype=np.uint8)


@dataclass
class RecordedEpisode:
    """An episode as the recorder collects it, before it is written."""

    episode: int  # attempt number
    seed: int
    sim_seed: int | None
    instruction: str
    frames: list[np.ndarray]  # T + 1 observations
    actions: list[Any]  # T actions (str or float vector)
    rewards: list[float]
    success: bool
    error: str | None = None
    perturbed_steps: list[int] = field(default_factory=list)  # steps whose executed action was not the recorded one


def shard_name(start: int, stop: int) -> str:
    return f"attempts-{start:06d}-{stop:06d}.parquet"


def write_shard(
    path: Path,
    spec: EmbodimentSpec | None,
    attempts: Sequence[RecordedEpisode],
    start: int,
    stop: int,
    row_group_size: int = ROW_GROUP_SIZE,
    task: str | None = None,
) -> dict[str, Any]:
    """Write the successful episodes of ``attempts`` (attempt numbers ``[start, stop)``) to ``path``
    atomically; return the footer index. Failed attempts are listed in the footer only. A shard of
    failed attempts only may have no spec (``spec=None``, ``task`` given)."""
    if spec is None and (task is None or any(ep.success for ep in attempts)):
        raise ValueError("a shard with successful episodes needs the spec; one without needs the task name")
    columns: dict[str, list[Any]] = {name: [] for name in SCHEMA.names}
    index = []
    text = spec is not None and spec.action_type == "text"
    task = spec.task if spec is not None else task
    for ep in attempts:
        if not ep.success or spec is None:
            continue
        length = len(ep.actions)
        if len(ep.frames) != length + 1 or len(ep.rewards) != length:
            raise ValueError(
                f"attempt {ep.episode}: {len(ep.frames)} frames, {length} actions, {len(ep.rewards)} rewards")
        index.append(
            dict(episode=ep.episode, seed=ep.seed, sim_seed=ep.sim_seed, length=length, row_offset=len(columns["step"]),
                 instruction=ep.instruction, success=True, episode_return=float(np.sum(ep.rewards, dtype=np.float64)))
        )
        if ep.perturbed_steps:  # gea-collect --random-action-prob: the env executed another action there
            index[-1]["perturbed_steps"] = list(ep.perturbed_steps)
        for step in range(length + 1):
            last = step == length
            columns["task"].append(spec.task)
            columns["episode"].append(ep.episode)
            columns["step"].append(step)
            columns["instruction"].append(ep.instruction)
            columns["frame"].append(encode_png(ep.frames[step]))
            action = None if last else ep.actions[step]
            columns["action"].append(None if (last or text) else np.asarray(action, dtype=np.float32).tolist())
            columns["action_text"].append(action if (text and not last) else None)
            columns["reward"].append(None if last else float(ep.rewards[step]))
            columns["is_first"].append(step == 0)
            columns["is_last"].append(last)
            columns["is_terminal"].append(last and ep.success)
    attempts_meta = [
        dict(episode=ep.episode, seed=ep.seed, sim_seed=ep.sim_seed, success=ep.success, length=len(ep.actions),
             error=ep.error)
        for ep in attempts
    ]
    if sorted(a["episode"] for a in attempts_meta) != list(range(start, stop)):
        raise ValueError(f"a shard of attempts [{start}, {stop}) got attempts {[a['episode'] for a in attempts_meta]}")
    footer = {"format": FORMAT, "task": task, "start": start, "stop": stop,
              "spec": None if spec is None else spec.to_dict(),
              "episodes": index, "attempts": attempts_meta}
    table = pa.table(columns, schema=SCHEMA).replace_schema_metadata({"gea": json.dumps(footer, sort_keys=True)})
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp, row_group_size=row_group_size, compression={n: "none" if n == "frame" else "zstd"
                                                                           for n in SCHEMA.names})
    with open(tmp, "rb") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    return footer


def read_footer(path: Path) -> dict[str, Any]:
    metadata = pq.read_metadata(path).metadata or {}
    if b"gea" not in metadata:
        raise DatasetFormatError(f"{path}: not a GEA episode shard (no 'gea' footer metadata)")
    footer = json.loads(metadata[b"gea"])
    if footer.get("format") != FORMAT:
        raise DatasetFormatError(f"{path}: shard format {footer.get('format')!r}, this reader reads {FORMAT!r}")
    return footer


def list_shards(root: Path) -> dict[str, list[tuple[int, int, Path]]]:
    """Complete shards per task, sorted by first attempt (temporary files of killed writers are ignored)."""
    shards: dict[str, list[tuple[int, int, Path]]] = {}
    data = root / DATA_DIR
    if not data.is_dir():
        return shards
    for task_dir in sorted(p for p in data.iterdir() if p.is_dir()):
        for path in task_dir.iterdir():
            match = SHARD_RE.match(path.name)
            if match:
                shards.setdefault(task_dir.name, []).append((int(match[1]), int(match[2]), path))
    for entries in shards.values():
        entries.sort()
    return shards


@dataclass
class TaskProgress:
    """What the complete shards of one task hold, in attempt order."""

    covered: int  # attempts [0, covered) are all in complete shards
    successes: list[dict[str, Any]]  # footer episode entries (with "file"), attempts < covered, in order
    failed: int  # failed attempts < covered
    spec: dict[str, Any] | None
    extra_chunks: list[tuple[int, int]]  # complete shards beyond the contiguous prefix (after a kill)
    footers: dict[int, dict[str, Any]]  # start -> footer


def task_progress(entries: list[tuple[int, int, Path]]) -> TaskProgress:
    covered, successes, failed, spec = 0, [], 0, None
    footers: dict[int, dict[str, Any]] = {}
    extra = []
    for start, stop, path in entries:
        footer = read_footer(path)
        footers[start] = footer
        spec = spec or footer["spec"]
        if start == covered:
            covered = stop
            successes.extend({**e, "file": str(path)} for e in footer["episodes"])
            failed += sum(not a["success"] for a in footer["attempts"])
        elif start > covered:
            extra.append((start, stop))
    # Chunks beyond a gap join the prefix once the gap is filled; a later call sees them.
    return TaskProgress(covered, successes, failed, spec, extra, footers)


def read_manifest(root: Path) -> dict[str, Any] | None:
    path = root / MANIFEST
    if not path.is_file():
        return None
    manifest = json.loads(path.read_text())
    if manifest.get("format") != FORMAT:
        raise DatasetFormatError(f"{path}: format {manifest.get('format')!r}, expected {FORMAT!r}")
    return manifest


def is_native(root: Path) -> bool:
    return (root / MANIFEST).is_file() or (root / DATA_DIR).is_dir() and bool(list_shards(root))


class NativeSource(EpisodeSource):
    """A GEA dataset directory: per task, the first ``target`` successful attempts (manifest) of
    the contiguous run of complete shards, in attempt order."""

    def __init__(self, root: str | Path, name: str | None = None, tasks: Sequence[str] | None = None):
        self.root = Path(root)
        manifest = read_manifest(self.root)
        shards = list_shards(self.root)
        if manifest is None and not shards:
            raise DatasetFormatError(f"{self.root}: no {MANIFEST} and no shards under {DATA_DIR}/")
        self.manifest = manifest or {}
        self.name = name or self.manifest.get("benchmark") or self.root.name
        targets = {t: info.get("target") for t, info in self.manifest.get("tasks", {}).items()}
        self.refs = []
        self.specs = {}
        self.files: list[str] = []
        for task, entries in shards.items():
            if tasks is not None and task not in tasks:
                continue
            progress = task_progress(entries)
            if progress.spec is None:
                continue
            self.specs[task] = EmbodimentSpec.from_dict(progress.spec)
            chosen = progress.successes[: targets[task]] if targets.get(task) else progress.successes
            for entry in chosen:
                if entry["file"] not in self.files:
                    self.files.append(entry["file"])
                self.refs.append(EpisodeRef(
                    dataset=self.name, task=task, episode=entry["episode"], length=entry["length"],
                    instruction=entry["instruction"], location=entry["file"], offset=entry["row_offset"],
                    has_final_obs=True, shard=self.files.index(entry["file"]),
                ))
        self._footers: LRUCache = LRUCache(256)
        self._files: LRUCache = LRUCache(64)
        self._groups: LRUCache = LRUCache(32)

    def _entry(self, ref: EpisodeRef) -> dict[str, Any]:
        footer = self._footers.get_or_make(ref.location, lambda: read_footer(Path(ref.location)))
        return next(e for e in footer["episodes"] if e["episode"] == ref.episode)

    def _rows(self, location: str, first: int, stop: int, columns: list[str]) -> pa.Table:
        """Rows ``[first, stop)`` of a shard, reading only the row groups that hold them."""
        file = self._files.get_or_make(location, lambda: pq.ParquetFile(location))
        bounds = np.cumsum([0] + [file.metadata.row_group(g).num_rows for g in range(file.num_row_groups)])
        groups = [g for g in range(file.num_row_groups) if bounds[g] < stop and bounds[g + 1] > first]
        tables = [
            self._groups.get_or_make((location, g, tuple(columns)), lambda g=g: file.read_row_group(g, columns=columns))
            for g in groups
        ]
        table = pa.concat_tables(tables) if len(tables) > 1 else tables[0]
        return table.slice(first - int(bounds[groups[0]]), stop - first)

    def read(self, index: int, start: int = 0, stop: int | None = None) -> Episode:
        ref = self.refs[index]
        start, stop, final = validate_span(ref.length, start, stop)
        spec = self.specs[ref.task]
        text = spec.action_type == "text"
        rows = self._rows(ref.location, ref.offset + start, ref.offset + stop + (1 if final else 0),
                          ["frame", "action_text" if text else "action", "reward"])
        frames = [decode_image(b) for b in rows.column("frame").to_pylist()]
        n = stop - start
        if text:
            actions: list[str] | np.ndarray = rows.column("action_text").to_pylist()[:n]
        else:
            actions = np.asarray(rows.column("action").to_pylist()[:n], dtype=np.float32).reshape(n, spec.action_dim)
        rewards = np.asarray(rows.column("reward").to_pylist()[:n], dtype=np.float32)
        entry = self._entry(ref)
        height, width = (frames[0].shape[:2]) if frames else (0, 0)
        return Episode(
            frames=np.stack(frames) if frames else np.zeros((0, height, width, 3), np.uint8),
            actions=actions, rewards=rewards, instruction=ref.instruction, spec=spec, dataset=self.name,
            task=ref.task, episode=ref.episode, success=bool(entry["success"]), seed=entry["seed"],
            sim_seed=entry["sim_seed"], source=ref.location,
            info={"span": (start, stop), "episode_return": entry["episode_return"]},
        )

    def read_actions(self, index: int) -> list[str] | np.ndarray:
        ref = self.refs[index]
        spec = self.specs[ref.task]
        column = "action_text" if spec.action_type == "text" else "action"
        values = self._rows(ref.location, ref.offset, ref.offset + ref.length, [column]).column(column).to_pylist()
        if spec.action_type == "text":
            return values
        return np.asarray(values, dtype=np.float32).reshape(ref.length, spec.action_dim)
