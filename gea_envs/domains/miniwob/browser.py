"""Headless Chromium on a MiniWoB++ task page (:class:`Browser`), and the DOM it reports
(:class:`Element`), which the experts read."""

from __future__ import annotations

import atexit
import contextlib
import os
import shutil
import signal
import tempfile
import time
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gea_envs._deps import require
from gea_envs.ui_actions import (
    DEFAULT_KEYS,
    MAX_TEXT_LENGTH,
)

# The WebDriver key names of miniwob.selenium_actions.execute_press_key, one per UI key name.
MINIWOB_KEYS: dict[str, str] = dict(zip(DEFAULT_KEYS, (
    "<Enter>", "<Tab>", "<Backspace>", "<Delete>", "<Escape>", "<Space>", "<ArrowUp>", "<ArrowDown>",
    "<ArrowLeft>", "<ArrowRight>", "<PageUp>", "<PageDown>", "<Home>", "<End>", "C-a", "C-c", "C-v", "C-x",
), strict=True))

CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--no-first-run", "--disable-quic", "--disable-dev-shm-usage",
)
CHROMIUM_BINARY = "/usr/bin/chromium"
CHROMEDRIVER_BINARY = "/usr/bin/chromedriver"
# A focused text field's blinking caret makes a frame depend on the wall clock; Chrome's focus
# ring still marks the focused field.
_NO_CARET_JS = ("var s = document.createElement('style');"
                "s.textContent = '* { caret-color: transparent !important; }';"
                "document.head.appendChild(s);")
# MiniWoB ends an episode after 10 s of wall-clock time (20 s on some tasks), which makes
# outcomes depend on machine load and agent latency; the benchmark's step limit bounds episodes.
_NO_TIMER_JS = "core.EPISODE_MAX_TIME = 3600 * 1000;"
WAIT_SECONDS = 0.25

_LIVE_BROWSERS: weakref.WeakSet[Browser] = weakref.WeakSet()


def _pids_using(profile: Path) -> list[int]:
    """Processes whose command line names ``profile`` (our chromium and its helpers)."""
    needle = str(profile).encode()
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            with contextlib.suppress(OSError):
                if needle in (entry / "cmdline").read_bytes():
                    pids.append(int(entry.name))
    return pids


