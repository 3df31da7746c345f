"""The UI action language: text actions on a patch grid over a screen, parsed strictly.

Shared by the MiniWoB++ domain (``gea_envs.domains.miniwob``), the offline per-step accuracy
(``leaderboard.step_accuracy``) and the AndroidControl reader (``gea_api.datasets.androidcontrol``);
plain Python, so none of them needs a browser to parse or score an action:

    tap X Y              click the centre of patch (X, Y); X = column, Y = row, 0-based
    type "TEXT"          type TEXT into the focused element (\\" and \\\\ escape inside the quotes)
    press KEY            one key: enter, tab, backspace, ... (``DEFAULT_KEYS``)
    scroll up|down X Y   mouse wheel at patch (X, Y)
    wait                 do nothing for a moment (animations, delayed widgets)
    open "APP"           open an app (AndroidControl's open_app; offered where a grammar lists it)
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from gymnasium import spaces

from gea_envs.core import (
    EmbodimentSpec,
    InvalidActionError,
)

Verb = Literal["tap", "type", "press", "scroll", "wait", "open"]
ALL_VERBS: tuple[Verb, ...] = ("tap", "type", "press", "scroll", "wait", "open")
DEFAULT_GRID = 50  # the paper's 50x50 patches
MAX_TEXT_LENGTH = 256
# The key names of ``press KEY`` (MiniWoB maps each to a WebDriver key: miniwob.browser.MINIWOB_KEYS).
DEFAULT_KEYS: tuple[str, ...] = (
    "enter", "tab", "backspace", "delete", "escape", "space", "up", "down", "left", "right",
    "pageup", "pagedown", "home", "end", "ctrl+a", "ctrl+c", "ctrl+v", "ctrl+x",
)
_INT = re.compile(r"[0-9]+")
_QUOTED = re.compile(r'"((?:[^"\\]|\\.)*)"', re.DOTALL)


def quote_text(text: str) -> str:
    """``TEXT`` -> ``"TEXT"`` with ``\\`` and ``"`` escaped (the inverse of the parser)."""
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _unquote(body: str) -> str:
    return re.sub(r"\\(.)", r"\1", body)


@dataclass(frozen=True)
class UIAction:
    """One parsed UI action; ``str(action)`` is its canonical text (what experts emit)."""

    verb: Verb
    x: int | None = None  # patch column (tap, scroll)
    y: int | None = None  # patch row (tap, scroll)
    text: str | None = None  # type, open
    key: str | None = None  # press
    direction: str | None = None  # scroll

    def __str__(self) -> str:
        if self.verb == "tap":
            return f"tap {self.x} {self.y}"
        if self.verb == "scroll":
            return f"scroll {self.direction} {self.x} {self.y}"
        if self.verb in ("type", "open"):
            return f"{self.verb} {quote_text(self.text or '')}"
        if self.verb == "press":
            return f"press {self.key}"
        return "wait"


