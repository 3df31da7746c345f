"""DOM experts: a scripted policy per MiniWoB++ task that reads the DOM (element boxes, text,
values), not pixels, and emits the same text actions as an agent would."""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from gea_envs.domains.miniwob.browser import Element
from gea_envs.domains.miniwob.env import MiniWoBEnv
from gea_envs.ui_actions import (
    UIActionGrammar,
    quote_text,
)


# -- DOM experts --------------------------------------------------------------------------------
class TaskFailed(RuntimeError):
    """The expert cannot find what the task needs in the DOM (reported, not hidden)."""


Step = Callable[["ExpertContext"], str | None]  # an action, or None: this step is done, go on


@dataclass
class ExpertContext:
    """What an expert step sees: the env's DOM and fields, the grammar, and a scratch memory."""

    env: MiniWoBEnv
    memory: dict[str, Any] = field(default_factory=dict)

    @property
    def dom(self) -> list[Element]:
        return self.env.dom

    def field(self, name: str) -> str:
        if name not in self.env.fields:
            raise TaskFailed(f"{self.env.task}: no field {name!r} in {self.env.fields} ({self.env.utterance!r})")
        return self.env.fields[name]

    def find(self, predicate: Callable[[Element], bool], what: str) -> Element:
        for element in self.dom:
            if predicate(element):
                return element
        raise TaskFailed(f"{self.env.task}: no {what} in the DOM ({self.env.utterance!r})")

    def tap(self, element: Element) -> str:
        x, y = uncovered_patch(element, self.dom, self.env.grammar, self.env.browser.width, self.env.browser.height)
        return f"tap {x} {y}"


def _descendants(element: Element, dom: Sequence[Element]) -> set[int]:
    refs = {element.ref}
    for other in dom:  # document order: a parent comes before its children
        if other.parent in refs:
            refs.add(other.ref)
    return refs


def uncovered_patch(element: Element, dom: Sequence[Element], grammar: UIActionGrammar, width: float,
                    height: float) -> tuple[int, int]:
    """The patch nearest the element's centre whose centre lies inside the element and under no
    element painted later (a later element that is neither the target nor inside it)."""
    own = _descendants(element, dom)
    above = [e for e in dom if e.order > element.order and e.ref not in own]
    columns, rows = grammar.grid
    cx, cy = element.centre
    candidates = []
    for y in range(rows):
        for x in range(columns):
            px, py = grammar.patch_centre(x, y, width, height)
            if element.contains(px, py):
                candidates.append(((px - cx) ** 2 + (py - cy) ** 2, x, y, px, py))
    for _, x, y, px, py in sorted(candidates):
        if not any(e.contains(px, py) for e in above):
            return x, y
    # Smaller than a patch, or covered everywhere: the patch of its centre.
    return grammar.patch_of(min(cx, width - 1e-3), min(cy, height - 1e-3), width, height)


def repeat(step: Step, limit: int) -> Step:
    """A step that stays first while it has something to do (at most ``limit`` actions)."""

    def run(ctx: ExpertContext) -> str | None:
        count = ctx.memory.get(id(run), 0)
        action = None if count >= limit else step(ctx)
        ctx.memory[id(run)] = count + 1
        return action

    run.repeat = True  # type: ignore[attr-defined]
    return run


def _is(tag: str, text: str | None = None) -> Callable[[Element], bool]:
    return lambda e: e.tag == tag and (text is None or e.text.strip() == text)


def tap(predicate: Callable[[ExpertContext], Element]) -> Step:
    return lambda ctx: ctx.tap(predicate(ctx))


def type_text(text: Callable[[ExpertContext], str]) -> Step:
    return lambda ctx: f"type {quote_text(text(ctx))}"


def press(key: str) -> Step:
    return lambda ctx: f"press {key}"


def submit_button(label: str = "Submit") -> Step:
    return tap(lambda ctx: ctx.find(lambda e: e.tag == "button" and e.text.strip().lower() == label.lower(),
                                    f"{label!r} button"))