class Browser:
    """One headless Chromium + chromedriver on a MiniWoB task page, with a fresh profile.

    ``close()`` (also run at interpreter exit) quits the driver, then kills by pid any process
    still using this browser's profile directory, and deletes the directory.
    """

    def __init__(self, task: str):
        require("selenium", "miniwob", "MiniWoB++")
        require("miniwob", "miniwob", "MiniWoB++")
        from miniwob.action import ActionSpaceConfig, ActionTypes
        from miniwob.selenium_instance import SeleniumInstance

        self.profile = Path(tempfile.mkdtemp(prefix="gea-miniwob-"))
        self.driver_pid: int | None = None
        self.closed = False
        self.instance = SeleniumInstance(index=0, subdomain=task, headless=True)
        self.width, self.height = self.instance.task_width, self.instance.task_height
        self.types = [ActionTypes.NONE, ActionTypes.CLICK_COORDS, ActionTypes.SCROLL_UP_COORDS,
                      ActionTypes.SCROLL_DOWN_COORDS, ActionTypes.PRESS_KEY, ActionTypes.TYPE_TEXT]
        self.config = ActionSpaceConfig(action_types=self.types, screen_width=self.width, screen_height=self.height,
                                        allowed_keys=tuple(MINIWOB_KEYS.values()), text_max_len=MAX_TEXT_LENGTH)
        _LIVE_BROWSERS.add(self)
        try:
            self._start()
        except BaseException:
            self.close()
            raise

    def _start(self) -> None:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service

        options = webdriver.ChromeOptions()
        for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={self.profile}"):
            options.add_argument(flag)
        # Explicit binaries: otherwise Selenium Manager tries to download a driver.
        options.binary_location = os.environ.get("MINIWOB_CHROME_BINARY", CHROMIUM_BINARY)
        service = Service(executable_path=os.environ.get("MINIWOB_CHROMEDRIVER", CHROMEDRIVER_BINARY))
        driver = webdriver.Chrome(service=service, options=options)
        self.driver_pid = service.process.pid if service.process else None
        self.instance.driver = driver
        driver.implicitly_wait(5)
        driver.get(self.instance.url)
        driver.execute_script(_NO_CARET_JS)
        self.instance.inner_width, self.instance.inner_height = driver.execute_script(
            "return [window.innerWidth, window.innerHeight];")

    def reset(self, seed: int) -> dict[str, Any]:
        self.instance.driver.execute_script(_NO_TIMER_JS)
        obs: list[Any] = [{}]
        infos: list[Any] = [{}]
        self.instance.reset(obs, infos, seed)
        return obs[0]

    def step(self, action: dict[str, Any]) -> tuple[dict[str, Any] | None, dict[str, Any]]:
        """Run one miniwob action dict; ``(observation or None when the episode ended, metadata)``."""
        obs: list[Any] = [{}]
        rewards: list[Any] = [0.0]
        dones: list[Any] = [False]
        infos: list[Any] = [{}]
        self.instance.step(action, self.config, obs, rewards, dones, infos)
        return (None if dones[0] else obs[0]), infos[0]

    def screenshot(self) -> np.ndarray:
        from miniwob.screenshot import get_screenshot, pil_to_numpy_array

        inst = self.instance
        image = get_screenshot(inst.driver, inst.inner_width, inst.inner_height, self.width, self.height)
        return pil_to_numpy_array(image)

    def action(self, kind: str, **values: Any) -> dict[str, Any]:
        from miniwob.action import ActionTypes

        return {"action_type": self.types.index(ActionTypes[kind]), **values}

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        _LIVE_BROWSERS.discard(self)
        driver = getattr(self.instance, "driver", None)
        if driver is not None:
            with contextlib.suppress(Exception):
                driver.quit()
        # quit() normally ends chromium and chromedriver; whatever is left is ended by pid.
        leftovers = [p for p in (self.driver_pid,) if p] + _pids_using(self.profile)
        for pid in leftovers:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        for pid in leftovers:  # reap our child chromedriver so it leaves no zombie
            with contextlib.suppress(ChildProcessError, OSError):
                os.waitpid(pid, os.WNOHANG)
        deadline = time.monotonic() + 5
        while _pids_using(self.profile) and time.monotonic() < deadline:
            time.sleep(0.05)
        shutil.rmtree(self.profile, ignore_errors=True)


@atexit.register
def _close_live_browsers() -> None:
    for browser in list(_LIVE_BROWSERS):
        browser.close()


# -- the DOM the expert reads ---------------------------------------------------------------------
@dataclass(frozen=True)
class Element:
    """One DOM element of the miniwob observation (boxes in screenshot pixels)."""

    ref: int
    parent: int
    tag: str
    text: str
    value: Any
    id: str
    classes: str
    left: float
    top: float
    width: float
    height: float
    focused: bool
    order: int  # position in document order: later elements paint over earlier ones

    @property
    def centre(self) -> tuple[float, float]:
        return self.left + self.width / 2, self.top + self.height / 2

    def contains(self, px: float, py: float) -> bool:
        return self.left <= px < self.left + self.width and self.top <= py < self.top + self.height


def parse_dom(elements: Sequence[dict[str, Any]]) -> list[Element]:
    def scalar(v: Any) -> float:
        return float(np.asarray(v).reshape(-1)[0])

    return [
        Element(ref=int(e["ref"]), parent=int(e["parent"]), tag=str(e["tag"]), text=str(e.get("text") or ""),
                value=e.get("value"), id=str(e.get("id") or ""), classes=str(e.get("classes") or ""),
                left=scalar(e["left"]), top=scalar(e["top"]), width=scalar(e["width"]), height=scalar(e["height"]),
                focused=bool(np.asarray(e["flags"])[0]), order=i)
        for i, e in enumerate(elements)
    ]

