"""Meta-World (metaworld 3.x, MuJoCo): the 45 ML45 training tasks as the paper's MT45.

RGB from the ``corner3`` camera (MuJoCo renders it upside down; rows are flipped), one
instruction per task, 4-dim end-effector delta + gripper actions in [-1, 1]. Splits are
disjoint seed ranges: each seed draws new initial object and goal positions from the task's
reset distribution, so test positions are unseen. An episode ends at the simulator's notion
of success. Expert: metaworld's scripted ``Sawyer*V3Policy``, given the true goal.
"""

from __future__ import annotations

import atexit
import os
import warnings
import weakref
from typing import Any, Unpack

import numpy as np

from gea_envs._deps import require
from gea_envs.core import EmbodimentSpec, EnvOptions, GEAEnv, SimStep, resize_rgb

os.environ.setdefault("MUJOCO_GL", "egl")
require("metaworld", "metaworld", "Meta-World")
from metaworld.env_dict import ALL_V3_ENVIRONMENTS  # noqa: E402
from metaworld.policies import ENV_POLICY_MAP  # noqa: E402

INSTRUCTIONS = {
    "assembly": "put the ring on the peg",
    "basketball": "dunk the basketball into the basket",
    "button-press-topdown": "press the button from the top",
    "button-press-topdown-wall": "press the button from the top behind the wall",
    "button-press": "press the button",
    "button-press-wall": "press the button behind the wall",
    "coffee-button": "press the button on the coffee machine",
    "coffee-pull": "pull the mug away from the coffee machine",
    "coffee-push": "push the mug under the coffee machine",
    "dial-turn": "turn the dial",
    "disassemble": "pick the ring off the peg",
    "door-close": "close the door",
    "door-open": "open the door",
    "drawer-close": "close the drawer",
    "drawer-open": "open the drawer",
    "faucet-open": "turn the faucet on",
    "faucet-close": "turn the faucet off",
    "hammer": "hammer the nail into the wall",
    "handle-press-side": "press the handle down from the side",
    "handle-press": "press the handle down",
    "handle-pull-side": "pull the handle up from the side",
    "handle-pull": "pull the handle up",
    "lever-pull": "pull the lever up",
    "pick-place-wall": "pick up the puck and place it at the goal behind the wall",
    "pick-out-of-hole": "pick the peg out of the hole",
    "push-back": "push the puck back to the goal",
    "pick-place": "pick up the puck and place it at the goal",
    "plate-slide": "slide the plate into the goal",
    "plate-slide-side": "slide the plate into the goal from the side",
    "plate-slide-back": "slide the plate back out of the goal",
    "plate-slide-back-side": "slide the plate back out of the goal from the side",
    "peg-insert-side": "insert the peg into the hole from the side",
    "peg-unplug-side": "unplug the peg from the side",
    "soccer": "kick the ball into the goal",
    "stick-push": "grab the stick and push the box with it",
    "stick-pull": "grab the stick and pull the box with it",
    "push-wall": "push the puck to the goal behind the wall",
    "push": "push the puck to the goal",
    "reach-wall": "reach the goal behind the wall",
    "reach": "reach the goal position",
    "shelf-place": "pick up the block and place it on the shelf",
    "sweep-into": "sweep the puck into the hole",
    "sweep": "sweep the puck off the table",
    "window-open": "open the window",
    "window-close": "close the window",
}


def metaworld_spec(task: str, benchmark: str = "metaworld") -> EmbodimentSpec:
    return EmbodimentSpec(
        benchmark=benchmark,
        task=task,
        domain="static manipulation",
        embodiment="Sawyer arm",
        action_type="continuous",
        control="end-effector delta position + gripper",
        action_dim=4,
        agent_description="a Sawyer robot arm with a two-finger gripper on a table",
        actions_description="4-dim: end-effector delta x, y, z and gripper effort, each in [-1, 1]",
        simulator="Meta-World (MuJoCo)",
        camera="static third-person camera (corner3) over the table",
    )


