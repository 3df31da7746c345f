"""The 34 PlayTable tasks: CALVIN's task list, initial-state sampling, success predicates, phrasings.

A predicate compares the state at the start of the episode with the current one, as CALVIN's
task oracle does (e.g. "open drawer" = the drawer moved out by >= 12 cm). The thresholds follow
CALVIN's ``new_playtable_tasks.yaml`` where this desk's dimensions allow:

| task family | success |
|---|---|
| open / close drawer | drawer joint moved >= 0.12 m out / in |
| move slider left / right | door moved >= 0.15 m to +y / -y |
| turn on / off lightbulb | bulb (switch past half travel) changed from off to on / on to off |
| turn on / off led | LED (toggled by each button press) changed from off to on / on to off |
| rotate <c> block left / right | block turned >= 60 deg about z, counter-clockwise / clockwise, tilt <= 20 deg |
| push <c> block left / right | block moved >= 0.10 m to +y / -y and still rests on the table |
| lift <c> block table / slider / drawer | >= 5 cm (slider: 3 cm) above its start, touching only the robot |
| place in slider / drawer | the held block now rests in the shelf / drawer, released |
| push into drawer | a block that was on the table now rests in the drawer, not touching the robot |
| stack block | one block rests on another (not at the start), released |
| unstack block | the block stacked at the start rests on the table, released |

Where CALVIN starts a task from the end of the previous one in a chain (place: "the block is in
the gripper"), the standalone episode starts in that state: place tasks begin with a block held.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gea_envs.domains.playtable import scene as sc
from gea_envs.domains.playtable.scene import BLOCKS, COLORS, BlockState, SceneState, Variant

ROTATE_MIN = math.radians(60)
TILT_MAX = math.radians(20)
PUSH_MIN = 0.10
DRAWER_MIN = 0.12
DOOR_MIN = 0.15
LIFT_MIN = {"table": 0.05, "slider": 0.03, "drawer": 0.05}
REST_TOL = 0.012  # a resting block's centre is this close to its support height
BLOCK_GAP = 0.1  # minimum distance between block centres on the table


@dataclass
class Layout:
    """An initial state: joint positions, LED, block poses (x, y, z, yaw) and the held block."""

    drawer: float
    door: float
    switch: float
    led_on: bool
    blocks: dict[str, tuple[float, float, float, float]]
    held: str | None = None
    gripper_yaw: float = 0.0


@dataclass(frozen=True)
class Task:
    name: str
    kind: str  # "drawer", "slider", "bulb", "led", "rotate", "push", "lift", "place", "push_into", "stack", "unstack"
    train_phrasings: tuple[str, ...]
    test_phrasings: tuple[str, ...]
    color: str | None = None
    direction: int = 1  # +1: open / left / on / counter-clockwise; -1: the opposite
    source: str | None = None  # lift: "table", "slider" or "drawer"; place: "slider" or "drawer"

    def phrasings(self, test: bool) -> tuple[str, ...]:
        return self.test_phrasings if test else self.train_phrasings


# -- geometry predicates ----------------------------------------------------------------------
def drawer_interior(variant: Variant, drawer_q: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """World x and y ranges of the drawer's inside at opening ``drawer_q``."""
    front = sc.DRAWER_FRONT_X - drawer_q
    half = sc.DRAWER_WIDTH / 2 - 0.012
    return (front + 0.015, front + sc.DRAWER_DEPTH - 0.012), (variant.drawer_y - half, variant.drawer_y + half)


def on_table(state: SceneState, color: str) -> bool:
    b = state.blocks[color]
    x, y, z = b.pos
    return (sc.TABLE_X[0] <= x <= sc.TABLE_X[1] and sc.TABLE_Y[0] <= y <= sc.TABLE_Y[1]
            and abs(z - BLOCKS[color].half[2]) < REST_TOL and b.tilt < TILT_MAX)


