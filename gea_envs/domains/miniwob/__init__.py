"""MiniWoB++ web tasks as the AndroidControl-style UI-control domain: screenshots, the task
utterance, and text actions on a patch grid over the screen.

The paper's UI benchmark is AndroidControl (phone screenshots, a high-level goal, actions
``tap X Y`` on a 50x50 patch grid, text input, scrolling; scored offline by per-step accuracy).
That dataset cannot be downloaded here, so the live domain is MiniWoB++ (Farama ``miniwob``)
running in headless Debian Chromium, driven by the same action language:

    tap X Y              click the centre of patch (X, Y); X = column, Y = row, 0-based
    type "TEXT"          type TEXT into the focused element (\\" and \\\\ escape inside the quotes)
    press KEY            one key: enter, tab, backspace, ... (``MINIWOB_KEYS``)
    scroll up|down X Y   mouse wheel at patch (X, Y)
    wait                 do nothing for a moment (animations, delayed widgets)

The action language (:class:`UIAction`, :class:`UIActionGrammar`, :class:`UIActionSpace`) is
its own module, :mod:`gea_envs.ui_actions`: ``leaderboard.step_accuracy`` and the AndroidControl
reader use it without a browser, so Selenium and miniwob are imported only when an env is built.
The package: ``browser.py`` (headless Chromium, the DOM), ``env.py`` (the env and its spec),
``expert.py`` (the DOM experts); their names are re-exported here.

Splits are disjoint seed ranges (MiniWoB seeds ``Math.random`` per episode), so test episodes
have unseen instructions and layouts. Experts read the DOM (element boxes, text, values), not
pixels, and emit the same text actions as an agent would. See ``docs/miniwob.md``.
"""

from gea_envs.domains.miniwob.browser import (
    CHROMIUM_FLAGS,
    MINIWOB_KEYS,
    WAIT_SECONDS,
    Browser,
    Element,
    _pids_using,
    parse_dom,
)
from gea_envs.domains.miniwob.env import MiniWoBEnv, clean_instruction, miniwob_spec
from gea_envs.domains.miniwob.expert import TASK_SCRIPTS, DOMExpert, ExpertContext, TaskFailed, uncovered_patch
from gea_envs.ui_actions import (
    ALL_VERBS,
    DEFAULT_GRID,
    MAX_TEXT_LENGTH,
    UIAction,
    UIActionGrammar,
    UIActionSpace,
    as_grid,
    grammar_from_spec,
    quote_text,
)

__all__ = [
    "ALL_VERBS", "CHROMIUM_FLAGS", "DEFAULT_GRID", "MAX_TEXT_LENGTH", "MINIWOB_KEYS", "TASK_SCRIPTS", "WAIT_SECONDS",
    "Browser", "DOMExpert", "Element", "ExpertContext", "MiniWoBEnv", "TaskFailed", "UIAction", "UIActionGrammar",
    "UIActionSpace", "_pids_using", "as_grid", "clean_instruction", "grammar_from_spec", "miniwob_spec", "parse_dom",
    "quote_text", "uncovered_patch",
]