@dataclass(frozen=True)
class UIActionGrammar:
    """The strict parser of one UI action language: its grid, keys, scroll directions and verbs.

    ``parse`` accepts exactly the forms of the module docstring (verbs and keys in any case, any
    run of spaces between words; the text of ``type`` keeps its case) and raises
    :class:`InvalidActionError` naming what is wrong and the valid forms.
    """

    grid: tuple[int, int] = (DEFAULT_GRID, DEFAULT_GRID)  # (columns, rows)
    keys: tuple[str, ...] = DEFAULT_KEYS
    directions: tuple[str, ...] = ("up", "down")
    verbs: tuple[Verb, ...] = ("tap", "type", "press", "scroll", "wait")
    max_text_length: int = MAX_TEXT_LENGTH

    def __post_init__(self) -> None:
        if len(self.grid) != 2 or not all(isinstance(g, int) and g >= 1 for g in self.grid):
            raise ValueError(f"grid must be (columns, rows) of positive ints, got {self.grid!r}")

    @property
    def usage(self) -> str:
        forms = {"tap": "tap X Y", "type": 'type "TEXT"', "press": "press KEY",
                 "scroll": f"scroll {'|'.join(self.directions)} X Y", "wait": "wait", "open": 'open "APP"'}
        return ", ".join(forms[v] for v in self.verbs)

    def parse(self, action: Any) -> UIAction:
        if not isinstance(action, str):
            raise InvalidActionError(
                f"expected a text action (str), got {type(action).__name__} {action!r}; valid forms: {self.usage}")
        text = action.strip()
        verb, _, rest = text.partition(" ")
        verb, rest = verb.lower(), rest.strip()
        if verb not in self.verbs:
            raise self._error(action, f"unknown verb {verb!r}" if verb else "empty action")
        if verb in ("type", "open"):
            return UIAction(verb, text=self._quoted(action, verb, rest))
        words = rest.split()
        if verb == "tap":
            if len(words) != 2:
                raise self._error(action, "tap takes two patch coordinates: tap X Y")
            return UIAction("tap", *self._coords(action, words))
        if verb == "scroll":
            if len(words) != 3 or words[0].lower() not in self.directions:
                usage = f"scroll {'|'.join(self.directions)} X Y"
                raise self._error(action, f"scroll takes a direction and a patch: {usage}")
            x, y = self._coords(action, words[1:])
            return UIAction("scroll", x, y, direction=words[0].lower())
        if verb == "press":
            if len(words) != 1 or words[0].lower() not in self.keys:
                raise self._error(action, f"press takes one key of {list(self.keys)}")
            return UIAction("press", key=words[0].lower())
        if words:
            raise self._error(action, "wait takes no argument")
        return UIAction("wait")

    def _coords(self, action: str, words: Sequence[str]) -> tuple[int, int]:
        coords = []
        for name, word, size in zip(("X", "Y"), words, self.grid, strict=True):
            if not _INT.fullmatch(word) or int(word) >= size:
                raise self._error(action, f"{name} must be an integer in 0..{size - 1}, got {word!r}")
            coords.append(int(word))
        return coords[0], coords[1]

    def _quoted(self, action: str, verb: str, rest: str) -> str:
        match = _QUOTED.fullmatch(rest)
        what = "app name" if verb == "open" else "text"
        if match is None:
            raise self._error(action, f'{verb} takes quoted {what}: {verb} "{what.upper().replace(" NAME", "")}"')
        body = _unquote(match[1])
        if not body:
            raise self._error(action, f"{verb} takes non-empty {what}")
        if len(body) > self.max_text_length:
            raise self._error(action, f"{what} longer than {self.max_text_length} characters")
        return body

    def _error(self, action: str, why: str) -> InvalidActionError:
        return InvalidActionError(f"invalid action {action!r}: {why}; valid forms: {self.usage}")

    def closed_vocabulary(self) -> tuple[str, ...]:
        """Every action without free text: each tap, the keys, scrolls at the centre patch, wait.

        This is the spec's ``text_actions`` (what the random agent samples and a constrained
        decoder can enumerate); ``type "TEXT"`` / ``open "APP"`` are open-ended and only parsed.
        """
        columns, rows = self.grid
        actions = [f"tap {x} {y}" for y in range(rows) for x in range(columns)]
        if "scroll" in self.verbs:
            actions += [f"scroll {d} {columns // 2} {rows // 2}" for d in self.directions]
        if "press" in self.verbs:
            actions += [f"press {k}" for k in self.keys]
        if "wait" in self.verbs:
            actions.append("wait")
        return tuple(actions)

    # -- geometry: patch <-> pixel on a screen of ``width`` x ``height`` pixels --------------------
    def patch_centre(self, x: int, y: int, width: float, height: float) -> tuple[float, float]:
        return (x + 0.5) * width / self.grid[0], (y + 0.5) * height / self.grid[1]

    def patch_of(self, px: float, py: float, width: float, height: float) -> tuple[int, int]:
        column = min(self.grid[0] - 1, max(0, int(px * self.grid[0] / width)))
        row = min(self.grid[1] - 1, max(0, int(py * self.grid[1] / height)))
        return column, row