def in_slider(state: SceneState, color: str, variant: Variant) -> bool:
    """Resting on the floor of the sliding-door shelf."""
    b = state.blocks[color]
    x, y, z = b.pos
    if abs(z - sc.CABINET_FLOOR_Z - BLOCKS[color].half[2]) > REST_TOL or b.tilt > TILT_MAX:
        return False
    return sc.CABINET_X[0] <= x <= sc.CABINET_X[1] and abs(y - variant.cabinet_y) <= sc.CABINET_WIDTH / 2


def in_drawer(state: SceneState, color: str, variant: Variant) -> bool:
    b = state.blocks[color]
    (x0, x1), (y0, y1) = drawer_interior(variant, state.drawer)
    x, y, z = b.pos
    return x0 <= x <= x1 and y0 <= y <= y1 and sc.DRAWER_FLOOR_Z < z < -sc.TABLE_THICK


def stacked(state: SceneState, upper: str, lower: str) -> bool:
    """``upper`` rests on top of ``lower``: centre over its footprint, at the height of its top."""
    u, low = state.blocks[upper], state.blocks[lower]
    dz = u.pos[2] - low.pos[2]
    if abs(dz - BLOCKS[upper].half[2] - BLOCKS[lower].half[2]) > REST_TOL or u.tilt > TILT_MAX:
        return False
    c, s = math.cos(low.yaw), math.sin(low.yaw)
    dx, dy = u.pos[0] - low.pos[0], u.pos[1] - low.pos[1]
    local_x, local_y = c * dx + s * dy, -s * dx + c * dy
    hx, hy, _ = BLOCKS[lower].half
    return abs(local_x) <= hx and abs(local_y) <= hy


def stacked_pairs(state: SceneState) -> set[tuple[str, str]]:
    return {(u, low) for u in COLORS for low in COLORS if u != low and stacked(state, u, low)}


def yaw_change(start: BlockState, now: BlockState) -> float:
    """Rotation about the world z axis from ``start`` to ``now`` (rad, counter-clockwise positive)."""
    r0 = np.array(sc.p.getMatrixFromQuaternion(start.quat.tolist())).reshape(3, 3)
    r1 = np.array(sc.p.getMatrixFromQuaternion(now.quat.tolist())).reshape(3, 3)
    rel = r1 @ r0.T
    return float(math.atan2(rel[1, 0], rel[0, 0]))


def lifted(start: SceneState, now: SceneState, color: str, height: float) -> bool:
    return now.blocks[color].pos[2] - start.blocks[color].pos[2] >= height and color not in now.supported


def success(task: Task, start: SceneState, now: SceneState, variant: Variant) -> bool:
    """Whether ``task`` is solved in ``now``, given the episode's ``start`` state."""
    k, d, c = task.kind, task.direction, task.color
    if k == "drawer":
        return d * (now.drawer - start.drawer) >= DRAWER_MIN
    if k == "slider":
        return d * (now.door - start.door) >= DOOR_MIN
    if k == "bulb":
        return now.bulb_on == (d > 0) and start.bulb_on == (d < 0)
    if k == "led":
        return now.led_on == (d > 0) and start.led_on == (d < 0)
    if k == "rotate":
        assert c is not None
        return d * yaw_change(start.blocks[c], now.blocks[c]) >= ROTATE_MIN and now.blocks[c].tilt <= TILT_MAX
    if k == "push":
        assert c is not None
        return d * (now.blocks[c].pos[1] - start.blocks[c].pos[1]) >= PUSH_MIN and on_table(now, c)
    if k == "lift":
        assert c is not None and task.source is not None
        return lifted(start, now, c, LIFT_MIN[task.source])
    if k in ("place", "push_into"):
        inside = (lambda s, b: in_slider(s, b, variant)) if task.source == "slider" else (
            lambda s, b: in_drawer(s, b, variant))
        return any(inside(now, b) and not inside(start, b) and b not in now.touching_robot
                   and (k == "place" or on_table(start, b)) for b in COLORS)
    if k == "stack":
        before = stacked_pairs(start)
        return any(pair not in before and pair[0] not in now.touching_robot for pair in stacked_pairs(now))
    if k == "unstack":
        pairs = stacked_pairs(start)
        return bool(pairs) and all(not stacked(now, u, low) and on_table(now, u) and u not in now.touching_robot
                                   for u, low in pairs)
    raise ValueError(f"unknown task kind {k!r}")


