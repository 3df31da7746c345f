"""Procgen (procgen2, via Shimmy's Gym v0.21 bridge): the 16 games in "easy" mode, 64x64 RGB.

Every episode is one level: the simulator seed is the Procgen level seed, and the game is built
with ``start_level=sim_seed, num_levels=1`` (``reset(seed=...)`` of the Gym bridge does not work;
building a Procgen env costs ~1 ms). Splits follow the standard Procgen generalisation protocol
(Cobbe et al. 2020): train on levels [0, 200), test on levels from the disjoint rest of the
distribution. Actions are the 15 button combinations of Procgen's keyboard, named as text.
The leaderboard scores Procgen by the min-max normalised return (``benchmarks.yaml``); success
is the game's own "level complete" flag. No scripted expert ships (see ``make_expert``).
"""

from __future__ import annotations

import contextlib
import io
import os
import warnings
from typing import Any, Unpack

import numpy as np

from gea_envs._deps import require
from gea_envs.core import (
    EmbodimentSpec,
    EnvOptions,
    ExpertUnavailableError,
    GEAEnv,
    SimStep,
    resize_rgb,
)

# shimmy imports dm_control, which picks GLFW (and warns without a display) unless told otherwise.
os.environ.setdefault("MUJOCO_GL", "egl")
with contextlib.redirect_stderr(io.StringIO()), warnings.catch_warnings():  # "Gym has been unmaintained"
    warnings.simplefilter("ignore")
    require("gym3", "procgen", "Procgen")
    _procgen = require("procgen", "procgen", "Procgen")
    _shimmy = require("shimmy", "procgen", "Procgen (Gymnasium bridge)")
from procgen.gym_registration import make_env  # noqa: E402
from shimmy.openai_gym_compatibility import GymV21CompatibilityV0  # noqa: E402

NATIVE_SIZE = 64  # Procgen's observation; larger render sizes come from its 512x512 frame
DISTRIBUTION_MODE = "easy"

# Procgen's 15 button combinations, in its action order (procgen.env.ProcgenGym3Env.get_combos()):
# the arrow combinations, then the keys D, A, W, S, Q, E. D is the games' fire/throw button;
# the others are extra buttons that most games ignore (they then act as "noop").
COMBOS = (
    ("LEFT", "DOWN"), ("LEFT",), ("LEFT", "UP"), ("DOWN",), (), ("UP",), ("RIGHT", "DOWN"), ("RIGHT",),
    ("RIGHT", "UP"), ("D",), ("A",), ("W",), ("S",), ("Q",), ("E",),
)
TEXT_ACTIONS = (
    "down left", "left", "up left", "down", "noop", "up", "down right", "right", "up right",
    "fire", "button a", "button w", "button s", "button q", "button e",
)

# The games' own episode time limits (steps), used so that invalid actions count against them.
TIMEOUTS = {"maze": 500}
DEFAULT_TIMEOUT = 1000

GAMES = {
    "bigfish": ("BigFish", "eat fish smaller than you to grow and avoid fish bigger than you; "
                "the level is complete once you are big enough."),
    "bossfight": ("BossFight", "dodge the boss's projectiles and shoot it with fire whenever its "
                  "shield is down, until the boss is destroyed."),
    "caveflyer": ("CaveFlyer", "steer the ship through the cave to the exit without touching the "
                  "walls or obstacles; fire to destroy the targets for extra reward."),
    "chaser": ("Chaser", "collect every green orb in the maze while avoiding the enemies; a big "
               "star orb makes the enemies vulnerable for a short while."),
    "climber": ("Climber", "climb up the platforms and collect all the stars while avoiding the "
                "flying monsters."),
    "coinrun": ("CoinRun", "reach the coin at the far right of the level, jumping over saws, "
                "enemies and chasms."),
    "dodgeball": ("Dodgeball", "hit every enemy with a ball (fire throws in the direction you face) "
                  "while dodging theirs and never touching a wall, then reach the unlocked exit."),
    "fruitbot": ("FruitBot", "drive up the level collecting fruit and avoiding every other object; "
                 "fire throws a key to open gates; reach the end of the level."),
    "heist": ("Heist", "collect the coloured keys to open the doors of the same colour and steal "
              "the gem."),
    "jumper": ("Jumper", "jump and double jump through the level to find the carrot while avoiding "
               "the spikes; the compass points to the carrot."),
    "leaper": ("Leaper", "cross the road without being hit by a car, then cross the river by "
               "hopping on logs, to reach the finish line."),
    "maze": ("Maze", "navigate the maze to find the cheese."),
    "miner": ("Miner", "dig through the dirt to collect every diamond without being crushed by "
              "falling boulders, then reach the exit."),
    "ninja": ("Ninja", "jump across the ledges to reach the mushroom while avoiding the bombs; "
              "hold up to jump higher and fire to throw stars that clear bombs."),
    "plunder": ("Plunder", "fire cannonballs at the enemy pirate ships, never at friendly ships, "
                "before the timer runs out; every shot costs time."),
    "starpilot": ("StarPilot", "fly the ship through the level shooting the enemy ships with fire "
                  "and dodging their shots and the obstacles."),
}