class MetaWorldEnv(GEAEnv):
    """One Meta-World v3 task on the common interface.

    Args:
        task: task name without version, e.g. ``"drawer-open"``.
        split: ``"train"`` or ``"test"`` (disjoint seed ranges -> unseen object positions).
        render_size: camera image size (rendered natively, no resize).
    """

    def __init__(self, task: str, *, benchmark: str = "metaworld", **options: Unpack[EnvOptions]):
        super().__init__(metaworld_spec(task, benchmark), **options)
        if task not in INSTRUCTIONS:
            raise ValueError(f"Meta-World task {task!r} has no instruction; known: {sorted(INSTRUCTIONS)}")
        height, width = self.render_size
        self.sim = make_metaworld_sim(task, height, width)
        self.raw_obs: np.ndarray | None = None
        self._exit_hook = False

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        self.sim.seed(sim_seed)
        self.raw_obs, _ = self.sim.reset()
        return INSTRUCTIONS[self.embodiment.task]

    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        self.raw_obs, reward, _, truncated, info = self.sim.step(action)
        success = bool(info["success"])
        return SimStep(float(reward), terminated=success, truncated=bool(truncated), success=success)

    def _render_sim(self) -> np.ndarray:
        # Each live env owns an EGL context and Gymnasium's renderer only makes it current when it
        # is created: with several envs in one process, closing one left the others rendering black.
        viewer = self.sim.mujoco_renderer._viewers.get("rgb_array")
        if viewer is not None:
            viewer.make_context_current()
        frame = self.sim.render()[::-1]  # corner cameras come out upside down
        if not self._exit_hook:
            _close_at_exit(self.sim)
            self._exit_hook = True
        return resize_rgb(np.ascontiguousarray(frame), self.render_size)

    def make_expert(self) -> MetaWorldScriptedExpert:
        return MetaWorldScriptedExpert(self)

    def close(self) -> None:
        # Free the EGL context now; left to the garbage collector it errors at exit.
        close_metaworld_sim(self.sim)


def make_metaworld_sim(task: str, height: int, width: int) -> Any:
    """A raw metaworld v3 env that samples a fresh object/goal position at every seeded reset."""
    name = f"{task}-v3"
    if name not in ALL_V3_ENVIRONMENTS:
        raise ValueError(f"unknown Meta-World task {task!r}")
    sim = ALL_V3_ENVIRONMENTS[name](render_mode="rgb_array", camera_name="corner3", width=width, height=height)
    # The goal stays in the state vector so the scripted expert can use it; agents only see RGB.
    sim._partially_observable = False
    del sim.sawyer_observation_space  # cached_property: recompute with the goal observable
    sim._freeze_rand_vec = False
    sim.seeded_rand_vec = True
    sim._set_task_called = True
    # Shadows and MSAA make CPU rendering 4-5x slower for no information the agent needs.
    sim.model.vis.quality.shadowsize = 0
    sim.model.vis.quality.offsamples = 0
    return sim


def close_metaworld_sim(sim: Any) -> None:
    """Close a metaworld sim without disturbing the other live sims' rendering.

    Gymnasium's close frees only the EGL context and leaves the ``MjrContext`` to the garbage
    collector, which then deletes GL buffers by id in whatever context is current (another live
    env's), blanking that env's frames. So free the GL objects in their own context first.
    """
    for viewer in sim.mujoco_renderer._viewers.values():
        if getattr(getattr(viewer, "opengl_context", None), "_context", None):  # not yet freed
            viewer.make_context_current()
            viewer.con.free()
    sim.close()


def _close_at_exit(sim: Any) -> None:
    """Close ``sim`` at exit, before EGL tears down (an EGL context the GC frees then errors).

    Registered after the first render, so that it runs before PyOpenGL's own exit handlers.
    """
    ref = weakref.ref(sim)
    atexit.register(lambda: ref() is not None and close_metaworld_sim(ref()))


class MetaWorldScriptedExpert:
    """metaworld's scripted policy for the task, reading the true simulator state."""

    def __init__(self, env: MetaWorldEnv):
        self.env = env
        self.policy = ENV_POLICY_MAP[f"{env.embodiment.task}-v3"]()

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        if self.env.raw_obs is None:
            raise RuntimeError("reset the env before asking the expert for an action")
        with warnings.catch_warnings():  # "Constant(s) may be too high": it clips, as we do
            warnings.simplefilter("ignore", UserWarning)
            action = self.policy.get_action(self.env.raw_obs)
        return np.clip(action, -1.0, 1.0).astype(np.float32)