# -- initial states ---------------------------------------------------------------------------
def _table_z(color: str) -> float:
    return BLOCKS[color].half[2]


def _sample_table_spot(rng: np.random.Generator, variant: Variant, taken: list[tuple[float, float]],
                       ok: Callable[[float, float], bool] = lambda x, y: True,
                       gap: float = BLOCK_GAP, tries: int = 200) -> tuple[float, float]:
    for _ in range(tries):
        x = float(rng.uniform(*variant.block_x))
        y = float(rng.uniform(*variant.block_y))
        if ok(x, y) and all(math.hypot(x - tx, y - ty) >= gap for tx, ty in taken):
            return x, y
    raise RuntimeError(f"could not place a block in variant {variant.name}")


def free_table_spot(state: SceneState, variant: Variant, exclude: str, gap: float = 0.12) -> tuple[float, float]:
    """A spot on the table away from the other blocks (deterministic: the expert's put-down place)."""
    taken = [tuple(b.pos[:2]) for color, b in state.blocks.items() if color != exclude]
    rng = np.random.default_rng(0)
    return _sample_table_spot(rng, variant, taken, gap=gap)  # type: ignore[arg-type]


def _place_rest_on_table(rng: np.random.Generator, variant: Variant, layout: Layout, colors: list[str],
                         ok: Callable[[float, float], bool] = lambda x, y: True) -> None:
    taken = [(x, y) for x, y, _, _ in layout.blocks.values()]
    for color in colors:
        x, y = _sample_table_spot(rng, variant, taken, ok)
        taken.append((x, y))
        layout.blocks[color] = (x, y, _table_z(color), float(rng.uniform(-math.pi / 2, math.pi / 2)))


def slider_spot(variant: Variant, door: float, rng: np.random.Generator | None = None) -> tuple[float, float]:
    """A spot on the shelf floor in the half the door leaves open (the middle of it without ``rng``)."""
    open_left = door < sc.DOOR_TRAVEL / 2  # door to the right: the left half is open
    centre = variant.cabinet_y + (1 if open_left else -1) * sc.CABINET_WIDTH / 4
    if rng is None:
        return 0.735, centre
    return float(rng.uniform(0.72, 0.75)), centre + float(rng.uniform(-0.03, 0.03))