def fill(nth_input: int, value: Callable[[ExpertContext], str], tag: str = "input_text") -> list[Step]:
    """Tap the n-th field of ``tag`` (document order), then type the value."""

    def field_element(ctx: ExpertContext) -> Element:
        fields = [e for e in ctx.dom if e.tag == tag]
        if len(fields) <= nth_input:
            raise TaskFailed(f"{ctx.env.task}: no {tag} #{nth_input} in the DOM")
        return fields[nth_input]

    return [tap(field_element), type_text(value)]


def _target(ctx: ExpertContext) -> str:
    return ctx.field("target")


def _click_checkboxes(ctx: ExpertContext) -> str | None:
    """Tick every checkbox whose label is a target, untick the others, then submit."""
    targets = {v for k, v in ctx.env.fields.items() if k.startswith("target")}
    for box in (e for e in ctx.dom if e.tag == "input_checkbox"):
        label = next((e for e in ctx.dom if e.ref == box.parent), None)
        name = label.text.strip() if label else ""
        if name == "":  # the label text is a sibling text node of the box
            name = " ".join(e.text for e in ctx.dom if e.parent == box.parent and e.tag == "t").strip()
        if bool(box.value) != (name in targets):
            return ctx.tap(box)
    return None


def _click_option(ctx: ExpertContext) -> str:
    target = ctx.field("target")
    for radio in (e for e in ctx.dom if e.tag == "input_radio"):
        name = " ".join(e.text for e in ctx.dom if e.parent == radio.parent and e.ref != radio.ref).strip()
        if name == target:
            return ctx.tap(radio)
    raise TaskFailed(f"{ctx.env.task}: no radio labelled {target!r}")


def _widget(ctx: ExpertContext) -> Element:
    tags = {"button": "button", "checkbox": "input_checkbox", "radio": "input_radio", "text": "input_text",
            "textarea": "textarea"}
    kind = ctx.field("target")
    return ctx.find(lambda e: e.tag == tags.get(kind, kind), f"{kind} widget")


def _nth_textbox(ctx: ExpertContext) -> Element:
    boxes = [e for e in ctx.dom if e.tag == "input_text"]
    index = int(ctx.field("target")) - 1
    if not 0 <= index < len(boxes):
        raise TaskFailed(f"{ctx.env.task}: no textbox #{index + 1}")
    return boxes[index]


def _cased_text(ctx: ExpertContext) -> str:
    text = ctx.field("text")
    return text.upper() if ctx.field("case") == "upper" else text.lower()


def _arithmetic(ctx: ExpertContext) -> str:
    problem = ctx.find(lambda e: e.id == "math-problem", "math problem").text
    match = re.fullmatch(r"\s*(-?\d+)\s*([-+x*])\s*(-?\d+)\s*=?\s*", problem)
    if match is None:
        raise TaskFailed(f"{ctx.env.task}: cannot read the problem {problem!r}")
    a, op, b = int(match[1]), match[2], int(match[3])
    return str(a + b if op == "+" else a - b if op == "-" else a * b)


def _autocomplete_item(ctx: ExpertContext) -> str | None:
    """Wait for the suggestion menu, then tap the item that starts (and ends) as asked."""
    if ctx.memory.get("picked"):
        return None
    start, end = ctx.field("start"), ctx.env.fields.get("end", "")
    for item in (e for e in ctx.dom if "ui-menu-item-wrapper" in e.classes):
        text = item.text.strip()
        if text.startswith(start) and text.endswith(end):
            ctx.memory["picked"] = True
            return ctx.tap(item)
    return "wait"  # jQuery UI opens the menu after a short delay


def _link(text: Callable[[ExpertContext], str]) -> Step:
    return tap(lambda ctx: ctx.find(lambda e: e.tag == "span" and "alink" in e.classes
                                    and e.text.strip() == text(ctx), f"link {text(ctx)!r}"))


def _tab(ctx: ExpertContext) -> Element:
    label = f"Tab #{ctx.field('target')}"
    return ctx.find(lambda e: e.tag == "a" and e.text.strip() == label, label)


