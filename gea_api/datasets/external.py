"""Readers for external datasets, mapped to the common :class:`~gea_api.datasets.episode.Episode`.

**RLDS / Open X-Embodiment exports** (:class:`RLDSSource`). RLDS stores episodes as TFRecords
(reading them needs TensorFlow, which this repo does not install); what is read here is the
common *exported* form: the RLDS ``steps`` of an episode flattened to ``/``-joined keys, in

* ``.npz`` files (``np.savez``): arrays ``steps/observation/image`` uint8 ``(N, H, W, 3)``,
  ``steps/action`` float ``(N, d)`` -- or a dict ``steps/action/<name>`` of ``(N,)``/``(N, k)``
  arrays, concatenated in ``action_keys`` order (default: sorted names) --,
  ``steps/language_instruction`` str/bytes ``(N,)`` (or ``steps/observation/natural_language_instruction``
  as in Fractal), optional ``steps/reward``, ``steps/is_first``, ``steps/is_last``, ``steps/is_terminal``;
* ``.parquet`` files with one row per step and the same names as columns, the image as encoded
  PNG/JPEG ``binary`` (or a ``{bytes, path}`` struct, as Hugging Face ``datasets`` writes it) and
  the action as ``list<float>``.

A file holds one episode or several back to back, split at ``is_first``. RLDS puts the final
observation in the last step (``is_last``), whose action is then meaningless: pass
``final_obs_in_last_step=True`` for such exports; by default (OpenX convention, where the last
step carries a real action) every step is an (observation, action) pair and no final
observation is stored. Rewards default to zeros and ``success`` to True (demonstrations).

**LeRobot v2.x** (:class:`LeRobotSource`)::

    meta/info.json        codebase_version "v2.x", fps, features, data_path, video_path, chunks_size, robot_type
    meta/episodes.jsonl   {"episode_index", "tasks", "length"} per line
    meta/tasks.jsonl      {"task_index", "task"} per line
    data/chunk-000/episode_000000.parquet   one row per frame: observation.state, action, episode_index,
                                            frame_index, timestamp, task_index, [next.reward], [next.done],
                                            and images (dtype "image": {bytes, path} struct of PNG bytes)
    videos/chunk-000/<image key>/episode_000000.mp4   for dtype "video" (decoded with imageio-ffmpeg)

One camera is read (``image_key``; default: the first image feature in sorted order). The
instruction is the task string of the episode's first frame. LeRobot has one frame per action:
no final observation. v3.0 (several episodes per file) is refused with a clear error.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gea_envs._deps import extra_imports

with extra_imports("The episode dataset format (Parquet)"):
    import pyarrow.parquet as pq

from gea_api.datasets.episode import Episode
from gea_api.datasets.native import DatasetFormatError, decode_image
from gea_api.datasets.sources import EpisodeRef, EpisodeSource, LRUCache, generic_spec, validate_span
from gea_envs.core import EmbodimentSpec

INSTRUCTION_KEYS = (
    "steps/language_instruction",
    "steps/observation/natural_language_instruction",
    "steps/observation/language_instruction",
)


def _text(value: Any) -> str:
    if isinstance(value, bytes | np.bytes_):
        return value.decode("utf-8")
    return str(value)


def _spec(name: str, action_dim: int, spec: EmbodimentSpec | dict[str, Any] | None) -> EmbodimentSpec:
    if isinstance(spec, EmbodimentSpec):
        return spec
    return generic_spec(name, name, action_dim, **(spec or {}))


class _StepFile:
    """One RLDS export file: its step columns, loaded lazily by key."""

    def __init__(self, path: Path):
        self.path = path
        self.kind = path.suffix
        if self.kind == ".npz":
            self._npz = np.load(path, allow_pickle=False)
            self.keys = list(self._npz.keys())
        else:
            self.keys = pq.read_schema(path).names
        self._cache: dict[str, Any] = {}

    def column(self, key: str) -> Any:
        if key not in self._cache:
            if self.kind == ".npz":
                self._cache[key] = self._npz[key]
            else:
                self._cache[key] = pq.read_table(self.path, columns=[key]).column(key).to_pylist()
        return self._cache[key]

    def images(self, key: str, start: int, stop: int) -> np.ndarray:
        if self.kind == ".npz":
            frames = np.asarray(self._npz[key][start:stop])
            if frames.dtype != np.uint8 or frames.ndim != 4:
                raise DatasetFormatError(
                    f"{self.path}: {key} must be uint8 (N, H, W, 3), got {frames.dtype} {frames.shape}")
            return frames
        values = pq.read_table(self.path, columns=[key]).column(key).slice(start, stop - start).to_pylist()
        return np.stack([decode_image(v["bytes"] if isinstance(v, dict) else v) for v in values])


class RLDSSource(EpisodeSource):
    """RLDS-style step exports (``.npz`` / ``.parquet``) under ``path`` (a file or a directory)."""

    def __init__(
        self,
        path: str | Path,
        name: str | None = None,
        image_key: str = "steps/observation/image",
        action_key: str = "steps/action",
        action_keys: Sequence[str] | None = None,
        instruction_key: str | None = None,
        final_obs_in_last_step: bool = False,
        spec: EmbodimentSpec | dict[str, Any] | None = None,
    ):
        self.root = Path(path)
        files = [self.root] if self.root.is_file() else sorted(
            p for p in self.root.rglob("*") if p.suffix in (".npz", ".parquet") and not p.name.startswith(".")
        )
        if not files:
            raise DatasetFormatError(f"{self.root}: no .npz or .parquet RLDS step files")
        self.name = name or (self.root.stem if self.root.is_file() else self.root.name)
        self.image_key, self.action_key = image_key, action_key
        self.action_keys = list(action_keys) if action_keys else None
        self.final_obs_in_last_step = final_obs_in_last_step
        self.files = [str(p) for p in files]
        self._open: LRUCache = LRUCache(8)
        self.refs = []
        action_dim = None
        for shard, path_ in enumerate(files):
            step_file = self._file(shard)
            if image_key not in step_file.keys:
                raise DatasetFormatError(f"{path_}: no {image_key!r} (keys: {sorted(step_file.keys)[:20]})")
            actions = self._actions(step_file)
            count = len(actions)
            instruction_col = self._instruction_key(step_file, instruction_key)
            instructions = step_file.column(instruction_col) if instruction_col else [""] * count
            starts = self._episode_starts(step_file, count)
            for begin, end in zip(starts, starts[1:] + [count], strict=True):
                length = end - begin - (1 if final_obs_in_last_step else 0)
                if length < 1:
                    raise DatasetFormatError(f"{path_}: episode at step {begin} has no action")
                self.refs.append(EpisodeRef(self.name, self.name, len(self.refs), length, _text(instructions[begin]),
                                            str(path_), begin, final_obs_in_last_step, shard))
            action_dim = action_dim or actions.shape[1]
        self.specs = {self.name: _spec(self.name, int(action_dim), spec)}

    def _file(self, shard: int) -> _StepFile:
        return self._open.get_or_make(shard, lambda: _StepFile(Path(self.files[shard])))

    @staticmethod
    def _instruction_key(step_file: _StepFile, key: str | None) -> str | None:
        if key is not None:
            if key not in step_file.keys:
                raise DatasetFormatError(f"{step_file.path}: no instruction key {key!r}")
            return key
        return next((k for k in INSTRUCTION_KEYS if k in step_file.keys), None)

    def _actions(self, step_file: _StepFile) -> np.ndarray:
        if self.action_key in step_file.keys:
            parts = [step_file.column(self.action_key)]
        else:
            prefix = self.action_key + "/"
            names = self.action_keys or sorted(k[len(prefix):] for k in step_file.keys if k.startswith(prefix))
            if not names:
                raise DatasetFormatError(f"{step_file.path}: no {self.action_key!r} nor {prefix}* keys")
            parts = [step_file.column(prefix + n) for n in names]
        arrays = []
        for part in parts:
            array = np.asarray(part, dtype=np.float32)
            arrays.append(array.reshape(len(array), -1))
        return np.concatenate(arrays, axis=1)

    @staticmethod
    def _episode_starts(step_file: _StepFile, count: int) -> list[int]:
        if "steps/is_first" not in step_file.keys:
            return [0]
        first = np.asarray(step_file.column("steps/is_first"), dtype=bool)
        starts = np.flatnonzero(first).tolist()
        if not starts or starts[0] != 0:
            raise DatasetFormatError(f"{step_file.path}: steps/is_first must be True at step 0")
        if "steps/is_last" in step_file.keys:
            last = np.flatnonzero(np.asarray(step_file.column("steps/is_last"), dtype=bool)).tolist()
            if last != [s - 1 for s in starts[1:]] + [count - 1]:
                raise DatasetFormatError(f"{step_file.path}: steps/is_last does not end the episodes is_first starts")
        return starts

    def read(self, index: int, start: int = 0, stop: int | None = None) -> Episode:
        ref = self.refs[index]
        start, stop, final = validate_span(ref.length, start, stop)
        step_file = self._file(ref.shard)
        first = ref.offset + start
        frames_stop = ref.offset + stop + (1 if final and ref.has_final_obs else 0)
        actions = self._actions(step_file)[ref.offset + start: ref.offset + stop]
        rewards = (np.asarray(step_file.column("steps/reward"), dtype=np.float32)[ref.offset + start: ref.offset + stop]
                   if "steps/reward" in step_file.keys else np.zeros(stop - start, np.float32))
        return Episode(
            frames=step_file.images(self.image_key, first, frames_stop), actions=np.ascontiguousarray(actions),
            rewards=rewards, instruction=ref.instruction, spec=self.specs[self.name], dataset=self.name,
            task=self.name, episode=ref.episode, source=ref.location, info={"span": (start, stop)},
        )

    def read_actions(self, index: int) -> np.ndarray:
        ref = self.refs[index]
        return self._actions(self._file(ref.shard))[ref.offset: ref.offset + ref.length]


def _jsonl(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


class LeRobotSource(EpisodeSource):
    """A LeRobot v2.x dataset directory (``meta/info.json``, per-episode Parquet, optional videos)."""

    def __init__(
        self,
        root: str | Path,
        name: str | None = None,
        image_key: str | None = None,
        spec: EmbodimentSpec | dict[str, Any] | None = None,
    ):
        self.root = Path(root)
        info_path = self.root / "meta" / "info.json"
        if not info_path.is_file():
            raise DatasetFormatError(f"{self.root}: no meta/info.json (not a LeRobot dataset)")
        self.meta = json.loads(info_path.read_text())
        version = str(self.meta.get("codebase_version", ""))
        if not version.startswith("v2"):
            raise DatasetFormatError(f"{info_path}: codebase_version {version!r}; this reader reads LeRobot v2.x")
        features = self.meta.get("features", {})
        images = sorted(k for k, f in features.items() if f.get("dtype") in ("image", "video"))
        if image_key is None:
            if not images:
                raise DatasetFormatError(f"{info_path}: no image or video feature")
            image_key = images[0]
        elif image_key not in images:
            raise DatasetFormatError(f"{info_path}: no image feature {image_key!r}; image features: {images}")
        if "action" not in features:
            raise DatasetFormatError(f"{info_path}: no 'action' feature")
        self.image_key = image_key
        self.video = features[image_key]["dtype"] == "video"
        self.name = name or self.meta.get("repo_id", "").split("/")[-1] or self.root.name
        self.tasks = {t["task_index"]: t["task"] for t in _jsonl(self.root / "meta" / "tasks.jsonl")}
        episodes = _jsonl(self.root / "meta" / "episodes.jsonl")
        if not episodes:
            raise DatasetFormatError(f"{self.root}: meta/episodes.jsonl lists no episodes")
        self.has_state = "observation.state" in features
        self.has_reward = "next.reward" in features
        action_dim = int(np.prod(features["action"]["shape"]))
        overrides = dict(spec) if isinstance(spec, dict) else {}
        overrides.setdefault("embodiment", self.meta.get("robot_type") or self.name)
        self.specs = {self.name: spec if isinstance(spec, EmbodimentSpec) else _spec(self.name, action_dim, overrides)}
        self._tables: LRUCache = LRUCache(8)
        self.files = []
        self.refs = []
        for shard, entry in enumerate(sorted(episodes, key=lambda e: e["episode_index"])):
            path = self._data_path(entry["episode_index"])
            if not path.is_file():
                raise DatasetFormatError(f"{self.root}: episode {entry['episode_index']} has no data file {path}")
            length = int(entry.get("length") or pq.read_metadata(path).num_rows)
            tasks = entry.get("tasks") or []
            self.files.append(str(path))
            self.refs.append(EpisodeRef(self.name, self.name, int(entry["episode_index"]), length,
                                        tasks[0] if tasks else "", str(path), 0, False, shard))

    def _chunk(self, episode_index: int) -> int:
        return episode_index // int(self.meta.get("chunks_size", 1000))

    def _data_path(self, episode_index: int) -> Path:
        template = self.meta.get("data_path", "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet")
        return self.root / template.format(episode_chunk=self._chunk(episode_index), episode_index=episode_index)

    def _video_path(self, episode_index: int) -> Path:
        template = self.meta.get(
            "video_path", "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4")
        return self.root / template.format(episode_chunk=self._chunk(episode_index), video_key=self.image_key,
                                           episode_index=episode_index)

    def _table(self, ref: EpisodeRef) -> Any:
        def load() -> Any:
            schema = pq.read_schema(ref.location).names
            columns = [c for c in ("action", "observation.state", "next.reward", "task_index", "frame_index",
                                   self.image_key) if c in schema]
            return pq.read_table(ref.location, columns=columns)

        return self._tables.get_or_make(ref.location, load)

    def _frames(self, ref: EpisodeRef, table: Any, start: int, stop: int) -> np.ndarray:
        if not self.video:
            values = table.column(self.image_key).slice(start, stop - start).to_pylist()
            frames = []
            for value in values:
                data = value.get("bytes") if isinstance(value, dict) else value
                if data is None:  # an image stored as a file next to the dataset
                    data = (self.root / value["path"]).read_bytes()
                frames.append(decode_image(data))
            return np.stack(frames)
        import imageio.v2 as imageio

        wanted = (table.column("frame_index").to_pylist() if "frame_index" in table.column_names
                  else list(range(ref.length)))[start:stop]
        frames: dict[int, np.ndarray] = {}
        with imageio.get_reader(self._video_path(ref.episode), "ffmpeg") as reader:
            for number, frame in enumerate(reader):
                if number in wanted:
                    frames[number] = np.asarray(frame, dtype=np.uint8)[..., :3]
                if number >= max(wanted):
                    break
        missing = [w for w in wanted if w not in frames]
        if missing:
            raise DatasetFormatError(f"{self._video_path(ref.episode)}: video ends before frames {missing[:5]}")
        return np.stack([frames[w] for w in wanted])

    def read(self, index: int, start: int = 0, stop: int | None = None) -> Episode:
        ref = self.refs[index]
        start, stop, _ = validate_span(ref.length, start, stop)
        table = self._table(ref)
        actions = np.asarray(table.column("action").slice(start, stop - start).to_pylist(), dtype=np.float32)
        actions = actions.reshape(stop - start, -1)
        rewards = (np.asarray(table.column("next.reward").slice(start, stop - start).to_pylist(), np.float32)
                   .reshape(-1) if self.has_reward else np.zeros(stop - start, np.float32))
        states = (np.asarray(table.column("observation.state").slice(start, stop - start).to_pylist(), np.float32)
                  if self.has_state else None)
        instruction = ref.instruction
        if "task_index" in table.column_names and table.num_rows:
            instruction = self.tasks.get(table.column("task_index")[0].as_py(), instruction)
        return Episode(
            frames=self._frames(ref, table, start, stop), actions=actions, rewards=rewards, instruction=instruction,
            spec=self.specs[self.name], dataset=self.name, task=self.name, episode=ref.episode, states=states,
            source=ref.location, info={"span": (start, stop), "fps": self.meta.get("fps")},
        )

    def read_actions(self, index: int) -> np.ndarray:
        ref = self.refs[index]
        values = pq.read_table(ref.location, columns=["action"]).column("action").to_pylist()
        return np.asarray(values, dtype=np.float32).reshape(ref.length, -1)