def sample_layout(task: Task, variant: Variant, rng: np.random.Generator) -> Layout:
    """A random initial state from which ``task`` is feasible and not yet solved."""
    layout = Layout(
        drawer=float(rng.choice([rng.uniform(0.0, 0.02), rng.uniform(0.0, sc.DRAWER_TRAVEL)])),
        door=float(rng.uniform(0.0, sc.DOOR_TRAVEL)),
        switch=float(rng.choice([rng.uniform(0.0, 0.01), rng.uniform(0.05, sc.SWITCH_TRAVEL)])),
        led_on=bool(rng.integers(2)),
        blocks={},
    )
    k, d, c = task.kind, task.direction, task.color
    others = [b for b in COLORS if b != c]
    if k == "drawer":
        layout.drawer = float(rng.uniform(0.0, 0.03) if d > 0 else rng.uniform(0.16, sc.DRAWER_TRAVEL))
    elif k == "slider":
        layout.door = float(rng.uniform(0.0, 0.05) if d > 0 else rng.uniform(sc.DOOR_TRAVEL - 0.05, sc.DOOR_TRAVEL))
    elif k == "bulb":
        layout.switch = float(rng.uniform(0.0, 0.01) if d > 0 else rng.uniform(0.05, sc.SWITCH_TRAVEL))
    elif k == "led":
        layout.led_on = d < 0
    elif k == "push":
        assert c is not None
        y0, y1 = variant.block_y
        # Room to push: the target at the start side, nothing else in its corridor.
        def start_ok(x: float, y: float) -> bool:
            return y <= y1 - 0.13 if d > 0 else y >= y0 + 0.13
        for _ in range(100):  # a target spot whose corridor leaves room for the other blocks
            x, y = _sample_table_spot(rng, variant, [], start_ok)
            layout.blocks = {c: (x, y, _table_z(c), float(rng.uniform(-0.4, 0.4)))}

            def clear(ox: float, oy: float, x: float = x, y: float = y) -> bool:
                return abs(ox - x) > 0.09 or d * (oy - y) < -0.08
            try:
                _place_rest_on_table(rng, variant, layout, others, clear)
                break
            except RuntimeError:
                continue
    elif k == "lift" and task.source == "slider":
        assert c is not None
        layout.door = float(rng.choice([rng.uniform(0.0, 0.03), rng.uniform(sc.DOOR_TRAVEL - 0.03, sc.DOOR_TRAVEL)]))
        x, y = slider_spot(variant, layout.door, rng)
        layout.blocks[c] = (x, y, sc.CABINET_FLOOR_Z + BLOCKS[c].half[2], float(rng.uniform(-0.3, 0.3)))
    elif k == "lift" and task.source == "drawer":
        assert c is not None
        layout.drawer = float(rng.uniform(0.16, sc.DRAWER_TRAVEL))
        (x0, _), _ = drawer_interior(variant, layout.drawer)
        x = x0 + float(rng.uniform(0.045, 0.07))
        y = variant.drawer_y + float(rng.uniform(-0.01, 0.01))
        layout.blocks[c] = (x, y, sc.DRAWER_FLOOR_Z + BLOCKS[c].half[2] + 0.001, float(rng.uniform(-0.25, 0.25)))
    elif k == "place":
        layout.held = str(rng.choice(COLORS))
        if task.source == "drawer":
            layout.drawer = float(rng.uniform(0.16, sc.DRAWER_TRAVEL))
        layout.gripper_yaw = float(rng.uniform(-0.5, 0.5))
        others = [b for b in COLORS if b != layout.held]
    elif k == "push_into":
        layout.drawer = float(rng.uniform(0.16, sc.DRAWER_TRAVEL))
        pushed = str(rng.choice(COLORS))
        x = sc.TABLE_X[0] + BLOCKS[pushed].half[0] + float(rng.uniform(0.02, 0.05))
        y = variant.drawer_y + float(rng.uniform(-0.03, 0.03))
        layout.blocks[pushed] = (x, y, _table_z(pushed), float(rng.uniform(-0.2, 0.2)))
        others = [b for b in COLORS if b != pushed]
        _place_rest_on_table(rng, variant, layout, others, lambda ox, oy: ox > 0.5 or abs(oy - y) > 0.15)
        others = []
    elif k == "unstack":
        upper, lower = (str(b) for b in rng.permutation(COLORS)[:2])
        x, y = _sample_table_spot(rng, variant, [])
        yaw = float(rng.uniform(-math.pi / 2, math.pi / 2))
        layout.blocks[lower] = (x, y, _table_z(lower), yaw)
        z = 2 * BLOCKS[lower].half[2] + BLOCKS[upper].half[2] + 0.001
        layout.blocks[upper] = (x, y, z, yaw + float(rng.uniform(-0.3, 0.3)))
        others = [b for b in COLORS if b not in (upper, lower)]
    if k == "rotate":
        _place_rest_on_table(rng, variant, layout, list(COLORS), lambda x, y: True)
    else:
        _place_rest_on_table(rng, variant, layout, [b for b in others if b not in layout.blocks])
    if c is not None and c not in layout.blocks:
        _place_rest_on_table(rng, variant, layout, [c])
    return layout


