"""AndroidControl (Li et al. 2024) episodes in the common schema, with actions in the UI language.

The published dataset is GZIP-compressed TFRecord files of ``tf.train.Example`` records, one per
episode (google-research/android_control README), with features

* ``episode_id`` (int64), ``goal`` (bytes): the high-level instruction;
* ``screenshots`` (bytes list, PNG), ``screenshot_widths`` / ``screenshot_heights`` (int64 lists);
* ``accessibility_trees`` (bytes list), ``step_instructions`` (bytes list, one per action);
* ``actions`` (bytes list of JSON dicts, ``len(screenshots) - 1`` of them), ``action_type`` one of
  ``click``, ``long_press``, ``scroll``, ``open_app``, ``type``, ``input_text``,
  ``navigate_home``, ``navigate_back``, ``wait``;

and a ``splits.json`` (``{"train": [...], "validation": [...], "test": [...]}`` episode ids).
Records are read without TensorFlow (TFRecord framing and the ``Example`` protobuf are decoded
here), and :func:`write_tfrecord` / :func:`encode_example` write the same layout (tests).

Actions map onto the UI language of ``gea_envs.ui_actions`` on the paper's 50x50 grid:
``click`` / ``long_press`` -> ``tap X Y`` (patch of the pixel), ``type`` / ``input_text`` ->
``type "TEXT"`` (the click that ``type`` includes is not scored), ``scroll`` -> ``scroll DIR``
at the centre patch (no position recorded), ``navigate_back`` / ``navigate_home`` -> ``press
back`` / ``press home``, ``open_app`` -> ``open "APP"``, ``wait`` -> ``wait``. Frames are
resized to a square ``image_size`` as the paper does before its visual encoder.
"""

from __future__ import annotations

import gzip
import io
import json
import struct
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gea_api.datasets.episode import Episode
from gea_api.datasets.native import DatasetFormatError, decode_image
from gea_api.datasets.sources import EpisodeRef, EpisodeSource, LRUCache, validate_span
from gea_envs.core import EmbodimentSpec, resize_rgb
from gea_envs.ui_actions import DEFAULT_GRID, UIActionGrammar, as_grid, quote_text

DATASET = "androidcontrol"
SPLITS_FILE = "splits.json"
ANDROID_KEYS = ("back", "home", "enter")
ANDROID_VERBS = ("tap", "type", "press", "scroll", "wait", "open")
DIRECTIONS = ("up", "down", "left", "right")


def android_grammar(grid: int | Sequence[int] = DEFAULT_GRID) -> UIActionGrammar:
    return UIActionGrammar(grid=as_grid(grid), keys=ANDROID_KEYS, directions=DIRECTIONS, verbs=ANDROID_VERBS)


def androidcontrol_spec(grammar: UIActionGrammar, task: str = DATASET) -> EmbodimentSpec:
    columns, rows = grammar.grid
    return EmbodimentSpec(
        benchmark=DATASET, task=task, domain="ui control", embodiment="Android phone user", action_type="text",
        control="discrete", text_actions=grammar.closed_vocabulary(),
        agent_description="a user operating apps on an Android phone",
        actions_description=(f"{grammar.usage}; X Y are the column and row of a {columns}x{rows} patch grid over "
                             f"the screen, from 0 0 at the top left; KEY is one of {', '.join(grammar.keys)}"),
        simulator="AndroidControl recordings (no simulator)", camera="phone screenshot",
    )


def action_text(action: dict[str, Any], width: float, height: float, grammar: UIActionGrammar) -> str:
    """One AndroidControl action dict as a UI-language action on ``grammar``'s grid."""
    kind = action.get("action_type")
    if kind in ("click", "long_press"):
        x, y = grammar.patch_of(float(action["x"]), float(action["y"]), width, height)
        return f"tap {x} {y}"
    if kind in ("type", "input_text"):
        return f"type {quote_text(str(action['text']))}"
    if kind == "scroll":
        columns, rows = grammar.grid
        return f"scroll {action['direction']} {columns // 2} {rows // 2}"
    if kind == "open_app":
        return f"open {quote_text(str(action['app_name']))}"
    if kind in ("navigate_back", "navigate_home"):
        return f"press {kind.removeprefix('navigate_')}"
    if kind == "wait":
        return "wait"
    raise DatasetFormatError(f"unknown AndroidControl action_type {kind!r} in {action}")


# -- TFRecord and tf.train.Example, without TensorFlow --------------------------------------------
def _crc32c_table() -> list[int]:
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    return table


