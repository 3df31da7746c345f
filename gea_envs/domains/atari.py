"""Atari 2600 (ale-py): the paper's 44 games, in the Dopamine / DQN-replay setting.

Settings (the ``{Game}NoFrameskip`` ALE version that Dopamine wraps, as the paper evaluates):
the minimal action set of each game; sticky actions with ``repeat_action_probability=0.25``
(Dopamine's default, applied by the ALE per emulator frame); an agent step repeats the action for
4 frames and observes the pixel-wise max of the last two (Dopamine's ``AtariPreprocessing``); no
episode end on life loss, no random no-op starts, unclipped rewards; episodes are capped at
108,000 frames (27,000 agent steps, Dopamine's ``max_steps_per_episode``). Frames are RGB,
resized from 210x160.

Atari is evaluated in distribution (the paper: "in-distribution performance"): the splits are
disjoint ALE seed ranges, which only change the sticky-action randomness; there is no zero-shot
split. The leaderboard scores Atari by the human-normalised return (``abs_human``); success is
the return reaching the human reference score. No scripted expert (see ``make_expert``).
"""

from __future__ import annotations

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

gym = require("gymnasium", "atari", "Atari")
ale_py = require("ale_py", "atari", "Atari (Arcade Learning Environment)")
gym.register_envs(ale_py)

FRAME_SKIP = 4
STICKY_ACTION_PROBABILITY = 0.25
MAX_FRAMES_PER_EPISODE = 108_000  # = 27,000 agent steps, Dopamine's cap

# One objective per game of the paper's Atari breakdown table.
GAMES = {
    "Alien": "walk the corridors of the ship destroying the alien eggs while avoiding the aliens; "
    "fire the flamethrower to scare them off.",
    "Amidar": "move along the grid painting its edges and filling boxes while avoiding the warriors.",
    "Assault": "shoot the attacking saucers from your cannon without letting the cannon overheat.",
    "Asterix": "move between the rows to collect the objects while avoiding the lyres.",
    "Atlantis": "fire the three gun posts to defend Atlantis from the attacking ships.",
    "BankHeist": "drive through the city maze robbing banks and dropping dynamite on the police cars "
    "without running out of fuel.",
    "BattleZone": "drive the tank and shoot the enemy tanks, saucers and fighters before they hit you.",
    "BeamRider": "move between the beams and shoot the enemy saucers and ships.",
    "Boxing": "punch your opponent in the ring more often than it punches you.",
    "Breakout": "move the paddle to bounce the ball and break all the bricks without missing the ball.",
    "Centipede": "shoot the centipede segments, spiders and fleas before they reach you.",
    "ChopperCommand": "fly the helicopter to protect the truck convoy by shooting enemy planes and "
    "helicopters.",
    "CrazyClimber": "climb to the top of the skyscraper, avoiding closing windows and falling objects.",
    "DemonAttack": "shoot the demons attacking from above while dodging their shots.",
    "DoubleDunk": "play two-on-two basketball and score more baskets than the opponents.",
    "Enduro": "race the car through day and night, passing as many cars as possible.",
    "FishingDerby": "hook fish and reel them in faster than your opponent while avoiding the shark.",
    "Freeway": "guide the chicken across the busy highway as many times as possible.",
    "Frostbite": "jump across the ice floes to build an igloo and enter it, avoiding hazards.",
    "Gopher": "protect the carrots from the gopher by filling its holes and bonking it with the shovel.",
    "Gravitar": "pilot the ship through the planets' gravity, destroying bunkers and collecting fuel.",
    "Hero": "descend the mine shaft with the helicopter backpack to rescue the trapped miners.",
    "IceHockey": "play two-on-two ice hockey and score more goals than the opponents.",
    "Jamesbond": "drive the multi-purpose vehicle through the missions, dodging and shooting enemies.",
    "Kangaroo": "climb the ladders and platforms to rescue the baby kangaroo, punching the monkeys.",
    "Krull": "ride through the quest to rescue the princess, fighting the slayers.",
    "KungFuMaster": "fight through the temple floors with kicks and punches to rescue the princess.",
    "MsPacman": "eat all the dots in the maze while avoiding the ghosts; power pills make the ghosts "
    "edible.",
    "NameThisGame": "protect the treasure from the octopus tentacles and the shark while taking air "
    "from the boat.",
    "Phoenix": "shoot the alien birds and the mothership while dodging their attacks.",
    "Pong": "move the paddle to return the ball and score 21 points before the opponent.",
    "Qbert": "hop on the cubes of the pyramid to change their colour while avoiding the enemies.",
    "Riverraid": "fly up the river shooting enemies and bridges, refuelling at the fuel depots.",
    "RoadRunner": "run down the road from Wile E. Coyote, eating seeds and avoiding trucks.",
    "Robotank": "command the tank to destroy the enemy tank squadrons.",
    "Seaquest": "pilot the submarine to shoot sharks and subs and rescue divers, surfacing for air.",
    "SpaceInvaders": "shoot the rows of descending invaders before they reach the ground.",
    "StarGunner": "fly the ship and shoot the enemy ships while avoiding their bombs.",
    "TimePilot": "fly the plane through the eras shooting enemy aircraft.",
    "UpNDown": "drive the buggy along the road, jumping on enemy cars and collecting the flags.",
    "VideoPinball": "use the flippers to keep the ball in play and hit targets for points.",
    "WizardOfWor": "hunt the monsters in the dungeon maze and shoot them before they shoot you.",
    "YarsRevenge": "eat through the shield and fire the Zorlon Cannon at the Qotile.",
    "Zaxxon": "fly the ship through the fortress shooting enemies and avoiding walls.",
}

