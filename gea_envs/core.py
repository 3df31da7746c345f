"""The one interface every GEA Suite domain, agent and the leaderboard share.

An environment observes ``{"rgb": uint8 HxWx3, "instruction": str}`` and takes either a
*text action* from a declared vocabulary (discrete domains) or a float vector (continuous
domains). Every env carries an :class:`EmbodimentSpec`: the only thing agents and the
leaderboard read about a domain. Every ``info`` has ``"success"`` (bool) and
``"invalid_action"`` (bool).

Domains subclass :class:`GEAEnv` and implement four hooks (``_reset_sim``, ``_step_sim``,
``_render_sim``, ``make_expert``); validation, splits, seeding and the observation live here.

Example:
    >>> import gymnasium as gym, gea_envs
    >>> env = gym.make("gea/BabyAI-GoToRedBall-v0", split="test")
    >>> obs, info = env.reset(seed=0)
    >>> obs["instruction"]
    'go to the red ball'
    >>> obs, reward, terminated, truncated, info = env.step("move forward")
"""

from __future__ import annotations

import string
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal, Protocol, SupportsFloat, TypedDict

import gymnasium as gym
import numpy as np
from gymnasium import spaces

ActionType = Literal["text", "continuous"]
InvalidActionMode = Literal["raise", "noop"]
Action = str | np.ndarray

# Instructions are English prose: letters, digits, punctuation and spaces.
INSTRUCTION_CHARSET = string.ascii_letters + string.digits + string.punctuation + " "
INSTRUCTION_MAX_LENGTH = 1024


class InvalidActionError(ValueError):
    """An action the env cannot execute: outside the text vocabulary, wrong shape or not finite."""


class ExpertUnavailableError(RuntimeError):
    """The domain ships no scripted expert; the message says where experts come from instead."""


@dataclass(frozen=True)
class EmbodimentSpec:
    """What an agent may know about an env: action interface and the paper's prompt fields.

    The prompt fields fill the paper's SFT prompt (appendix "SFT Training Additional Details"):
    ``Agent: <agent_description>. Actions: <actions_description> Simulator: <simulator>
    Camera: <camera>``.
    """

    benchmark: str
    task: str
    domain: str
    embodiment: str
    action_type: ActionType
    control: str
    agent_description: str
    actions_description: str
    simulator: str
    camera: str
    text_actions: tuple[str, ...] = ()
    action_dim: int | None = None
    action_low: float = -1.0
    action_high: float = 1.0

    def __post_init__(self) -> None:
        if self.action_type == "text" and not self.text_actions:
            raise ValueError(f"{self.benchmark}/{self.task}: a text-action spec needs text_actions")
        if self.action_type == "continuous" and not self.action_dim:
            raise ValueError(f"{self.benchmark}/{self.task}: a continuous spec needs action_dim")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EmbodimentSpec:
        data = dict(data)
        data["text_actions"] = tuple(data.get("text_actions", ()))
        return cls(**data)


def normalize_text_action(text: str) -> str:
    """Case- and surrounding-whitespace-insensitive form used to match text actions.

    Quoted text keeps its case (``Type "Kasie"`` -> ``type "Kasie"``): it is what a UI action types.
    """
    head, quote, quoted = text.strip().partition('"')
    return head.lower() + quote + quoted