class UIActionSpace(spaces.Space[str]):
    """Gymnasium space of a :class:`UIActionGrammar`: ``contains`` parses, ``sample`` draws from
    the closed vocabulary (taps, keys, scrolls, wait), ``actions`` lists that vocabulary."""

    def __init__(self, grammar: UIActionGrammar, seed: int | np.random.Generator | None = None):
        self.grammar = grammar
        self.actions = grammar.closed_vocabulary()
        super().__init__(shape=None, dtype=None, seed=seed)

    @property
    def is_np_flattenable(self) -> bool:
        return False

    def sample(self, mask: Any = None, probability: Any = None) -> str:
        if mask is not None or probability is not None:
            raise NotImplementedError("UIActionSpace.sample takes no mask or probability")
        return self.actions[int(self.np_random.integers(len(self.actions)))]

    def contains(self, x: Any) -> bool:
        try:
            self.grammar.parse(x)
        except InvalidActionError:
            return False
        return True

    def parse(self, action: Any) -> UIAction:
        return self.grammar.parse(action)

    def __repr__(self) -> str:
        return f"UIActionSpace(grid={self.grammar.grid}, verbs={list(self.grammar.verbs)})"

    def __eq__(self, other: Any) -> bool:
        return isinstance(other, UIActionSpace) and other.grammar == self.grammar

    def to_jsonable(self, sample_n: Sequence[str]) -> list[str]:
        return list(sample_n)

    def from_jsonable(self, sample_n: list[str]) -> list[str]:
        return list(sample_n)


def as_grid(grid: int | Sequence[int]) -> tuple[int, int]:
    """``50`` -> ``(50, 50)``; ``(columns, rows)`` stays."""
    value = (grid, grid) if isinstance(grid, (int, np.integer)) else tuple(grid)
    if len(value) != 2 or not all(isinstance(g, (int, np.integer)) and g >= 1 for g in value):
        raise ValueError(f"grid must be a positive int or (columns, rows), got {grid!r}")
    return int(value[0]), int(value[1])



def grammar_from_spec(spec: EmbodimentSpec) -> UIActionGrammar:
    """The action grammar a UI spec was made with, read back from its closed vocabulary (grid,
    keys, scroll directions) and its actions description (``open "APP"`` where offered)."""
    columns = rows = 0
    keys: list[str] = []
    directions: list[str] = []
    found = {"type"}
    for action in spec.text_actions:
        words = action.split()
        if words[0] == "tap":
            columns, rows = max(columns, int(words[1]) + 1), max(rows, int(words[2]) + 1)
        elif words[0] == "press":
            keys.append(words[1])
        elif words[0] == "scroll" and words[1] not in directions:
            directions.append(words[1])
        found.add(words[0])
    if not columns:
        raise ValueError(f"{spec.benchmark}/{spec.task}: not a UI-action spec (no 'tap X Y' in text_actions)")
    if 'open "APP"' in spec.actions_description:
        found.add("open")
    verbs: tuple[Verb, ...] = tuple(v for v in ALL_VERBS if v in found)
    return UIActionGrammar(grid=(columns, rows), keys=tuple(keys), directions=tuple(directions), verbs=verbs)



def open_text_verbs(spec: EmbodimentSpec) -> tuple[str, ...]:
    """The verbs of a spec whose actions take quoted free text (``type``, ``open``): what a constrained
    decoder must let through beyond ``spec.text_actions``; () for a spec that is not a UI-action spec."""
    if spec.action_type != "text" or not any(a.startswith("tap ") for a in spec.text_actions):
        return ()
    return tuple(verb for verb in grammar_from_spec(spec).verbs if verb in ("type", "open"))