# -- the task list ----------------------------------------------------------------------------
def _tasks() -> dict[str, Task]:
    tasks: list[Task] = [
        Task("open-drawer", "drawer",
             ("open the drawer", "pull the handle to open the drawer", "slide the drawer open"),
             ("grasp the drawer handle and open it", "pull the drawer out"), direction=1),
        Task("close-drawer", "drawer",
             ("close the drawer", "push the drawer shut", "slide the drawer closed"),
             ("push the handle to close the drawer", "shut the drawer"), direction=-1),
        Task("move-slider-left", "slider",
             ("move the sliding door to the left", "push the slider to the left", "slide the door left"),
             ("grasp the door handle and slide it left", "shift the sliding door to the left side"), direction=1),
        Task("move-slider-right", "slider",
             ("move the sliding door to the right", "push the slider to the right", "slide the door right"),
             ("grasp the door handle and slide it right", "shift the sliding door to the right side"),
             direction=-1),
        Task("turn-on-lightbulb", "bulb",
             ("turn on the light bulb", "push the switch to turn on the bulb", "make the light bulb glow"),
             ("toggle the switch to light the bulb", "switch on the yellow lamp"), direction=1),
        Task("turn-off-lightbulb", "bulb",
             ("turn off the light bulb", "pull the switch back to turn the bulb off", "make the light bulb go dark"),
             ("toggle the switch to darken the bulb", "switch off the yellow lamp"), direction=-1),
        Task("turn-on-led", "led",
             ("turn on the led", "press the button to turn on the led", "make the green light glow"),
             ("push the button to switch on the led light", "light up the small green lamp"), direction=1),
        Task("turn-off-led", "led",
             ("turn off the led", "press the button to turn off the led", "make the green light go dark"),
             ("push the button to switch off the led light", "darken the small green lamp"), direction=-1),
    ]
    for color in COLORS:
        for side, d, spin in (("left", 1, "counterclockwise"), ("right", -1, "clockwise")):
            tasks.append(Task(
                f"rotate-{color}-block-{side}", "rotate",
                (f"rotate the {color} block to the {side}", f"turn the {color} block {side}",
                 f"take the {color} block and rotate it {spin}"),
                (f"grasp the {color} block and twist it {side}wards", f"spin the {color} block {spin}"),
                color=color, direction=d))
    for color in COLORS:
        for side, d in (("left", 1), ("right", -1)):
            tasks.append(Task(
                f"push-{color}-block-{side}", "push",
                (f"push the {color} block to the {side}", f"slide the {color} block {side}",
                 f"move the {color} block to the {side} by pushing it"),
                (f"nudge the {color} block {side}wards", f"go shove the {color} block towards the {side}"),
                color=color, direction=d))
    places = {
        "table": (("the table", "on the table"), ("the table", "lying on the table")),
        "slider": (("the sliding cabinet", "in the slider"), ("the shelf", "standing in the sliding cabinet")),
        "drawer": (("the drawer", "in the drawer"), ("the open drawer", "lying in the drawer")),
    }
    for color in COLORS:
        for source, ((train_a, train_b), (test_a, test_b)) in places.items():
            tasks.append(Task(
                f"lift-{color}-block-{source}", "lift",
                (f"lift the {color} block from {train_a}", f"pick up the {color} block {train_b}",
                 f"grasp the {color} block and lift it off {train_a}"),
                (f"take the {color} block out of {test_a}", f"raise the {color} block {test_b}"),
                color=color, source=source))
    tasks += [
        Task("place-in-slider", "place",
             ("place the block in the sliding cabinet", "put the grasped block on the shelf",
              "put the block into the slider"),
             ("set the object down in the sliding cabinet", "store the held block in the slider"), source="slider"),
        Task("place-in-drawer", "place",
             ("place the block in the drawer", "put the grasped block into the drawer", "drop the block in the drawer"),
             ("set the object down inside the drawer", "store the held block in the drawer"), source="drawer"),
        Task("push-into-drawer", "push_into",
             ("push the block into the drawer", "slide the block off the table into the drawer",
              "shove the block into the open drawer"),
             ("sweep the block into the drawer", "nudge the block so it falls in the drawer"), source="drawer"),
        Task("stack-block", "stack",
             ("stack the blocks", "put a block on top of another block", "place one block onto another"),
             ("build a tower of two blocks", "pile up the blocks")),
        Task("unstack-block", "unstack",
             ("unstack the blocks", "take the top block off the other block", "remove the block from the stack"),
             ("take the tower of blocks apart", "lift the upper block off the stack and put it on the table")),
    ]
    return {task.name: task for task in tasks}


TASKS: dict[str, Task] = _tasks()