class TextActionSpace(spaces.Space[str]):
    """A finite vocabulary of natural-language actions.

    ``sample()`` returns a valid action string and ``contains()`` checks membership after
    normalising case and surrounding whitespace, so Gymnasium's checker and random agents work.

    Example:
        >>> space = TextActionSpace(["turn left", "move forward"], seed=0)
        >>> space.contains("  Turn Left ")
        True
        >>> space.index("move forward")
        1
    """

    def __init__(self, actions: Sequence[str], seed: int | np.random.Generator | None = None):
        normalized = [normalize_text_action(a) for a in actions]
        if not normalized or len(set(normalized)) != len(normalized):
            raise ValueError(f"text actions must be non-empty and distinct, got {list(actions)}")
        self.actions: tuple[str, ...] = tuple(normalized)
        self._index = {a: i for i, a in enumerate(self.actions)}
        super().__init__(shape=None, dtype=None, seed=seed)

    @property
    def n(self) -> int:
        return len(self.actions)

    @property
    def is_np_flattenable(self) -> bool:
        return False

    def sample(self, mask: Any = None, probability: Any = None) -> str:
        if mask is not None or probability is not None:
            raise NotImplementedError("TextActionSpace.sample takes no mask or probability")
        return self.actions[int(self.np_random.integers(self.n))]

    def contains(self, x: Any) -> bool:
        return isinstance(x, str) and normalize_text_action(x) in self._index

    def index(self, action: str) -> int:
        """Vocabulary index of ``action``; raises :class:`InvalidActionError` listing the valid ones."""
        if not isinstance(action, str):
            raise InvalidActionError(
                f"expected a text action (str), got {type(action).__name__} {action!r}; "
                f"valid actions: {list(self.actions)}"
            )
        key = normalize_text_action(action)
        if key not in self._index:
            raise InvalidActionError(f"invalid text action {action!r}; valid actions: {list(self.actions)}")
        return self._index[key]

    def parse(self, action: str) -> int:
        """What a text action means to the simulator. Every text action space has ``parse``: here the
        vocabulary index; a grammar of open-ended actions (MiniWoB's ``type "TEXT"``) returns its parse."""
        return self.index(action)

    def __repr__(self) -> str:
        return f"TextActionSpace({list(self.actions)})"

    def __eq__(self, other: Any) -> bool:
        return isinstance(other, TextActionSpace) and other.actions == self.actions

    def to_jsonable(self, sample_n: Sequence[str]) -> list[str]:
        return list(sample_n)

    def from_jsonable(self, sample_n: list[str]) -> list[str]:
        return list(sample_n)


def make_observation_space(height: int, width: int) -> spaces.Dict:
    return spaces.Dict(
        {
            "rgb": spaces.Box(0, 255, shape=(height, width, 3), dtype=np.uint8),
            "instruction": spaces.Text(
                max_length=INSTRUCTION_MAX_LENGTH, min_length=1, charset=INSTRUCTION_CHARSET
            ),
        }
    )


@dataclass(frozen=True)
class SeedRange:
    """The simulator seeds ``[start, stop)`` that make up one split.

    Disjoint ranges give disjoint episodes (new object positions, grid states, levels), so a
    test split is unseen in training by construction. ``reset(seed=s)`` maps to
    ``start + s % size``; ``reset()`` draws from the env's own RNG.
    """

    start: int
    stop: int

    def __post_init__(self) -> None:
        if not 0 <= self.start < self.stop:
            raise ValueError(f"seed range must satisfy 0 <= start < stop, got [{self.start}, {self.stop})")

    @property
    def size(self) -> int:
        return self.stop - self.start

    def sim_seed(self, seed: int | None, rng: np.random.Generator) -> int:
        offset = int(rng.integers(self.size)) if seed is None else seed % self.size
        return self.start + offset

    def overlaps(self, other: SeedRange) -> bool:
        return self.start < other.stop and other.start < self.stop


@dataclass
class SimStep:
    """What a domain's ``_step_sim`` reports for one simulator step."""

    reward: float
    terminated: bool
    truncated: bool
    success: bool
    info: dict[str, Any] = field(default_factory=dict)


class Expert(Protocol):
    """A policy that maps the common observation to an action, in the env's own action format."""

    def act(self, obs: dict[str, Any]) -> Action: ...


def as_render_size(render_size: int | Sequence[int]) -> tuple[int, int]:
    """``128`` -> ``(128, 128)``; ``(h, w)`` stays; anything else is a clear error."""
    size = (render_size, render_size) if isinstance(render_size, (int, np.integer)) else tuple(render_size)
    if len(size) != 2 or not all(isinstance(s, (int, np.integer)) and s > 0 for s in size):
        raise ValueError(f"render_size must be a positive int or (height, width), got {render_size!r}")
    return int(size[0]), int(size[1])


# A split name -> its seed range, as a SeedRange or (as registration passes it) [start, stop].
SplitsArg = Mapping[str, "SeedRange | Sequence[int]"]


def missing_config_error(env_class: type) -> ValueError:
    return ValueError(
        f"{env_class.__name__} needs its benchmark's splits and render_size: make it with "
        f"gym.make('gea/...') (the registration passes them from the benchmarks file), or pass "
        f"splits={{'train': [start, stop], ...}} and render_size=N"
    )


def as_splits(splits: SplitsArg) -> dict[str, SeedRange]:
    """``{"train": [0, 100]}`` (as registration passes them) -> ``{"train": SeedRange(0, 100)}``."""
    return {name: r if isinstance(r, SeedRange) else SeedRange(*r) for name, r in splits.items()}