_CRC_TABLE = _crc32c_table()


def _masked_crc(data: bytes) -> int:
    crc = 0xFFFFFFFF
    for byte in data:
        crc = _CRC_TABLE[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    crc ^= 0xFFFFFFFF
    return (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def _open(path: Path) -> io.BufferedIOBase:
    with open(path, "rb") as handle:
        compressed = handle.read(2) == b"\x1f\x8b"
    return gzip.open(path, "rb") if compressed else open(path, "rb")  # type: ignore[return-value]


def read_tfrecords(path: str | Path) -> Iterator[bytes]:
    """The records of a TFRecord file (GZIP or uncompressed); CRCs are not checked."""
    with _open(Path(path)) as handle:
        while header := handle.read(12):
            if len(header) < 12:
                raise DatasetFormatError(f"{path}: truncated TFRecord header")
            (length,) = struct.unpack("<Q", header[:8])
            data = handle.read(length)
            if len(data) < length or len(handle.read(4)) < 4:
                raise DatasetFormatError(f"{path}: truncated TFRecord")
            yield data


def write_tfrecord(path: str | Path, records: Sequence[bytes], compress: bool = True) -> None:
    """Write ``records`` as a TFRecord file (GZIP like AndroidControl's, unless ``compress=False``)."""
    chunks = []
    for data in records:
        length = struct.pack("<Q", len(data))
        chunks += [length, struct.pack("<I", _masked_crc(length)), data, struct.pack("<I", _masked_crc(data))]
    payload = b"".join(chunks)
    Path(path).write_bytes(gzip.compress(payload) if compress else payload)


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        byte = data[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, pos
        shift += 7


def _fields(data: bytes) -> Iterator[tuple[int, int, Any]]:
    """(field number, wire type, value) of a protobuf message; length-delimited values as bytes."""
    pos = 0
    while pos < len(data):
        key, pos = _varint(data, pos)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, pos = _varint(data, pos)
        elif wire == 1:
            value, pos = data[pos:pos + 8], pos + 8
        elif wire == 2:
            size, pos = _varint(data, pos)
            value, pos = data[pos:pos + size], pos + size
        elif wire == 5:
            value, pos = data[pos:pos + 4], pos + 4
        else:
            raise DatasetFormatError(f"unsupported protobuf wire type {wire}")
        yield number, wire, value


def _feature_values(feature: bytes) -> list[Any]:
    for kind, _, payload in _fields(feature):  # the oneof: 1 bytes_list, 2 float_list, 3 int64_list
        values: list[Any] = []
        for _, wire, value in _fields(payload):
            if kind == 1:
                values.append(value)
            elif kind == 2:
                values.extend(struct.unpack(f"<{len(value) // 4}f", value) if wire == 2 else struct.unpack("<f", value))
            elif wire == 2:  # packed int64
                pos = 0
                while pos < len(value):
                    number, pos = _varint(value, pos)
                    values.append(number - (1 << 64) if number >= 1 << 63 else number)
            else:
                values.append(value - (1 << 64) if value >= 1 << 63 else value)
        return values
    return []


def parse_example(record: bytes) -> dict[str, list[Any]]:
    """A serialized ``tf.train.Example`` as ``{feature name: values}``."""
    features: dict[str, list[Any]] = {}
    for number, _, message in _fields(record):
        if number != 1:
            continue
        for entry_number, _, entry in _fields(message):
            if entry_number != 1:
                continue
            name, value = "", b""
            for n, _, v in _fields(entry):
                name, value = (v.decode(), value) if n == 1 else (name, v)
            features[name] = _feature_values(value)
    return features


def _encode_varint(value: int) -> bytes:
    value &= (1 << 64) - 1
    out = bytearray()
    while True:
        out.append((value & 0x7F) | (0x80 if value > 0x7F else 0))
        value >>= 7
        if not value:
            return bytes(out)


def _delimited(number: int, payload: bytes) -> bytes:
    return _encode_varint(number << 3 | 2) + _encode_varint(len(payload)) + payload


def encode_example(features: dict[str, Sequence[Any]]) -> bytes:
    """A ``tf.train.Example`` of bytes/str lists, int lists and float lists (by the first value)."""
    entries = b""
    for name, values in features.items():
        if values and isinstance(values[0], (bytes, str)):
            inner = _delimited(1, b"".join(_delimited(1, v.encode() if isinstance(v, str) else v) for v in values))
        elif values and isinstance(values[0], float):
            inner = _delimited(2, _delimited(1, struct.pack(f"<{len(values)}f", *values)))
        else:
            inner = _delimited(3, _delimited(1, b"".join(_encode_varint(int(v)) for v in values)))
        entries += _delimited(1, _delimited(1, name.encode()) + _delimited(2, inner))
    return _delimited(1, entries)


# -- the episode source ---------------------------------------------------------------------------
def _record_files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    return sorted(p for p in path.iterdir() if p.is_file() and p.name != SPLITS_FILE
                  and (p.name.startswith("android_control") or ".tfrecord" in p.name))


def is_androidcontrol(path: str | Path) -> bool:
    """Whether ``path`` looks like an AndroidControl export (its TFRecord files or splits.json)."""
    path = Path(path)
    if path.is_dir():
        return (path / SPLITS_FILE).is_file() or any(p.name.startswith("android_control") for p in path.iterdir())
    return path.name.startswith("android_control") or ".tfrecord" in path.name


class AndroidControlSource(EpisodeSource):
    """AndroidControl episodes (a TFRecord file or a directory of them) as :class:`Episode` s.

    Args:
        path: a TFRecord file or a directory with ``android_control*`` files and ``splits.json``.
        split: keep only the episode ids of this split of ``splits.json`` (None: every episode).
        image_size: frames resized to this square size (None: native size, which must not vary
            within an episode).
        grid: the patch grid of tap actions (the paper's 50x50).
    """

    def __init__(self, path: str | Path, split: str | None = None, image_size: int | None = 256,
                 grid: int | Sequence[int] = DEFAULT_GRID, name: str | None = None):
        self.path = Path(path)
        self.name = name or DATASET
        self.image_size = image_size
        self.grammar = android_grammar(grid)
        self.specs = {DATASET: androidcontrol_spec(self.grammar)}
        self.files = _record_files(self.path)
        if not self.files:
            raise DatasetFormatError(f"{self.path}: no AndroidControl TFRecord files")
        keep = self._split_ids(split)
        self.refs = []
        for shard, file in enumerate(self.files):
            for offset, record in enumerate(read_tfrecords(file)):
                example = parse_example(record)
                episode_id = int(example["episode_id"][0])
                if keep is not None and episode_id not in keep:
                    continue
                self.refs.append(EpisodeRef(
                    dataset=self.name, task=DATASET, episode=episode_id, length=len(example["actions"]),
                    instruction=example["goal"][0].decode(), location=str(file), offset=offset,
                    has_final_obs=len(example["screenshots"]) == len(example["actions"]) + 1, shard=shard,
                ))
        self._records: LRUCache = LRUCache(2)

    def _split_ids(self, split: str | None) -> set[int] | None:
        if split is None:
            return None
        splits_path = (self.path if self.path.is_dir() else self.path.parent) / SPLITS_FILE
        if not splits_path.is_file():
            raise DatasetFormatError(f"{splits_path}: needed for split={split!r}")
        splits = json.loads(splits_path.read_text())
        if split not in splits:
            raise DatasetFormatError(f"{splits_path}: no split {split!r}; splits: {sorted(splits)}")
        return {int(i) for i in splits[split]}

    def _example(self, ref: EpisodeRef) -> dict[str, list[Any]]:
        records = self._records.get_or_make(ref.location, lambda: list(read_tfrecords(ref.location)))
        return parse_example(records[ref.offset])

    def read(self, index: int, start: int = 0, stop: int | None = None) -> Episode:
        ref = self.refs[index]
        start, stop, final = validate_span(ref.length, start, stop)
        example = self._example(ref)
        widths, heights = example["screenshot_widths"], example["screenshot_heights"]
        actions = [action_text(json.loads(a), widths[t], heights[t], self.grammar)
                   for t, a in enumerate(example["actions"])][start:stop]
        last = stop + 1 if final and ref.has_final_obs else stop
        frames = [decode_image(png) for png in example["screenshots"][start:last]]
        if self.image_size is not None:
            frames = [resize_rgb(f, (self.image_size, self.image_size)) for f in frames]
        steps = [s.decode() for s in example.get("step_instructions", [])][start:stop]
        return Episode(
            frames=np.stack(frames), actions=actions, rewards=np.zeros(len(actions), np.float32),
            instruction=ref.instruction, spec=self.specs[DATASET], dataset=self.name, task=DATASET,
            episode=ref.episode, success=True, source=ref.location,
            info={"span": (start, stop), "step_instructions": steps,
                  "raw_actions": [json.loads(a) for a in example["actions"]][start:stop]},
        )
