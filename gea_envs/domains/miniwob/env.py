"""The MiniWoB++ env: one task on the common interface, its spec and its instruction."""

from __future__ import annotations

import time
import unicodedata
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Unpack

import numpy as np

from gea_envs.core import (
    INSTRUCTION_MAX_LENGTH,
    EmbodimentSpec,
    EnvOptions,
    GEAEnv,
    SimStep,
    resize_rgb,
)
from gea_envs.domains.miniwob.browser import MINIWOB_KEYS, WAIT_SECONDS, Browser, Element, parse_dom
from gea_envs.ui_actions import (
    DEFAULT_GRID,
    UIAction,
    UIActionGrammar,
    UIActionSpace,
    as_grid,
)

if TYPE_CHECKING:
    from gea_envs.domains.miniwob.expert import DOMExpert

def miniwob_spec(task: str, grammar: UIActionGrammar, benchmark: str = "miniwob") -> EmbodimentSpec:
    columns, rows = grammar.grid
    return EmbodimentSpec(
        benchmark=benchmark,
        task=task,
        domain="ui control",
        embodiment="web browser user",
        action_type="text",
        control="discrete",
        text_actions=grammar.closed_vocabulary(),
        agent_description="a user operating a web page with mouse and keyboard",
        actions_description=(
            f"{grammar.usage}; X Y are the column and row of a {columns}x{rows} patch grid over the screenshot, "
            f"from 0 0 at the top left; KEY is one of {', '.join(grammar.keys)}"
        ),
        simulator="MiniWoB++ in headless Chromium",
        camera="screenshot of the web page",
    )


def clean_instruction(utterance: str) -> str:
    """The utterance in the observation's charset: printable ASCII, single spaces (a few tasks
    use typographic quotes or accents, which ``spaces.Text`` would reject)."""
    ascii_text = unicodedata.normalize("NFKD", utterance).encode("ascii", "ignore").decode()
    return " ".join(ascii_text.split())[:INSTRUCTION_MAX_LENGTH] or "(no instruction)"



# -- the env ------------------------------------------------------------------------------------
class MiniWoBEnv(GEAEnv):
    """One MiniWoB++ task on the common interface.

    Args:
        task: the miniwob task name, e.g. ``"click-button"`` (``gea/MiniWoB-click-button-v0``).
        split: ``"train"`` or ``"test"`` (disjoint seed ranges from ``benchmarks.yaml``).
        render_size: observation size; the 160x210 task screenshot is resized to it (square by
            default, as the paper resizes AndroidControl screens).
        grid: the patch grid of ``tap``/``scroll``, an int or ``(columns, rows)``; default 50x50.
    """

    def __init__(
        self,
        task: str,
        *,
        benchmark: str = "miniwob",
        grid: int | Sequence[int] = DEFAULT_GRID,
        **options: Unpack[EnvOptions],
    ):
        self.grammar = UIActionGrammar(grid=as_grid(grid))
        super().__init__(miniwob_spec(task, self.grammar, benchmark), **options)
        # A grammar, not a finite vocabulary: GEAEnv validates with its parse(), and the parsed
        # UIAction reaches _step_sim.
        self.action_space = UIActionSpace(self.grammar)
        self.task = task
        self.browser = Browser(task)
        self.dom: list[Element] = []
        self.fields: dict[str, str] = {}
        self.utterance = ""
        self._screen: np.ndarray | None = None

    def _observe_browser(self, obs: dict[str, Any] | None) -> None:
        if obs is None:  # the episode ended: the page shows miniwob's end-of-episode cover
            self.dom = []
            self._screen = self.browser.screenshot()
            return
        self.dom = parse_dom(obs["dom_elements"])
        self._screen = np.asarray(obs["screenshot"], dtype=np.uint8)

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        obs = self.browser.reset(sim_seed)
        self.utterance = str(obs["utterance"])
        self.fields = {str(k): str(v) for k, v in obs["fields"]}
        self._observe_browser(obs)
        return clean_instruction(self.utterance)

    def _step_sim(self, action: UIAction) -> SimStep:  # type: ignore[override]
        obs, meta = self.browser.step(self._miniwob_action(action))
        if action.verb == "wait":
            time.sleep(WAIT_SECONDS)
            if obs is not None:  # what the page became meanwhile
                obs, meta = self.browser.step(self.browser.action("NONE"))
        self._observe_browser(obs)
        done = bool(meta["done"])
        # The raw reward: miniwob's default one shrinks with wall-clock time (machine dependent).
        raw = float(meta["raw_reward"]) if done else 0.0
        return SimStep(raw, terminated=done, truncated=False, success=done and raw >= 1.0,
                       info={"reason": None if meta.get("reason") is None else str(meta["reason"])})

    def _miniwob_action(self, action: UIAction) -> dict[str, Any]:
        browser = self.browser
        if action.verb in ("tap", "scroll"):
            assert action.x is not None and action.y is not None
            coords = np.array(self.grammar.patch_centre(action.x, action.y, browser.width, browser.height),
                              dtype=np.float32)
            if action.verb == "tap":
                return browser.action("CLICK_COORDS", coords=coords)
            return browser.action("SCROLL_UP_COORDS" if action.direction == "up" else "SCROLL_DOWN_COORDS",
                                  coords=coords)
        if action.verb == "type":
            return browser.action("TYPE_TEXT", text=action.text)
        if action.verb == "press":
            return browser.action("PRESS_KEY", key=list(MINIWOB_KEYS).index(str(action.key)))
        return browser.action("NONE")

    def _render_sim(self) -> np.ndarray:
        assert self._screen is not None
        return resize_rgb(self._screen, self.render_size)

    def make_expert(self) -> DOMExpert:
        from gea_envs.domains.miniwob.expert import DOMExpert

        return DOMExpert(self)

    def close(self) -> None:
        browser = getattr(self, "browser", None)
        if browser is not None:
            browser.close()