class EnvOptions(TypedDict, total=False):
    """The keyword arguments every domain env takes and hands on to :class:`GEAEnv` unchanged.

    A domain's constructor declares only what is its own and collects these, so the signature
    (and what registration and ``gym.make(id, split=..., render_size=...)`` may pass) lives here::

        def __init__(self, task: str, *, benchmark: str = "mydomain", **options: Unpack[EnvOptions]):
            super().__init__(my_spec(task, benchmark), **options)
    """

    split: str
    splits: SplitsArg | None
    render_size: int | Sequence[int] | None
    render_mode: str | None
    invalid_action: InvalidActionMode


class GEAEnv(gym.Env[dict[str, Any], Action], ABC):
    """Base class of every domain env: common observation, action validation, splits, success.

    Args:
        spec: the embodiment spec of this benchmark task (the domain builds it from its ``task``
            and ``benchmark``, the two registration kwargs that are not :class:`EnvOptions`).
        split: the split name (``"train"``, ``"test"``, ...), a key of ``splits``.
        splits: the seed ranges of every split (``SeedRange`` or ``[start, stop]``). Gymnasium
            registration passes the benchmark's from its benchmarks file (``gym.make`` needs
            nothing more); constructing a domain class directly means passing them.
        render_size: observation image size, an int or ``(height, width)``; registration passes
            the benchmark's ``render_size``.
        render_mode: only ``"rgb_array"`` (or ``None``); ``render()`` returns the observation image.
        invalid_action: ``"raise"`` raises :class:`InvalidActionError` on a text action outside
            the vocabulary; ``"noop"`` leaves the simulator untouched for that step (it still
            counts against the time limit) and sets ``info["invalid_action"] = True``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        spec: EmbodimentSpec,
        *,
        split: str = "train",
        splits: SplitsArg | None = None,
        render_size: int | Sequence[int] | None = None,
        render_mode: str | None = None,
        invalid_action: InvalidActionMode = "raise",
    ):
        if splits is None or render_size is None:
            raise missing_config_error(type(self))
        splits = as_splits(splits)
        if split not in splits:
            raise ValueError(f"unknown split {split!r} for {spec.benchmark}; known splits: {sorted(splits)}")
        if invalid_action not in ("raise", "noop"):
            raise ValueError(f"invalid_action must be 'raise' or 'noop', got {invalid_action!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.embodiment = spec
        self.split = split
        self.splits = splits
        self.seed_range = splits[split]
        self.render_size = as_render_size(render_size)
        self.render_mode = render_mode
        self.invalid_action = invalid_action
        self.observation_space = make_observation_space(*self.render_size)
        self.action_space: spaces.Space[Any]
        if spec.action_type == "text":
            self.action_space = TextActionSpace(spec.text_actions)
        else:
            self.action_space = spaces.Box(
                spec.action_low, spec.action_high, shape=(spec.action_dim,), dtype=np.float32
            )
        self.episode_id = -1
        self.sim_seed: int | None = None
        self._instruction = ""
        self._rgb: np.ndarray | None = None
        self._success = False

    # -- domain hooks -------------------------------------------------------------------------
    @abstractmethod
    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        """Reset the simulator deterministically from ``sim_seed``; return the instruction."""

    @abstractmethod
    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        """Step with a vocabulary index (text domains) or a validated float32 vector."""

    @abstractmethod
    def _render_sim(self) -> np.ndarray:
        """The current frame as uint8 ``render_size + (3,)``."""

    def _noop_sim(self) -> bool:
        """An invalid action under ``invalid_action="noop"``: the simulator stays put, but the step
        counts. Domains whose time limit lives in the simulator advance it here; return truncated."""
        return False

    def make_expert(self) -> Expert:
        raise ExpertUnavailableError(f"{self.embodiment.benchmark} ships no scripted expert")

    def privileged_state(self) -> np.ndarray:
        """The simulator's low-dimensional state (flat float32), for privileged experts only.

        Not part of the observation: leaderboard agents see RGB + instruction. It exists so that
        an RL expert can be trained on state (minutes instead of hours from pixels on a CPU) and
        then label pixel episodes, where a domain has no scripted expert (dm-control).
        """
        raise ExpertUnavailableError(f"{self.embodiment.benchmark} exposes no privileged state")

    # -- Gymnasium API ------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        # Before Gymnasium's own seeding, which raises its error.Error first for a negative seed.
        if seed is not None and seed < 0:
            raise ValueError(f"seed must be non-negative, got {seed}")
        super().reset(seed=seed)
        self.sim_seed = self.seed_range.sim_seed(seed, self.np_random)
        self._instruction = self._reset_sim(self.sim_seed, options)
        self.episode_id += 1
        self._success = False
        obs = self._observe()
        return obs, {"success": False, "invalid_action": False, "sim_seed": self.sim_seed}

    def step(self, action: Action) -> tuple[dict[str, Any], SupportsFloat, bool, bool, dict[str, Any]]:
        if self._rgb is None:
            raise RuntimeError("call reset() before step()")
        try:
            sim_action = self._validate(action)
        except InvalidActionError:
            if self.invalid_action == "raise" or self.embodiment.action_type != "text":
                raise
            obs = {"rgb": self._rgb.copy(), "instruction": self._instruction}
            truncated = self._noop_sim()
            return obs, 0.0, False, truncated, {"success": self._success, "invalid_action": True}
        result = self._step_sim(sim_action)
        self._success = bool(result.success)
        info = {**result.info, "success": self._success, "invalid_action": False}
        return self._observe(), float(result.reward), bool(result.terminated), bool(result.truncated), info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode='rgb_array'")
            return None
        return None if self._rgb is None else self._rgb.copy()

    # -- helpers ------------------------------------------------------------------------------
    def _validate(self, action: Action) -> Any:
        if self.embodiment.action_type == "text":
            return self.action_space.parse(action)  # type: ignore[attr-defined]
        return self._validate_vector(action)

    def _validate_vector(self, action: Any) -> np.ndarray:
        dim = self.embodiment.action_dim
        try:
            vector = np.asarray(action, dtype=np.float32)
        except (TypeError, ValueError) as err:
            raise InvalidActionError(
                f"{self.embodiment.benchmark} takes a float vector of shape ({dim},), got {action!r}"
            ) from err
        if vector.shape != (dim,):
            raise InvalidActionError(
                f"{self.embodiment.benchmark} takes a float vector of shape ({dim},), got shape {vector.shape}"
            )
        if not np.all(np.isfinite(vector)):
            raise InvalidActionError(f"action must be finite (no NaN/inf), got {vector.tolist()}")
        # Agents with Gaussian heads overshoot the bounds; clipping is what the simulators do too.
        return np.clip(vector, self.embodiment.action_low, self.embodiment.action_high)

    def _observe(self) -> dict[str, Any]:
        rgb = self._render_sim()
        expected = self.render_size + (3,)
        if rgb.shape != expected or rgb.dtype != np.uint8:
            raise RuntimeError(f"domain rendered {rgb.shape} {rgb.dtype}, expected {expected} uint8")
        self._rgb = rgb
        return {"rgb": rgb.copy(), "instruction": self._instruction}


def make_expert(env: gym.Env) -> Expert:
    """The scripted expert of ``env``'s domain: ``expert.act(obs)`` gives an action in the env's format.

    Raises :class:`ExpertUnavailableError` where the domain has none (the message says what to
    use instead). The expert follows the env across resets.
    """
    base = env.unwrapped
    if not isinstance(base, GEAEnv):
        raise TypeError(f"make_expert needs a gea_envs env, got {type(base).__name__}")
    return base.make_expert()


def privileged_state(env: gym.Env) -> np.ndarray:
    """:meth:`GEAEnv.privileged_state` of a (possibly wrapped) gea env."""
    base = env.unwrapped
    if not isinstance(base, GEAEnv):
        raise TypeError(f"privileged_state needs a gea_envs env, got {type(base).__name__}")
    return base.privileged_state()


def spec_of(env: gym.Env) -> EmbodimentSpec:
    """The :class:`EmbodimentSpec` of a (possibly wrapped) gea env."""
    base = env.unwrapped
    if not isinstance(base, GEAEnv):
        raise TypeError(f"spec_of needs a gea_envs env, got {type(base).__name__}")
    return base.embodiment


def resize_rgb(frame: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize an HxWx3 uint8 frame to ``(height, width)`` (area-averaging when shrinking)."""
    if frame.shape[:2] == size:
        return frame
    from PIL import Image

    image = Image.fromarray(frame).resize((size[1], size[0]), Image.Resampling.BILINEAR, reducing_gap=2.0)
    return np.asarray(image, dtype=np.uint8)