def _dialog_button(ctx: ExpertContext) -> Element:
    target = ctx.field("target")
    if target == "x":  # the title bar's close button
        return _close_dialog(ctx)
    return ctx.find(lambda e: e.tag == "button" and e.text.strip() == target, f"dialog button {target!r}")


def _close_dialog(ctx: ExpertContext) -> Element:
    return ctx.find(lambda e: "ui-dialog-titlebar-close" in e.classes, "dialog close button")


def _collapsible_header(ctx: ExpertContext) -> Element:
    return ctx.find(lambda e: e.tag == "h3", "section header")


# Each task: the steps of its expert; a step returning None is skipped (its work is done).
TASK_SCRIPTS: dict[str, Callable[[], list[Step]]] = {
    "click-test": lambda: [tap(lambda ctx: ctx.find(_is("button"), "button"))],
    "click-test-2": lambda: [tap(lambda ctx: ctx.find(lambda e: e.tag == "button" and e.text == _target(ctx),
                                                      "target button"))],
    "click-button": lambda: [tap(lambda ctx: ctx.find(lambda e: e.tag == "button" and e.text.strip() == _target(ctx),
                                                      "target button"))],
    "click-button-sequence": lambda: [tap(lambda ctx: ctx.find(_is("button", "ONE"), "button ONE")),
                                      tap(lambda ctx: ctx.find(_is("button", "TWO"), "button TWO"))],
    "click-link": lambda: [_link(_target)],
    "click-dialog": lambda: [tap(_close_dialog)],
    "click-dialog-2": lambda: [tap(_dialog_button)],
    "click-tab": lambda: [tap(_tab)],
    "click-widget": lambda: [tap(_widget)],
    "click-option": lambda: [_click_option, submit_button()],
    "click-checkboxes": lambda: [repeat(_click_checkboxes, 12), submit_button()],
    "click-collapsible": lambda: [tap(_collapsible_header), lambda ctx: "wait", submit_button()],
    "focus-text": lambda: [tap(lambda ctx: ctx.find(_is("input_text"), "textbox"))],
    "focus-text-2": lambda: [tap(_nth_textbox)],
    "enter-text": lambda: [*fill(0, _target), submit_button()],
    "enter-text-2": lambda: [*fill(0, _cased_text), submit_button()],
    "enter-text-dynamic": lambda: [*fill(0, _target), submit_button()],
    "enter-password": lambda: [*fill(0, lambda ctx: ctx.field("target"), "input_password"),
                               *fill(1, lambda ctx: ctx.field("target"), "input_password"), submit_button()],
    "login-user": lambda: [*fill(0, lambda ctx: ctx.field("username")),
                           *fill(0, lambda ctx: ctx.field("password"), "input_password"), submit_button("Login")],
    "choose-list": lambda: [tap(lambda ctx: ctx.find(_is("select"), "list")), type_text(_target), press("enter"),
                            submit_button()],
    "simple-arithmetic": lambda: [*fill(0, _arithmetic), submit_button()],
    "use-autocomplete": lambda: [*fill(0, lambda ctx: ctx.field("start")), repeat(_autocomplete_item, 6),
                                 submit_button()],
}


class DOMExpert:
    """A scripted policy per task that reads the env's DOM and emits text actions.

    Steps run in order; a step that returns None is done already and the next one runs in the
    same call. After the script, the expert waits (the episode normally ended before).
    """

    def __init__(self, env: MiniWoBEnv):
        if env.task not in TASK_SCRIPTS:
            raise TaskFailed(f"no DOM expert for MiniWoB task {env.task!r}; experts: {sorted(TASK_SCRIPTS)}")
        self.env = env
        self._episode = -1
        self._steps: list[Step] = []
        self._context = ExpertContext(env)

    def act(self, obs: dict[str, Any]) -> str:
        if self._episode != self.env.episode_id:
            self._episode = self.env.episode_id
            self._steps = TASK_SCRIPTS[self.env.task]()
            self._context = ExpertContext(self.env)
        while self._steps:
            action = self._steps[0](self._context)
            if action is None:
                self._steps.pop(0)
                continue
            if not getattr(self._steps[0], "repeat", False):
                self._steps.pop(0)
            return action
        return "wait"

