"""PlayTable (CALVIN-style): a pybullet re-creation of CALVIN's desk; not CALVIN itself.

A Franka Panda (``pybullet_data``) at a desk with a drawer, a sliding door on a shelf, a button
that toggles an LED, a switch that lights a bulb and three blocks (red, blue, pink); CALVIN's 34
language tasks; four scenes A-D that differ in the desk's texture and in where the parts and the
blocks are. Train split = scenes A, B, C with the training phrasings; test split = scene D with
unseen phrasings (CALVIN's ABC -> D). Actions are CALVIN's ``rel_actions``: 7-dim relative
end-effector position (x 0.02 m), orientation (x 0.05 rad) and gripper (-1 close, 1 open).
Rendering: a static third-person camera, TinyRenderer by default, ``renderer="egl"`` for the
EGL plugin. Expert: per-task waypoint controllers on the true state (``expert.py``).
See docs/playtable.md.
"""

from gea_envs.domains.playtable.env import PlayTableEnv, playtable_spec, scene_variant
from gea_envs.domains.playtable.scene import VARIANTS, PlayTableSim
from gea_envs.domains.playtable.tasks import TASKS

__all__ = ["TASKS", "VARIANTS", "PlayTableEnv", "PlayTableSim", "playtable_spec", "scene_variant"]
