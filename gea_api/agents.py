"""The agent protocol, the agent registry, and the agents that need nothing but the envs.

An agent acts on the common observation (``{"rgb", "instruction"}``) of a batch of envs that run
in lockstep in one worker. Before each episode the runner calls ``reset(slot, spec, env, seed)``
for the slot that starts it; then ``act(observations, slots)`` returns one action per slot, in
the env's own format (a text action or a float vector). Agents must read only the
:class:`~gea_envs.EmbodimentSpec`; the ``env`` handle exists for privileged agents (the scripted
experts, policies trained on the simulator state), which say so with a ``privileged = True``
attribute: the run manifest records it and the report marks their rows "privileged".

Agents are named by ``--agent NAME`` and configured by ``--agent-args key=value,...``
(:mod:`gea_api.agent_args`); ``NAME`` is one of:

- ``expert``: the domain's scripted expert (``gea_envs.make_expert``)
- ``random``: uniform over the text vocabulary, or uniform in the action box
- ``module.path:Factory``: a third-party agent; ``Factory(**options)`` returns an object with
  ``reset`` and ``act``, its options read from its signature. A top-level module
  (``my_agent:Agent``) is found in the current directory, as ``python -m`` finds it
- ``sb3`` (``path=DIR,sample=BOOL``): a Stable-Baselines3 policy trained by ``gea-baselines train``
- ``gea`` (``path=PATH,temperature=FLOAT``): a GEA checkpoint trained by ``gea-sft``
- ``bc`` (``path=PATH,sample=BOOL``): a behaviour-cloning policy trained by ``gea-bc``
- any scheme of the ``gea_suite.agents`` entry-point group (``sb3``, ``gea`` and ``bc`` are
  declared there too, in pyproject): ``NAME = "module:Factory"``; its
  ``gea_suite.agent_descriptions`` entry ``NAME = "module:function"`` gives the training budget
- schemes registered in-process with :func:`register_agent`

The older one-string spellings still work: ``sb3:DIR,sample``, ``gea:PATH,temperature=0.7``,
``bc:babyai,sample``, ``module:Factory=ARG``.

Example:
    >>> agent = make_agent("random")
    >>> ref = resolve_agent("sb3", "path=babyai-GoToRedBallNoDists-ppo,sample=true")
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any, NoReturn, Protocol

import gymnasium as gym
import numpy as np

from gea_api.agent_args import (
    LEGACY_SCHEMES,
    AgentArgsError,
    AgentParam,
    OptionValue,
    UnknownAgentError,
    format_args,
    parse_kv,
    signature_params,
    validate,
)
from gea_envs import EmbodimentSpec, make_expert
from gea_envs._deps import missing_extra
from gea_envs.benchmarks import suggest
from gea_envs.core import Action, Expert

__all__ = [
    "Agent", "AgentArgsError", "AgentFactory", "AgentRef", "ExpertAgent", "RandomAgent", "UnknownAgentError",
    "describe_agent", "is_privileged", "known_agents", "make_agent", "register_agent", "resolve_agent",
]


class Agent(Protocol):
    """What the runner calls. An agent that reads the live simulator through ``env`` also sets
    the class attribute ``privileged = True`` (read with :func:`is_privileged`; absent: False)."""

    def reset(self, slot: int, spec: EmbodimentSpec, env: gym.Env, seed: int) -> None: ...

    def act(self, observations: Sequence[dict[str, Any]], slots: Sequence[int]) -> list[Action]: ...


def is_privileged(agent: object) -> bool:
    """Whether ``agent`` declares that it reads the simulator (its ``privileged`` attribute)."""
    return bool(getattr(agent, "privileged", False))


AgentFactory = Callable[..., Agent]
_REGISTRY: dict[str, AgentFactory] = {}
# Schemes that live in other packages are entry points, imported only when named (their
# dependencies, e.g. torch and stable-baselines3, are optional extras). Adding one is a line in
# pyproject's [project.entry-points."gea_suite.agents"] (then `pip install -e .` re-reads it).
AGENTS_GROUP = "gea_suite.agents"
DESCRIPTIONS_GROUP = "gea_suite.agent_descriptions"  # what each scheme was trained on, in words


def _entry_points(group: str) -> dict[str, metadata.EntryPoint]:
    """Every installed distribution's entry points of ``group`` (first on sys.path wins a name).

    Not ``metadata.entry_points(group=...)``: it keeps one distribution per name, and a stale
    ``gea_suite.egg-info`` in a checkout (on sys.path under ``python -m``) would hide the
    installed metadata that declares the built-in schemes.
    """
    found: dict[str, metadata.EntryPoint] = {}
    for dist in metadata.distributions():
        for ep in dist.entry_points:
            if ep.group == group:
                found.setdefault(ep.name, ep)
    return found


def register_agent(name: str) -> Callable[[AgentFactory], AgentFactory]:
    """Register ``factory`` under ``name``; ``--agent name --agent-args k=v`` builds ``factory(k=v)``
    (a factory whose one parameter is ``arg`` gets the old spelling's string: ``--agent name:ARG``)."""

    def decorator(factory: AgentFactory) -> AgentFactory:
        _REGISTRY[name] = factory
        return factory

    return decorator


def known_agents() -> list[str]:
    return sorted(set(_REGISTRY) | set(_entry_points(AGENTS_GROUP)))


SPEC_ARGS = " --agent-args "


@dataclass
class AgentRef:
    """An agent named and configured: what a run records (its resume identity) and its workers
    rebuild. ``args`` are the options typed, without those equal to their default."""

    name: str  # a scheme ("sb3") or a third-party "module:Factory"
    args: dict[str, OptionValue] = field(default_factory=dict)

    @property
    def spec(self) -> str:
        """The agent in the option syntax, ``sb3 --agent-args path=x,sample=true``: the resume
        identity, and a spec :func:`make_agent` builds (the runner sends it to its workers). A
        scheme whose factory takes one string keeps the old spelling, ``scheme:ARG`` (ARG may hold
        commas)."""
        if ":" not in self.name and list(self.args) == ["arg"] and self.name not in LEGACY_SCHEMES:
            return f"{self.name}:{self.args['arg']}"
        return f"{self.name}{SPEC_ARGS}{format_args(self.args)}" if self.args else self.name

    def identity(self) -> dict[str, Any]:
        return {"name": self.name, "args": dict(sorted(self.args.items()))}

    def legacy_arg(self) -> str | None:
        """The string the scheme's one-string factory (and its description function) parses."""
        if self.name in LEGACY_SCHEMES and self.args.get(LEGACY_SCHEMES[self.name].positional) is not None:
            return LEGACY_SCHEMES[self.name].join(self.args)
        values = [v for v in self.args.values() if v is not None]
        return str(values[0]) if len(values) == 1 else None

    def build(self) -> Agent:
        factory = _factory(self.name)
        try:
            if self.name in LEGACY_SCHEMES:
                agent = factory(LEGACY_SCHEMES[self.name].join(self.args))
            elif _takes_one_string(factory):
                agent = factory(self.args.get("arg"))
            else:
                agent = factory(**self.args)
        except AgentArgsError:
            raise
        except (ValueError, OSError) as err:
            raise UnknownAgentError(f"agent {self.spec!r} cannot be built: {err}") from err
        except ModuleNotFoundError as err:  # an optional extra the agent imports when it is built
            _raise_missing_extra(err, self.name)
        if not (callable(getattr(agent, "reset", None)) and callable(getattr(agent, "act", None))):
            raise UnknownAgentError(f"{self.name} returned {type(agent).__name__}, which lacks reset/act")
        return agent


def resolve_agent(spec: str, agent_args: str | Mapping[str, Any] | None = None) -> AgentRef:
    """``--agent spec --agent-args agent_args`` checked and typed, without building the agent.

    ``spec`` may carry options in the old spelling (``sb3:DIR,sample``); ``agent_args`` is
    ``"k=v,..."`` or a mapping. Unknown keys, missing required ones and values that do not parse
    are :class:`AgentArgsError`; an unknown name is :class:`UnknownAgentError`.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise UnknownAgentError(f"empty agent spec; known agents: {known_agents()} or module.path:Factory")
    spec, sep, in_spec = spec.strip().partition(SPEC_ARGS)  # AgentRef.spec's form
    if sep:
        if agent_args:
            raise AgentArgsError(f"agent {spec!r}: options given in the spec and in --agent-args")
        agent_args = in_spec
    name, legacy = _split_spec(spec)
    params = _params(name)
    given: dict[str, Any] = {}
    if legacy:
        given = _legacy_options(name, legacy, params)
    extra = parse_kv(agent_args, name) if isinstance(agent_args, str) else dict(agent_args or {})
    for key in extra:
        if key in given:
            raise AgentArgsError(f"agent {name!r}: option {key!r} is given in {spec!r} and in --agent-args")
    return AgentRef(name, validate(name, params, {**given, **extra}))


def make_agent(spec: str, agent_args: str | Mapping[str, Any] | None = None) -> Agent:
    """Build an agent from its name and options (see the module docstring); errors list the known ones."""
    return resolve_agent(spec, agent_args).build()


def _split_spec(spec: str) -> tuple[str, str]:
    """(agent name, the old spelling's option text) of ``scheme[:ARG]`` or ``module:Factory[=ARG]``."""
    scheme, _, arg = spec.partition(":")
    if scheme in _REGISTRY or scheme in LEGACY_SCHEMES or scheme in _entry_points(AGENTS_GROUP):
        return scheme, arg
    factory, _, value = arg.partition("=")
    if factory.isidentifier():
        return f"{scheme}:{factory}", value
    raise _unknown(spec, scheme)


def _legacy_options(name: str, text: str, params: tuple[AgentParam, ...]) -> dict[str, str]:
    if name in LEGACY_SCHEMES:
        return LEGACY_SCHEMES[name].split(text, name)
    if not params:
        raise AgentArgsError(f"agent {name!r} takes no options, got {text!r}")
    return {params[0].name: text}  # the factory's first parameter, as Factory(ARG) got it before


def _params(name: str) -> tuple[AgentParam, ...]:
    if name in LEGACY_SCHEMES:  # declared by name: its package is imported only when it is built
        return LEGACY_SCHEMES[name].params
    factory = _factory(name)
    params = signature_params(factory)
    if _takes_one_string(factory):  # the one-string convention: the argument may be left out
        return (AgentParam("arg", str, None, optional_none=True, free_text=True),)
    return params


def _takes_one_string(factory: AgentFactory) -> bool:
    params = signature_params(factory)
    return getattr(factory, "agent_args", None) is None and len(params) == 1 and params[0].name == "arg"


def _factory(name: str) -> AgentFactory:
    if name in _REGISTRY:
        return _REGISTRY[name]
    if name in _entry_points(AGENTS_GROUP):
        _REGISTRY[name] = _load_plugin(name)
        return _REGISTRY[name]
    module_name, _, factory_name = name.partition(":")
    module = _import_module(name, module_name)
    factory = getattr(module, factory_name, None)
    if factory is None:
        raise UnknownAgentError(f"module {module_name!r} has no agent factory {factory_name!r}")
    return factory


def describe_agent(spec: str | AgentRef, agent_args: str | Mapping[str, Any] | None = None) -> str:
    """The training budget behind an agent, in words (``"not stated"`` where unknown).

    Read from the agent's own files (an SB3 run's config and logs, a GEA checkpoint's run.json),
    without building the agent.
    """
    try:
        ref = spec if isinstance(spec, AgentRef) else resolve_agent(spec, agent_args)
    except UnknownAgentError:  # a module that is not importable here: nothing to read
        return "not stated"
    if ref.name in _FIXED_DESCRIPTIONS and not ref.args:
        return _FIXED_DESCRIPTIONS[ref.name]
    describe = _entry_points(DESCRIPTIONS_GROUP).get(ref.name)
    arg = ref.legacy_arg()
    if describe is None or not arg:
        return "not stated"
    try:
        return str(describe.load()(arg))
    except (ImportError, OSError, ValueError, KeyError) as err:
        return f"not stated ({err})"


_FIXED_DESCRIPTIONS = {"expert": "none (scripted, privileged simulator state)", "random": "none"}


def _unknown(spec: str, name: str, note: str = "") -> UnknownAgentError:
    stale = "" if _entry_points(AGENTS_GROUP) else (
        f" (no {AGENTS_GROUP} entry points are installed, not even sb3 and gea: reinstall, pip install -e .)")
    return UnknownAgentError(
        f"unknown agent {spec!r}{note}; known agents: {known_agents()}, or a third-party 'module.path:Factory'."
        f"{suggest(name, known_agents())}{stale}"
    )


def _load_plugin(name: str) -> AgentFactory:
    try:
        return _entry_points(AGENTS_GROUP)[name].load()
    except ModuleNotFoundError as err:
        _raise_missing_extra(err, name)


def _raise_missing_extra(err: ModuleNotFoundError, name: str) -> NoReturn:
    """Raise the error naming the pip extra of the missing module; ``err`` itself where none provides it."""
    missing = missing_extra(err, f"the {name!r} agent")
    if missing is None:
        raise err
    raise missing from err


def _import_module(name: str, module_name: str) -> Any:
    if os.getcwd() not in sys.path and "" not in sys.path:
        # `python -m` puts the current directory on sys.path, a console script does not: a
        # top-level agent module beside the user is found either way (appended, so it shadows
        # nothing installed). Spawned workers inherit sys.path.
        sys.path.append(os.getcwd())
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        if err.name == module_name.split(".")[0]:
            note = f" (no agent scheme and no module {module_name!r} on sys.path or in {os.getcwd()})"
            raise _unknown(name, module_name, note) from err
        raise UnknownAgentError(f"agent module {module_name!r} cannot be imported: {err}") from err
    except ImportError as err:
        raise UnknownAgentError(f"agent module {module_name!r} cannot be imported: {err}") from err


@register_agent("expert")
class ExpertAgent:
    """The domain's scripted expert, one per env slot (experts follow their env across resets)."""

    privileged = True  # it reads the simulator state through the env handle

    def __init__(self) -> None:
        self._experts: dict[int, tuple[gym.Env, Expert]] = {}

    def reset(self, slot: int, spec: EmbodimentSpec, env: gym.Env, seed: int) -> None:
        if slot not in self._experts or self._experts[slot][0] is not env:
            self._experts[slot] = (env, make_expert(env))

    def act(self, observations: Sequence[dict[str, Any]], slots: Sequence[int]) -> list[Action]:
        return [self._experts[slot][1].act(obs) for obs, slot in zip(observations, slots, strict=True)]


@register_agent("random")
class RandomAgent:
    """Uniform random actions from the spec, seeded per episode (so results are reproducible)."""

    def __init__(self) -> None:
        self._slots: dict[int, tuple[EmbodimentSpec, np.random.Generator]] = {}

    def reset(self, slot: int, spec: EmbodimentSpec, env: gym.Env, seed: int) -> None:
        self._slots[slot] = (spec, np.random.default_rng(seed))

    def act(self, observations: Sequence[dict[str, Any]], slots: Sequence[int]) -> list[Action]:
        return [self._act_one(*self._slots[slot]) for slot in slots]

    @staticmethod
    def _act_one(spec: EmbodimentSpec, rng: np.random.Generator) -> Action:
        if spec.action_type == "text":
            return spec.text_actions[int(rng.integers(len(spec.text_actions)))]
        return rng.uniform(spec.action_low, spec.action_high, size=spec.action_dim).astype(np.float32)