def instruction_for(game: str) -> str:
    title, objective = GAMES[game]
    return f"Play {title}: {objective}"


def procgen_spec(task: str, benchmark: str = "procgen") -> EmbodimentSpec:
    return EmbodimentSpec(
        benchmark=benchmark,
        task=task,
        domain="video games",
        embodiment="video game character",
        action_type="text",
        control="discrete",
        text_actions=TEXT_ACTIONS,
        agent_description="the player's character in a procedurally generated 2D video game",
        actions_description=", ".join(TEXT_ACTIONS),
        simulator="Procgen",
        camera="the game screen",
    )


class ProcgenEnv(GEAEnv):
    """One Procgen game ("easy" distribution) on the common interface; one level per episode.

    Args:
        task: game name, e.g. ``"coinrun"``.
        split: ``"train"`` (levels [0, 200)) or ``"test"`` (disjoint levels), from ``benchmarks.yaml``.
        render_size: observation size; 64 is Procgen's native frame, other sizes are resized
            (from the 64x64 frame when smaller, from Procgen's 512x512 render when larger).
    """

    def __init__(self, task: str, *, benchmark: str = "procgen", **options: Unpack[EnvOptions]):
        super().__init__(procgen_spec(task, benchmark), **options)
        if task not in GAMES:
            raise ValueError(f"unknown Procgen game {task!r}; known: {sorted(GAMES)}")
        self.game = task
        self.timeout = TIMEOUTS.get(task, DEFAULT_TIMEOUT)
        self._hires = max(self.render_size) > NATIVE_SIZE
        self.sim: Any = None
        self._frame: np.ndarray | None = None
        self.t = 0

    def _make_sim(self, level: int) -> Any:
        kwargs: dict[str, Any] = {"render_mode": "rgb_array"} if self._hires else {}
        gym_env = make_env(
            env_name=self.game,
            distribution_mode=DISTRIBUTION_MODE,
            start_level=level,
            num_levels=1,
            rand_seed=level,
            **kwargs,
        )
        return GymV21CompatibilityV0(env=gym_env)

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        if self.sim is not None:
            self.sim.close()
        self.sim = self._make_sim(sim_seed)
        self._frame, _ = self.sim.reset()
        self.t = 0
        return instruction_for(self.game)

    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        self._frame, reward, terminated, truncated, info = self.sim.step(int(action))
        self.t += 1
        done = bool(terminated or truncated)
        success = done and bool(info.get("prev_level_complete", 0))
        # Procgen ends an episode at the level's goal, on death, or at the game's time limit.
        timed_out = self.t >= self.timeout and not success
        return SimStep(
            float(reward),
            terminated=done and not timed_out,
            truncated=timed_out,
            success=success,
            info={"level_seed": self.sim_seed},
        )

    def _noop_sim(self) -> bool:
        # Procgen's step counter lives in C++; count invalid steps here against the same limit.
        self.t += 1
        return self.t >= self.timeout

    def _render_sim(self) -> np.ndarray:
        if self._hires:
            frame = self.sim.gym_env.env.env.get_info()[0]["rgb"]  # ProcgenGym3Env's 512x512 render
        else:
            frame = self._frame
        return resize_rgb(np.ascontiguousarray(frame, dtype=np.uint8), self.render_size)

    def make_expert(self) -> Any:
        raise ExpertUnavailableError(
            "Procgen ships no scripted expert. The paper's demonstrations come from a PPO expert "
            "trained per game (Mediratta et al. 2023); the plan here is an SB3 PPO (CnnPolicy, "
            "IMPALA-style settings of Cobbe et al. 2020) expert per game on the train levels, "
            "registered with the leaderboard as an 'sb3:' agent."
        )

    def close(self) -> None:
        if self.sim is not None:
            self.sim.close()
            self.sim = None
