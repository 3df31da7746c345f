"""Third-party agents for leaderboard tests, loaded as ``--agent fixture_agents:NAME`` (a top-level
module on the test path, as a user's own ``my_agent.py`` would be)."""

from __future__ import annotations

from typing import Any

INVALID = "dance"  # in no vocabulary: the env's invalid text action


class EveryOtherInvalid:
    """For the fixture domain: an invalid text action on each episode's 1st, 3rd, 5th, ... step,
    and the side named in the instruction ("go left" -> "left") on the 2nd, 4th, ... step."""

    def __init__(self) -> None:
        self.steps: dict[int, int] = {}

    def reset(self, slot: int, spec: Any, env: Any, seed: int) -> None:
        self.steps[slot] = 0

    def act(self, observations: list[dict[str, Any]], slots: list[int]) -> list[str]:
        actions = []
        for obs, slot in zip(observations, slots, strict=True):
            self.steps[slot] += 1
            actions.append(INVALID if self.steps[slot] % 2 == 1 else obs["instruction"].split()[-1])
        return actions


class Sided:
    """For the fixture domain: always the same side, chosen by an option (``--agent-args side=right``);
    ``patience`` and ``loud`` exist to test typed options (they change nothing)."""

    def __init__(self, side: str = "left", patience: int = 1, loud: bool = False) -> None:
        if side not in ("left", "right"):
            raise ValueError(f"side must be left or right, got {side!r}")
        self.side, self.patience, self.loud = side, patience, loud

    def reset(self, slot: int, spec: Any, env: Any, seed: int) -> None:
        pass

    def act(self, observations: list[dict[str, Any]], slots: list[int]) -> list[str]:
        return [self.side for _ in slots]