_WORDS = ("NOOP", "FIRE", "UP", "DOWN", "LEFT", "RIGHT")


def action_text(meaning: str) -> str:
    """ALE action meaning -> text action: ``"UPRIGHTFIRE"`` -> ``"up right fire"``."""
    words, rest = [], meaning
    while rest:
        word = next((w for w in _WORDS if rest.startswith(w)), None)
        if word is None:
            raise ValueError(f"cannot parse ALE action meaning {meaning!r}")
        words.append(word.lower())
        rest = rest[len(word) :]
    return " ".join(words)


def instruction_for(game: str) -> str:
    return f"Play {game}: {GAMES[game]}"


def make_ale_sim(game: str) -> Any:
    """The raw ALE env: no frame skip (done here, with max-pooling), sticky actions, 108k-frame cap."""
    return gym.make(
        f"ALE/{game}-v5",
        frameskip=1,
        repeat_action_probability=STICKY_ACTION_PROBABILITY,
        full_action_space=False,
        max_num_frames_per_episode=MAX_FRAMES_PER_EPISODE,
    ).unwrapped


def atari_spec(task: str, text_actions: tuple[str, ...], benchmark: str = "atari") -> EmbodimentSpec:
    return EmbodimentSpec(
        benchmark=benchmark,
        task=task,
        domain="video games",
        embodiment="Atari 2600 joystick",
        action_type="text",
        control="discrete",
        text_actions=text_actions,
        agent_description="the player of an Atari 2600 game, using the joystick and its fire button",
        actions_description=", ".join(text_actions),
        simulator="Arcade Learning Environment (Atari 2600)",
        camera="the game screen",
    )


class AtariEnv(GEAEnv):
    """One Atari game on the common interface (Dopamine settings, see the module docstring).

    Args:
        task: game name as in the paper's table, e.g. ``"Pong"`` or ``"MsPacman"``.
        split: ``"train"`` or ``"test"``: disjoint ALE seed ranges (sticky-action randomness only).
        render_size: observation size; the 210x160 screen is resized to it.
        success_return: the return that counts as success (the human reference score; registration
            passes it from the benchmarks file; ``None``: no episode succeeds).
    """

    def __init__(
        self,
        task: str,
        *,
        benchmark: str = "atari",
        success_return: float | None = None,
        **options: Unpack[EnvOptions],
    ):
        if task not in GAMES:
            raise ValueError(f"unknown Atari game {task!r}; known: {sorted(GAMES)}")
        self.sim = make_ale_sim(task)
        self.ale = self.sim.ale
        self.action_set = list(self.sim._action_set)
        text_actions = tuple(action_text(m) for m in self.sim.get_action_meanings())
        super().__init__(atari_spec(task, text_actions, benchmark), **options)
        self.human_score = success_return  # the human reference return (registration passes it)
        self.episode_return = 0.0
        h, w = self.ale.getScreenDims()
        self._screens = np.zeros((2, h, w, 3), dtype=np.uint8)

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        self.sim.reset(seed=sim_seed)  # seeds the ALE (sticky actions) and reloads the ROM
        self.ale.getScreenRGB(self._screens[0])
        self._screens[1] = self._screens[0]
        self.episode_return = 0.0
        return instruction_for(self.embodiment.task)

    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        ale_action = self.action_set[int(action)]
        reward = 0.0
        for frame in range(FRAME_SKIP):
            reward += self.ale.act(ale_action)
            if frame >= FRAME_SKIP - 2:
                self.ale.getScreenRGB(self._screens[frame - (FRAME_SKIP - 2)])
            if self.ale.game_over():
                if frame < FRAME_SKIP - 1:  # ended early: the last screen stands for both
                    self.ale.getScreenRGB(self._screens[0])
                    self._screens[1] = self._screens[0]
                break
        self.episode_return += reward
        terminated = bool(self.ale.game_over(with_truncation=False))
        truncated = bool(self.ale.game_truncated()) and not terminated
        success = self.human_score is not None and self.episode_return >= self.human_score
        return SimStep(reward, terminated, truncated, success=success, info={"lives": int(self.ale.lives())})

    def _render_sim(self) -> np.ndarray:
        frame = np.maximum(self._screens[0], self._screens[1])  # Dopamine's max-pool over 2 frames
        return resize_rgb(frame, self.render_size)

    def make_expert(self) -> Any:
        raise ExpertUnavailableError(
            "Atari ships no scripted expert. The paper's demonstrations are the top 10% (by return) "
            "of the DQN replay dataset (Agarwal et al. 2020); the plan here is an SB3 DQN/PPO "
            "(CnnPolicy, Atari wrappers) expert per game, registered with the leaderboard as an "
            "'sb3:' agent."
        )

    def close(self) -> None:
        self.sim.close()
