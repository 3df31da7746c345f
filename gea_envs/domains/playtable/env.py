"""``PlayTableEnv``: one PlayTable task on the common interface."""

from __future__ import annotations

from typing import Any, Unpack

import numpy as np

from gea_envs.core import EmbodimentSpec, EnvOptions, GEAEnv, SeedRange, SimStep
from gea_envs.domains.playtable import scene as sc
from gea_envs.domains.playtable.expert import PlayTableExpert
from gea_envs.domains.playtable.scene import BLOCKS, VARIANTS, PlayTableSim, SceneState, Variant
from gea_envs.domains.playtable.tasks import TASKS, Layout, Task, sample_layout, success

TRAIN_VARIANTS = ("A", "B", "C")
TEST_VARIANT = "D"


def playtable_spec(task: str, benchmark: str = "playtable") -> EmbodimentSpec:
    return EmbodimentSpec(
        benchmark=benchmark,
        task=task,
        domain="static manipulation",
        embodiment="Franka Panda arm",
        action_type="continuous",
        control="relative end-effector position and orientation + gripper",
        action_dim=7,
        agent_description="a Franka Panda robot arm with a two-finger gripper at a desk with a drawer, "
        "a sliding door, a button, a switch and three blocks",
        actions_description="7-dim: end-effector delta x, y, z (x 0.02 m), delta roll, pitch, yaw "
        "(x 0.05 rad), gripper (-1 close, 1 open), each in [-1, 1]",
        simulator="PlayTable, CALVIN-style (pybullet)",
        camera="static third-person camera in front of the desk",
    )


def scene_variant(sim_seed: int, test_seeds: SeedRange) -> Variant:
    """The scene of a simulator seed: D for the test split's seeds, else A, B, C in turn (seed mod 3)."""
    if test_seeds.start <= sim_seed < test_seeds.stop:
        return VARIANTS[TEST_VARIANT]
    return VARIANTS[TRAIN_VARIANTS[sim_seed % len(TRAIN_VARIANTS)]]


class PlayTableEnv(GEAEnv):
    """One PlayTable task (CALVIN-style desk in pybullet) on the common interface.

    Args:
        task: task name, e.g. ``"open-drawer"`` (``gea_envs.list_tasks("playtable")``).
        split: ``"train"`` (scenes A, B, C and the training phrasings) or ``"test"`` (scene D and
            unseen phrasings): CALVIN's ABC -> D.
        render_size: camera image size (rendered natively); default 200 as the paper.
        renderer: ``"tiny"`` (TinyRenderer, CPU) or ``"egl"`` (pybullet's EGL plugin).
    """

    def __init__(
        self, task: str, *, benchmark: str = "playtable", renderer: str = "tiny", **options: Unpack[EnvOptions]
    ):
        super().__init__(playtable_spec(task, benchmark), **options)
        if task not in TASKS:
            raise ValueError(f"PlayTable task {task!r} is not defined; known: {sorted(TASKS)}")
        # The variant and the phrasings follow the seed: a test-split seed is scene D, unseen words.
        self._test_seeds = self.splits["test"]
        self.task: Task = TASKS[task]
        self.sim = PlayTableSim(self.render_size, renderer)
        self.variant: Variant = VARIANTS[TRAIN_VARIANTS[0]]
        self.start_state: SceneState | None = None
        self.held: str | None = None

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        rng = np.random.default_rng(sim_seed)
        self.variant = scene_variant(sim_seed, self._test_seeds)
        self.sim.build(self.variant)
        self._apply_layout(sample_layout(self.task, self.variant, rng))
        self.start_state = self.sim.state()
        is_test = self.variant.name == TEST_VARIANT
        phrasings = self.task.phrasings(test=is_test)
        return str(phrasings[int(rng.integers(len(phrasings)))])

    def _apply_layout(self, layout: Layout) -> None:
        sim = self.sim
        sim.set_joint(sc.ART_DRAWER, layout.drawer)
        sim.set_joint(sc.ART_DOOR, layout.door)
        sim.set_joint(sc.ART_SWITCH, layout.switch)
        sim.set_joint(sc.ART_BUTTON, 0.0)
        sim.sync_button()
        sim.set_led(layout.led_on)
        self.held = layout.held
        assert set(layout.blocks) | {layout.held} >= set(BLOCKS), "every block is placed or held"
        for color, (x, y, z, yaw) in layout.blocks.items():
            sim.set_block(color, (x, y, z), yaw)
        if layout.held is None:
            sim.reset_robot(sc.HOME_EE)
            sim.settle(20)
            return
        # A place task starts with the block in the closed gripper, as CALVIN's chain leaves it.
        ee = sc.HOME_EE + np.array([0.0, 0.0, -0.08])
        half = BLOCKS[layout.held].half[1]
        sim.reset_robot(ee, yaw=layout.gripper_yaw, gripper_closed=True, finger=half + 0.002)
        sim.set_block(layout.held, ee, layout.gripper_yaw)
        sim.settle(40)

    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        assert self.start_state is not None and isinstance(action, np.ndarray)
        self.sim.apply_action(action)
        solved = self.task_success()
        return SimStep(float(solved), terminated=solved, truncated=False, success=solved)

    def task_success(self) -> bool:
        """The task's predicate on the current state against the episode's start state."""
        if self.start_state is None:
            raise RuntimeError("reset the env first")
        return success(self.task, self.start_state, self.sim.state(), self.variant)

    def _render_sim(self) -> np.ndarray:
        return self.sim.render()

    def make_expert(self) -> PlayTableExpert:
        return PlayTableExpert(self)

    def close(self) -> None:
        self.sim.close()
