"""The PlayTable scene in pybullet: desk, drawer, sliding door, button + LED, switch + bulb, blocks.

Everything is built from boxes, spheres and cylinders with ``createMultiBody`` (no asset files but
``pybullet_data``'s Franka Panda). World frame: the robot base at the origin facing +x, the table
top at z = 0; "left" is +y and "right" is -y as seen by the robot.

The articulated parts are the links of one fixed-base multibody (``ART_*`` link indices):
drawer (prismatic along -x: q > 0 is open), sliding door (prismatic along +y: q > 0 moves it
left), button (prismatic along z, spring-loaded up), switch (prismatic along +x: pushed away is
on), LED and bulb (fixed links whose colour shows their state). The button toggles the LED on
each press; the bulb is on while the switch is past half of its travel.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gea_envs._deps import require

p = require("pybullet", "playtable", "the PlayTable domain")
pybullet_data = require("pybullet_data", "playtable", "the PlayTable domain")

# -- simulation and control constants ---------------------------------------------------------
SIM_HZ = 240
SUBSTEPS = 8  # 30 Hz control, as CALVIN
POS_SCALE = 0.02  # metres per step at |action| = 1 (CALVIN rel_actions: x 0.02 m)
ORN_SCALE = 0.05  # radians per step at |action| = 1 (CALVIN rel_actions: x 0.05 rad)
MAX_TRACKING_LAG = 0.05  # commanded EE position stays this close to the real one (no wind-up)
WORKSPACE_LOW = np.array([0.1, -0.5, -0.14])
WORKSPACE_HIGH = np.array([0.85, 0.5, 0.55])
TILT_LIMIT = 0.5  # |roll|, |pitch| of the gripper relative to pointing straight down (rad)
YAW_LIMITS = (-2.1, 3.6)  # joint 7 range mapped to end-effector yaw (0 = fingers along y)
GRIPPER_OPEN = 0.04  # finger joint target (m) of an open gripper
GRIPPER_FORCE = 20.0
ARM_FORCE = 240.0
HOME_EE = np.array([0.45, 0.0, 0.25])
EE_LINK, FINGERS = 11, (9, 10)
ARM_JOINTS = tuple(range(7))
REST_POSE = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785)
JOINT_LOW = (-2.9, -1.76, -2.9, -3.07, -2.9, -0.02, -2.9)
JOINT_HIGH = (2.9, 1.76, 2.9, -0.07, 2.9, 3.75, 2.9)

# -- geometry (metres) ------------------------------------------------------------------------
TABLE_X = (0.36, 0.86)
TABLE_Y = (-0.5, 0.5)
TABLE_THICK = 0.04
FLOOR_Z = -0.7
DRAWER_FRONT_X = 0.34  # outer face of the closed drawer front (it sticks out of the table edge)
DRAWER_WIDTH, DRAWER_DEPTH = 0.26, 0.24
DRAWER_FLOOR_Z = -0.135  # top of the drawer floor
DRAWER_TRAVEL = 0.18
HANDLE_LEN, HANDLE_Z = 0.05, -0.07  # fin handle sticking out of the drawer front toward the robot
CABINET_X = (0.66, 0.82)  # the sliding-door shelf at the back of the desk
CABINET_WIDTH = 0.48
CABINET_FLOOR_Z = 0.02  # top of the shelf floor
DOOR_X, DOOR_THICK, DOOR_HEIGHT = 0.64, 0.015, 0.14
DOOR_WIDTH = CABINET_WIDTH / 2
DOOR_TRAVEL = CABINET_WIDTH / 2
DOOR_FIN_TOP = CABINET_FLOOR_Z + DOOR_HEIGHT + 0.04
BUTTON_HALF, BUTTON_TOP, BUTTON_TRAVEL = 0.02, 0.035, 0.015
SWITCH_TRAVEL = 0.06
SWITCH_KNOB = (0.0125, 0.015, 0.025)  # half extents; the knob stands on a rail at z = 0.01
RAIL_HEIGHT = 0.01
BULB_Z = 0.34
# The static camera: in front of the desk, left of the robot, looking down at the whole desk.
CAMERA_EYE, CAMERA_TARGET, CAMERA_FOV = (0.2, -0.78, 0.8), (0.58, 0.03, -0.04), 50

ART_DRAWER, ART_DOOR, ART_BUTTON, ART_SWITCH, ART_LED, ART_BULB = range(6)
LED_ON, LED_OFF = (0.1, 1.0, 0.2, 1.0), (0.1, 0.25, 0.1, 1.0)
BULB_ON, BULB_OFF = (1.0, 0.95, 0.4, 1.0), (0.45, 0.45, 0.4, 1.0)


@dataclass(frozen=True)
class BlockSpec:
    """A coloured block; its narrow horizontal side is local y, so grasps close along it."""

    color: str
    half: tuple[float, float, float]
    rgba: tuple[float, float, float, float]


BLOCKS: dict[str, BlockSpec] = {
    "red": BlockSpec("red", (0.0225, 0.0225, 0.0225), (0.85, 0.12, 0.1, 1.0)),
    "blue": BlockSpec("blue", (0.035, 0.02, 0.0225), (0.15, 0.3, 0.85, 1.0)),
    "pink": BlockSpec("pink", (0.03, 0.025, 0.0175), (0.95, 0.45, 0.7, 1.0)),
}
COLORS = tuple(BLOCKS)


@dataclass(frozen=True)
class Variant:
    """One of the four scenes: desk look and where the drawer, door shelf, button, switch and blocks sit."""

    name: str
    desk_rgb: tuple[float, float, float]
    grain_rgb: tuple[float, float, float]
    grain: str  # texture pattern: "stripes", "checks", "planks" or "speckle"
    drawer_y: float
    cabinet_y: float
    button_xy: tuple[float, float]
    switch_xy: tuple[float, float]  # centre of the switch rail
    block_x: tuple[float, float]  # region of block centres on the table
    block_y: tuple[float, float]


# CALVIN's A-D differ in desk texture and in where the drawer, slider, button and switch are;
# these four do the same on this desk. D (test) mixes A-C's layouts in a way none of them has.
VARIANTS: dict[str, Variant] = {
    "A": Variant("A", (0.72, 0.55, 0.38), (0.6, 0.44, 0.3), "stripes", drawer_y=-0.17, cabinet_y=0.06,
                 button_xy=(0.42, 0.33), switch_xy=(0.58, -0.33), block_x=(0.42, 0.53), block_y=(-0.19, 0.2)),
    "B": Variant("B", (0.55, 0.6, 0.62), (0.45, 0.5, 0.52), "checks", drawer_y=0.17, cabinet_y=-0.06,
                 button_xy=(0.42, -0.33), switch_xy=(0.58, 0.33), block_x=(0.42, 0.53), block_y=(-0.2, 0.19)),
    "C": Variant("C", (0.42, 0.3, 0.22), (0.33, 0.23, 0.16), "planks", drawer_y=-0.12, cabinet_y=-0.04,
                 button_xy=(0.58, -0.33), switch_xy=(0.43, 0.33), block_x=(0.42, 0.53), block_y=(-0.2, 0.19)),
    "D": Variant("D", (0.86, 0.84, 0.78), (0.7, 0.68, 0.62), "speckle", drawer_y=0.12, cabinet_y=0.04,
                 button_xy=(0.58, 0.33), switch_xy=(0.43, -0.33), block_x=(0.42, 0.53), block_y=(-0.19, 0.2)),
}


@dataclass
class BlockState:
    pos: np.ndarray
    quat: np.ndarray

    @property
    def yaw(self) -> float:
        return float(p.getEulerFromQuaternion(self.quat.tolist())[2])

    @property
    def tilt(self) -> float:
        """Angle (rad) between the block's z axis and the world's: 0 when it stands upright."""
        z_axis = np.array(p.getMatrixFromQuaternion(self.quat.tolist())).reshape(3, 3)[:, 2]
        return float(math.acos(float(np.clip(z_axis[2], -1.0, 1.0))))


@dataclass
class SceneState:
    """Everything the success predicates read: joint positions, lights, block poses and contacts."""

    drawer: float
    door: float
    button: float
    switch: float
    led_on: bool
    bulb_on: bool
    blocks: dict[str, BlockState]
    touching_robot: frozenset[str]  # blocks in contact with any robot link
    supported: frozenset[str]  # blocks in contact with anything but the robot
    ee_pos: np.ndarray = field(default_factory=lambda: np.zeros(3))


def _box(half: tuple[float, float, float], at: tuple[float, float, float]) -> dict[str, Any]:
    return {"half": half, "at": at}


def box_between(low: tuple[float, float, float], high: tuple[float, float, float]) -> dict[str, Any]:
    """A box part given by two opposite corners."""
    half = tuple((h - lo) / 2 for lo, h in zip(low, high, strict=True))
    at = tuple((h + lo) / 2 for lo, h in zip(low, high, strict=True))
    return _box(half, at)  # type: ignore[arg-type]


def desk_texture(variant: Variant, size: int = 64) -> Path:
    """A small procedural PNG for the desk top (pybullet loads textures only from files)."""
    from PIL import Image

    yy, xx = np.mgrid[0:size, 0:size]
    if variant.grain == "stripes":
        mask = (np.sin(xx / 2.5 + np.sin(yy / 9.0) * 2) > 0.3)
    elif variant.grain == "checks":
        mask = ((xx // 8 + yy // 8) % 2) == 0
    elif variant.grain == "planks":
        mask = (yy % 16 < 2) | ((xx + (yy // 16) * 23) % 48 < 2)
    else:
        mask = np.random.default_rng(0).random((size, size)) < 0.18
    base, grain = np.array(variant.desk_rgb) * 255, np.array(variant.grain_rgb) * 255
    pixels = np.where(mask[..., None], grain, base).astype(np.uint8)
    path = Path(tempfile.gettempdir()) / f"gea-playtable-desk-{variant.name}-{variant.grain}.png"
    if not path.exists():
        Image.fromarray(pixels).save(path)
    return path


class PlayTableSim:
    """One pybullet DIRECT client holding the scene of one variant, rebuilt when the variant changes.

    Args:
        render_size: (height, width) of the static camera image.
        renderer: ``"tiny"`` (TinyRenderer, CPU, the default) or ``"egl"`` (the EGL plugin; it
            must be loaded before the scene is built, so it is chosen here, once).
    """

    def __init__(self, render_size: tuple[int, int], renderer: str = "tiny"):
        if renderer not in ("tiny", "egl"):
            raise ValueError(f"renderer must be 'tiny' or 'egl', got {renderer!r}")
        self.client = p.connect(p.DIRECT)
        self.render_size = render_size
        self.renderer = renderer
        self._egl_plugin = -1
        if renderer == "egl":
            import pkgutil

            egl = pkgutil.get_loader("eglRenderer")
            path = egl.get_filename() if egl is not None else "eglRendererPlugin"
            self._egl_plugin = p.loadPlugin(path, "_eglRendererPlugin", physicsClientId=self.client)
            if self._egl_plugin < 0:
                raise RuntimeError("could not load pybullet's EGL renderer plugin")
        self.variant: Variant | None = None
        self.led_on = False
        self._button_was_down = False
        self.target_pos = HOME_EE.copy()
        self.target_rpy = np.zeros(3)  # roll, pitch, yaw relative to pointing down
        self.gripper_closed = False
        h, w = render_size
        self._view = p.computeViewMatrix(CAMERA_EYE, CAMERA_TARGET, [0, 0, 1])
        self._proj = p.computeProjectionMatrixFOV(fov=CAMERA_FOV, aspect=w / h, nearVal=0.05, farVal=4.0)

    # -- building ---------------------------------------------------------------------------
    def build(self, variant: Variant) -> None:
        """Build the scene for ``variant`` from scratch (~0.2 s).

        Every episode rebuilds: pybullet keeps contact caches and solver warm starts across
        teleports, and even ``restoreState`` of a fresh build does not clear them all, so reusing
        a scene made the same seed and actions end differently after other episodes.
        """
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setTimeStep(1.0 / SIM_HZ, physicsClientId=c)
        p.setPhysicsEngineParameter(numSolverIterations=50, physicsClientId=c)
        self.variant = variant
        self.robot = p.loadURDF(
            str(Path(pybullet_data.getDataPath()) / "franka_panda/panda.urdf"),
            useFixedBase=True, physicsClientId=c,
        )
        for finger in FINGERS:
            p.changeDynamics(self.robot, finger, lateralFriction=1.5, spinningFriction=0.05, frictionAnchor=True,
                             physicsClientId=c)
        self._build_static(variant)
        self._build_articulation(variant)
        self.blocks = {color: self._build_block(spec) for color, spec in BLOCKS.items()}

    def _body(self, parts: list[dict[str, Any]], rgba: tuple[float, ...], mass: float = 0.0,
              pos: tuple[float, float, float] = (0, 0, 0)) -> int:
        shapes = self._shapes(parts)
        body = p.createMultiBody(mass, shapes[0], shapes[1], basePosition=pos, physicsClientId=self.client)
        p.changeVisualShape(body, -1, rgbaColor=rgba, physicsClientId=self.client)
        return body

    def _shapes(self, parts: list[dict[str, Any]]) -> tuple[int, int]:
        c = self.client
        kinds = [p.GEOM_BOX] * len(parts)
        halves = [list(part["half"]) for part in parts]
        offsets = [list(part["at"]) for part in parts]
        col = p.createCollisionShapeArray(kinds, halfExtents=halves, collisionFramePositions=offsets,
                                          physicsClientId=c)
        vis = p.createVisualShapeArray(kinds, halfExtents=halves, visualFramePositions=offsets, physicsClientId=c)
        return col, vis

    def _build_static(self, v: Variant) -> None:
        c = self.client
        x0, x1 = TABLE_X
        y0, y1 = TABLE_Y
        self._body([box_between((-1.5, -1.5, FLOOR_Z - 0.02), (2.0, 1.5, FLOOR_Z))], (0.5, 0.5, 0.52, 1))
        self.table = self._body([box_between((x0, y0, -TABLE_THICK), (x1, y1, 0.0))], (*v.desk_rgb, 1.0))
        texture = p.loadTexture(str(desk_texture(v)), physicsClientId=c)
        p.changeVisualShape(self.table, -1, textureUniqueId=texture, rgbaColor=(1, 1, 1, 1), physicsClientId=c)
        legs = [box_between((x, y, FLOOR_Z), (x + 0.05, y + 0.05, -TABLE_THICK))
                for x in (x0 + 0.02, x1 - 0.07) for y in (y0 + 0.02, y1 - 0.07)]
        # The drawer's carcass: walls beside and behind it under the table top.
        dy0, dy1 = v.drawer_y - DRAWER_WIDTH / 2 - 0.012, v.drawer_y + DRAWER_WIDTH / 2 + 0.012
        bottom = DRAWER_FLOOR_Z - 0.02
        carcass = [box_between((DRAWER_FRONT_X + 0.02, dy0 - 0.01, bottom), (x1 - 0.04, dy0, -TABLE_THICK)),
                   box_between((DRAWER_FRONT_X + 0.02, dy1, bottom), (x1 - 0.04, dy1 + 0.01, -TABLE_THICK)),
                   box_between((DRAWER_FRONT_X + DRAWER_DEPTH + 0.04, dy0, bottom), (x1 - 0.04, dy1, -TABLE_THICK))]
        self._body(legs + carcass, tuple(np.array(v.desk_rgb) * 0.8) + (1.0,))
        self._body([box_between((-0.1, -0.1, FLOOR_Z), (0.1, 0.1, -0.002))], (0.3, 0.3, 0.32, 1))  # robot stand
        cy, cx0, cx1 = v.cabinet_y, CABINET_X[0], CABINET_X[1]
        half_w = CABINET_WIDTH / 2
        self.cabinet = self._body([
            box_between((cx0, cy - half_w, 0.0), (cx1, cy + half_w, CABINET_FLOOR_Z)),  # shelf floor
            box_between((cx1 - 0.02, cy - half_w, 0.0), (cx1, cy + half_w, BULB_Z - 0.04)),  # back wall
            # Low side walls: an open hand reaching a block beside them passes over them.
            box_between((cx0, cy - half_w - 0.015, 0.0), (cx1, cy - half_w, 0.06)),
            box_between((cx0, cy + half_w, 0.0), (cx1, cy + half_w + 0.015, 0.06)),
            box_between((DOOR_X - 0.01, cy - half_w - 0.015, 0.0),  # the door's rail
                        (DOOR_X + DOOR_THICK + 0.01, cy + half_w + 0.015, 0.012)),
        ], (0.93, 0.93, 0.9, 1.0))
        bx, by = v.button_xy
        sx, sy = v.switch_xy
        self.fixtures = self._body([
            box_between((bx - 0.035, by - 0.035, 0.0), (bx + 0.035, by + 0.035, 0.012)),  # button housing
            box_between((bx - 0.01, by + 0.045, 0.0), (bx + 0.01, by + 0.065, 0.012)),  # LED socket
            box_between((sx - SWITCH_TRAVEL / 2 - 0.03, sy - 0.025, 0.0),  # switch rail
                        (sx + SWITCH_TRAVEL / 2 + 0.03, sy + 0.025, RAIL_HEIGHT)),
        ], (0.2, 0.2, 0.22, 1.0))

    def _build_articulation(self, v: Variant) -> None:
        c = self.client
        dx, dw, dd = DRAWER_FRONT_X, DRAWER_WIDTH / 2, DRAWER_DEPTH
        top = -TABLE_THICK - 0.008
        drawer_parts = [  # in the drawer link frame: origin at the closed front face centre (y), z = 0
            box_between((0.0, -dw, DRAWER_FLOOR_Z - 0.012), (0.015, dw, top)),  # front
            box_between((0.015, -dw, DRAWER_FLOOR_Z - 0.012), (dd, dw, DRAWER_FLOOR_Z)),  # floor
            box_between((dd - 0.012, -dw, DRAWER_FLOOR_Z), (dd, dw, top - 0.015)),  # back
            box_between((0.015, -dw, DRAWER_FLOOR_Z), (dd, -dw + 0.012, top - 0.015)),  # sides
            box_between((0.015, dw - 0.012, DRAWER_FLOOR_Z), (dd, dw, top - 0.015)),
            box_between((-HANDLE_LEN, -0.01, HANDLE_Z - 0.0125), (0.0, 0.01, HANDLE_Z + 0.0125)),  # fin handle
        ]
        door_parts = [
            box_between((0.0, -DOOR_WIDTH / 2, 0.0), (DOOR_THICK, DOOR_WIDTH / 2, DOOR_HEIGHT)),
            box_between((-0.01, -0.01, DOOR_HEIGHT), (DOOR_THICK + 0.01, 0.01, DOOR_HEIGHT + 0.04)),  # fin
        ]
        # A thin cap: pressed all the way it still clears the housing under it.
        button_parts = [box_between((-BUTTON_HALF, -BUTTON_HALF, -0.008), (BUTTON_HALF, BUTTON_HALF, 0.0))]
        kx, ky, kz = SWITCH_KNOB
        switch_parts = [box_between((-kx, -ky, 0.0), (kx, ky, 2 * kz))]
        links = [
            # (parts, rgba, mass, joint type, axis, joint position in the base frame)
            (drawer_parts, (*np.array(v.desk_rgb) * 0.9, 1.0), 0.5, p.JOINT_PRISMATIC, (-1, 0, 0),
             (dx, v.drawer_y, 0.0)),
            (door_parts, (0.35, 0.5, 0.6, 1.0), 0.3, p.JOINT_PRISMATIC, (0, 1, 0),
             (DOOR_X, v.cabinet_y - DOOR_TRAVEL / 2, CABINET_FLOOR_Z - 0.008)),
            (button_parts, (0.9, 0.15, 0.15, 1.0), 0.02, p.JOINT_PRISMATIC, (0, 0, 1),
             (v.button_xy[0], v.button_xy[1], BUTTON_TOP)),
            (switch_parts, (0.95, 0.75, 0.1, 1.0), 0.05, p.JOINT_PRISMATIC, (1, 0, 0),
             (v.switch_xy[0] - SWITCH_TRAVEL / 2, v.switch_xy[1], RAIL_HEIGHT)),
        ]
        cols, viss, masses, types, axes, positions = [], [], [], [], [], []
        for parts, _, mass, joint, axis, at in links:
            col, vis = self._shapes(parts)
            cols.append(col), viss.append(vis), masses.append(mass)
            types.append(joint), axes.append(axis), positions.append(at)
        # LED and bulb: fixed links without collision; their colour is their state.
        led_vis = p.createVisualShape(p.GEOM_SPHERE, radius=0.013, physicsClientId=c)
        bulb_vis = p.createVisualShape(p.GEOM_SPHERE, radius=0.035, physicsClientId=c)
        for vis, at in ((led_vis, (v.button_xy[0], v.button_xy[1] + 0.055, 0.014)),
                        (bulb_vis, (CABINET_X[1] - 0.01, v.cabinet_y + CABINET_WIDTH / 2 - 0.08, BULB_Z))):
            cols.append(-1), viss.append(vis), masses.append(0.0)
            types.append(p.JOINT_FIXED), axes.append((0, 0, 1)), positions.append(at)
        n = len(cols)
        self.art = p.createMultiBody(
            baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=-1, basePosition=(0, 0, 0),
            linkMasses=masses, linkCollisionShapeIndices=cols, linkVisualShapeIndices=viss,
            linkPositions=positions, linkOrientations=[(0, 0, 0, 1)] * n,
            linkInertialFramePositions=[(0, 0, 0)] * n, linkInertialFrameOrientations=[(0, 0, 0, 1)] * n,
            linkParentIndices=[0] * n, linkJointTypes=types, linkJointAxis=axes, physicsClientId=c,
        )
        for link, (_, rgba, *_rest) in enumerate(links):
            p.changeVisualShape(self.art, link, rgbaColor=rgba, physicsClientId=c)
        limits = {ART_DRAWER: (0.0, DRAWER_TRAVEL), ART_DOOR: (0.0, DOOR_TRAVEL),
                  ART_BUTTON: (-BUTTON_TRAVEL, 0.0), ART_SWITCH: (0.0, SWITCH_TRAVEL)}
        for link, (low, high) in limits.items():
            p.changeDynamics(self.art, link, jointLowerLimit=low, jointUpperLimit=high, jointLimitForce=500,
                             lateralFriction=1.0, physicsClientId=c)
        # Friction in the slides (they stay where they are left); the button is a spring.
        for link, force in ((ART_DRAWER, 3.0), (ART_DOOR, 3.0), (ART_SWITCH, 2.0)):
            p.setJointMotorControl2(self.art, link, p.VELOCITY_CONTROL, targetVelocity=0, force=force,
                                    physicsClientId=c)
        p.setJointMotorControl2(self.art, ART_BUTTON, p.POSITION_CONTROL, targetPosition=0.0, force=4.0,
                                positionGain=0.3, physicsClientId=c)

    def _build_block(self, spec: BlockSpec) -> int:
        c = self.client
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=spec.half, physicsClientId=c)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=spec.half, rgbaColor=spec.rgba, physicsClientId=c)
        body = p.createMultiBody(0.06, col, vis, basePosition=(0.5, 0, 0.1), physicsClientId=c)
        p.changeDynamics(body, -1, lateralFriction=1.2, spinningFriction=0.01, rollingFriction=0.0005,
                         physicsClientId=c)
        return body

    # -- state setters (resets and tests) -----------------------------------------------------
    def set_joint(self, link: int, q: float) -> None:
        p.resetJointState(self.art, link, q, 0.0, physicsClientId=self.client)

    def set_led(self, on: bool) -> None:
        self.led_on = bool(on)
        self._update_lights()

    def set_block(self, color: str, pos: Any, yaw: float = 0.0, quat: Any = None) -> None:
        orn = list(quat) if quat is not None else p.getQuaternionFromEuler([0, 0, yaw])
        p.resetBasePositionAndOrientation(self.blocks[color], list(pos), orn, physicsClientId=self.client)
        p.resetBaseVelocity(self.blocks[color], [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def reset_robot(self, ee_pos: Any = HOME_EE, yaw: float = 0.0, gripper_closed: bool = False,
                    finger: float = GRIPPER_OPEN) -> None:
        """Put the arm at an end-effector pose instantly (IK from the rest pose)."""
        c = self.client
        for joint, q in zip(ARM_JOINTS, REST_POSE, strict=True):
            p.resetJointState(self.robot, joint, q, physicsClientId=c)
        self.target_pos = np.array(ee_pos, dtype=float)
        self.target_rpy = np.array([0.0, 0.0, yaw])
        for _ in range(3):  # IK from the rest pose converges in a few resets
            for joint, q in zip(ARM_JOINTS, self._ik(), strict=True):
                p.resetJointState(self.robot, joint, q, physicsClientId=c)
        for f in FINGERS:
            p.resetJointState(self.robot, f, finger, physicsClientId=c)
        self.gripper_closed = gripper_closed
        self._command()

    def settle(self, steps: int = 30) -> None:
        """Let the scene come to rest under the current commands (after placing things)."""
        for _ in range(steps):
            p.stepSimulation(physicsClientId=self.client)
        self._update_lights()

    # -- control ----------------------------------------------------------------------------
    def target_quat(self) -> list[float]:
        roll, pitch, yaw = self.target_rpy
        return list(p.getQuaternionFromEuler([math.pi + roll, pitch, yaw]))

    def _ik(self) -> list[float]:
        low, high = JOINT_LOW, JOINT_HIGH
        q = p.calculateInverseKinematics(
            self.robot, EE_LINK, self.target_pos.tolist(), self.target_quat(),
            lowerLimits=list(low) + [0.0, 0.0], upperLimits=list(high) + [0.04, 0.04],
            jointRanges=[h - lo for lo, h in zip(low, high, strict=True)] + [0.04, 0.04],
            restPoses=list(REST_POSE) + [0.02, 0.02], maxNumIterations=60, residualThreshold=1e-5,
            physicsClientId=self.client,
        )
        return list(q[:7])

    def _command(self) -> None:
        c = self.client
        p.setJointMotorControlArray(self.robot, ARM_JOINTS, p.POSITION_CONTROL, targetPositions=self._ik(),
                                    forces=[ARM_FORCE] * 7, positionGains=[0.1] * 7, physicsClientId=c)
        finger = 0.0 if self.gripper_closed else GRIPPER_OPEN
        p.setJointMotorControlArray(self.robot, FINGERS, p.POSITION_CONTROL, targetPositions=[finger] * 2,
                                    forces=[GRIPPER_FORCE] * 2, physicsClientId=c)

    def apply_action(self, action: np.ndarray) -> None:
        """One 30 Hz step of a 7-dim relative EE action in [-1, 1] (CALVIN ``rel_actions``)."""
        ee = self.ee_pos()
        target = self.target_pos + action[:3] * POS_SCALE
        # Wind-up guard: when the arm is blocked (pushing a wall), the command stays near it.
        lag = target - ee
        dist = float(np.linalg.norm(lag))
        if dist > MAX_TRACKING_LAG:
            target = ee + lag * (MAX_TRACKING_LAG / dist)
        self.target_pos = np.clip(target, WORKSPACE_LOW, WORKSPACE_HIGH)
        rpy = self.target_rpy + action[3:6] * ORN_SCALE
        rpy[:2] = np.clip(rpy[:2], -TILT_LIMIT, TILT_LIMIT)
        rpy[2] = np.clip(rpy[2], *YAW_LIMITS)
        self.target_rpy = rpy
        self.gripper_closed = bool(action[6] < 0)  # CALVIN: -1 close, 1 open
        self._command()
        for _ in range(SUBSTEPS):
            p.stepSimulation(physicsClientId=self.client)
            self._update_lights()

    def _update_lights(self) -> None:
        down = self.joint(ART_BUTTON) < -0.6 * BUTTON_TRAVEL
        if down and not self._button_was_down:
            self.led_on = not self.led_on  # the LED toggles on each press
        self._button_was_down = down
        c = self.client
        p.changeVisualShape(self.art, ART_LED, rgbaColor=LED_ON if self.led_on else LED_OFF, physicsClientId=c)
        p.changeVisualShape(self.art, ART_BULB, rgbaColor=BULB_ON if self.bulb_on() else BULB_OFF,
                            physicsClientId=c)

    def sync_button(self) -> None:
        """After setting the button joint directly: take its position as the last one seen."""
        self._button_was_down = self.joint(ART_BUTTON) < -0.6 * BUTTON_TRAVEL

    # -- reading the state ------------------------------------------------------------------
    def joint(self, link: int) -> float:
        return float(p.getJointState(self.art, link, physicsClientId=self.client)[0])

    def bulb_on(self) -> bool:
        return self.joint(ART_SWITCH) > SWITCH_TRAVEL / 2

    def ee_pos(self) -> np.ndarray:
        return np.array(p.getLinkState(self.robot, EE_LINK, physicsClientId=self.client)[4])

    def finger_width(self) -> float:
        c = self.client
        return sum(float(p.getJointState(self.robot, f, physicsClientId=c)[0]) for f in FINGERS)

    def block(self, color: str) -> BlockState:
        pos, quat = p.getBasePositionAndOrientation(self.blocks[color], physicsClientId=self.client)
        return BlockState(np.array(pos), np.array(quat))

    def link_frame(self, link: int) -> tuple[np.ndarray, np.ndarray]:
        state = p.getLinkState(self.art, link, physicsClientId=self.client)
        return np.array(state[4]), np.array(state[5])

    def state(self) -> SceneState:
        c = self.client
        p.performCollisionDetection(physicsClientId=c)  # contacts also right after a teleport
        touching, supported = set(), set()
        for color, body in self.blocks.items():
            for contact in p.getContactPoints(bodyA=body, physicsClientId=c):
                (touching if contact[2] == self.robot else supported).add(color)
        return SceneState(
            drawer=self.joint(ART_DRAWER), door=self.joint(ART_DOOR), button=self.joint(ART_BUTTON),
            switch=self.joint(ART_SWITCH), led_on=self.led_on, bulb_on=self.bulb_on(),
            blocks={color: self.block(color) for color in self.blocks},
            touching_robot=frozenset(touching), supported=frozenset(supported), ee_pos=self.ee_pos(),
        )

    # -- rendering --------------------------------------------------------------------------
    def render(self) -> np.ndarray:
        h, w = self.render_size
        renderer = p.ER_BULLET_HARDWARE_OPENGL if self.renderer == "egl" else p.ER_TINY_RENDERER
        _, _, rgba, _, _ = p.getCameraImage(w, h, self._view, self._proj, renderer=renderer, shadow=0,
                                            flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=self.client)
        return np.ascontiguousarray(np.reshape(rgba, (h, w, 4))[:, :, :3], dtype=np.uint8)

    def close(self) -> None:
        if self.client >= 0 and p.isConnected(self.client):
            if self._egl_plugin >= 0:
                p.unloadPlugin(self._egl_plugin, physicsClientId=self.client)
            p.disconnect(self.client)
        self.client = -1
