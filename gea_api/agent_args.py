"""One option syntax for every agent: ``--agent NAME --agent-args key=value,...``.

As lm-eval's ``--model_args``: the options are ``key=value`` pairs separated by commas, checked
against the options the agent declares before anything is built. An unknown key names the valid
ones; a value that does not parse says what is expected. An agent declares its options in one of
three ways, first match wins:

- a class attribute ``agent_args`` (a tuple of :class:`AgentParam`); the factory is then called
  with them as keyword arguments;
- for the schemes that predate this syntax and take one string (``sb3``, ``bc``, ``gea``), a
  :class:`LegacyOptions` entry in :data:`LEGACY_SCHEMES`: the options are joined back into the
  string the factory parses (``PATH,sample``), so both spellings build the same agent;
- otherwise the factory's signature: every parameter with a ``bool``/``int``/``float``/``str``
  annotation (and its default) is an option, passed by keyword.

The old spellings keep working and mean the same options: ``sb3:DIR,sample`` is
``--agent sb3 --agent-args path=DIR,sample=true``; ``gea:PATH,temperature=0.7`` is
``--agent gea --agent-args path=PATH,temperature=0.7``; ``module:Factory=ARG`` passes ``ARG`` as
the factory's first parameter.
"""

from __future__ import annotations

import inspect
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import NoneType, UnionType
from typing import Any

from gea_envs.benchmarks import suggest


class UnknownAgentError(ValueError):
    """The agent spec string names no known agent, or its options do not fit it."""


class AgentArgsError(UnknownAgentError):
    """An agent option is unknown, missing, or its value does not parse."""


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()
OptionValue = str | int | float | bool | None
_KINDS: dict[type, str] = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
_TRUE, _FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


@dataclass(frozen=True)
class AgentParam:
    """One option of an agent: its key, its type, its default (``REQUIRED``: it must be given)."""

    name: str
    kind: type = str
    default: Any = REQUIRED
    help: str = ""
    optional_none: bool = False  # the annotation allows None (``str | None``)
    free_text: bool = False  # commas allowed: the one string of an old-style factory (``scheme:A,B``)

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def usage(self) -> str:
        """``key=TYPE`` with its default, for error messages."""
        kind = {bool: "BOOL", int: "INT", float: "FLOAT"}.get(self.kind, "STR")
        state = "required" if self.required else f"default {format_value(self.default)}"
        return f"{self.name}={kind} ({state})"

    def convert(self, value: Any, agent: str) -> OptionValue:
        """``value`` (text from the command line, or already typed) as this option's type."""
        none_ok = self.optional_none or self.default is None
        if value is None and none_ok:
            return None
        if none_ok and isinstance(value, str) and value.strip().lower() == "none":
            return None
        if not isinstance(value, str):
            if isinstance(value, self.kind) and not (self.kind is not bool and isinstance(value, bool)):
                return value
            if self.kind is float and isinstance(value, int) and not isinstance(value, bool):
                return float(value)
            raise self._bad(value, agent)
        text = value.strip()
        if self.kind is bool:
            if text.lower() in _TRUE:
                return True
            if text.lower() in _FALSE:
                return False
            raise self._bad(value, agent)
        if self.kind in (int, float):
            try:
                return self.kind(text)
            except ValueError:
                raise self._bad(value, agent) from None
        if (not text and self.required) or ("," in text and not self.free_text):  # --agent-args splits on commas
            raise self._bad(value, agent)
        return text

    def _bad(self, value: Any, agent: str) -> AgentArgsError:
        expected = _KINDS.get(self.kind, "a string")
        if self.kind is str:
            expected = "a non-empty string without commas"
        return AgentArgsError(f"agent {agent!r}: option {self.name!r} expects {expected}, got {value!r}"
                              f"{f' ({self.help})' if self.help else ''}")


def format_value(value: OptionValue) -> str:
    """An option value as the command line spells it (``true``, ``0.7``, ``runs/ppo``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return "none" if value is None else str(value)


def format_args(args: Mapping[str, OptionValue]) -> str:
    """``key=value,...`` in key order: what ``--agent-args`` takes, and the manifest's readable form."""
    return ",".join(f"{k}={format_value(v)}" for k, v in sorted(args.items()))


def parse_kv(text: str, agent: str) -> dict[str, str]:
    """``"a=1,b=x"`` -> ``{"a": "1", "b": "x"}``; a pair without ``=`` or a repeated key is an error."""
    pairs: dict[str, str] = {}
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            hint = f" (a flag is written {item}=true)" if item.isidentifier() else ""
            raise AgentArgsError(f"agent {agent!r}: --agent-args expects key=value pairs separated by commas, "
                                 f"got {item!r}{hint}")
        if key in pairs:
            raise AgentArgsError(f"agent {agent!r}: option {key!r} is given twice")
        pairs[key] = value.strip()
    return pairs


@dataclass(frozen=True)
class LegacyOptions:
    """Options of a scheme whose factory takes one string, ``POSITIONAL,flag,key=value``."""

    params: tuple[AgentParam, ...]
    positional: str  # the option the old spelling gives first (``sb3:DIR`` -> path=DIR)

    def split(self, arg: str, agent: str) -> dict[str, str]:
        """The old spelling's text after the colon as ``--agent-args`` pairs (not yet converted)."""
        first, *rest = arg.split(",")
        pairs = {self.positional: first} if first else {}
        flags = [p.name for p in self.params if p.kind is bool]
        for option in rest:
            key, sep, value = option.partition("=")
            if key not in {p.name for p in self.params} or key == self.positional:
                known = ", ".join(p.name + ("" if p.kind is bool else "=VALUE") for p in self.params
                                  if p.name != self.positional)
                raise AgentArgsError(
                    f"unknown {agent} agent option {option!r} in {arg!r}; known: {known}. The same with the "
                    f"option syntax: --agent {agent} --agent-args {self.positional}={first}"
                    + "".join(f",{f}=true" for f in flags))
            pairs[key] = value if sep else "true"
        return pairs

    def join(self, args: Mapping[str, OptionValue]) -> str:
        """The string the factory parses: the positional, then ``flag`` for a true flag, ``key=value``."""
        text = str(args[self.positional])
        for param in self.params:
            value = args.get(param.name, param.default)
            if param.name == self.positional or value == param.default:
                continue
            text += f",{param.name}" if param.kind is bool and value is True else f",{param.name}={format_value(value)}"
        return text


_CHECKPOINT = "run directory, or the name of a checkpoint shipped in gea_agent/checkpoints"
# The schemes written before --agent-args: their factories (in gea_agent, which this layer never
# imports) take the one string ``PATH[,options]``; their options are declared here by name only.
LEGACY_SCHEMES: dict[str, LegacyOptions] = {
    "sb3": LegacyOptions((AgentParam("path", str, help=f"a gea-baselines {_CHECKPOINT}"),
                          AgentParam("sample", bool, False, "sample the PPO policy, seeded per episode")), "path"),
    "bc": LegacyOptions((AgentParam("path", str, help=f"a gea-bc {_CHECKPOINT}"),
                         AgentParam("sample", bool, False, "sample the softmax over text actions")), "path"),
    "gea": LegacyOptions((AgentParam("path", str, help=f"a gea-sft {_CHECKPOINT}"),
                          AgentParam("temperature", float, 0.0, "0 decodes greedily")), "path"),
}


def _annotation_kind(annotation: Any) -> tuple[type, bool] | None:
    """(option type, allows None) of a parameter annotation, or None where it is no option type."""
    allows_none = False
    if isinstance(annotation, UnionType) or typing.get_origin(annotation) is typing.Union:
        members = [a for a in typing.get_args(annotation) if a is not NoneType]
        allows_none = len(members) < len(typing.get_args(annotation))
        if len(members) != 1:
            return None
        annotation = members[0]
    if annotation is inspect.Parameter.empty:
        return str, allows_none
    return (annotation, allows_none) if annotation in _KINDS else None


def signature_params(factory: Callable[..., Any]) -> tuple[AgentParam, ...]:
    """A factory's options from its signature (``agent_args`` where it declares them)."""
    declared = getattr(factory, "agent_args", None)
    if declared is not None:
        return tuple(declared)
    try:
        signature = inspect.signature(factory)
    except (TypeError, ValueError):  # a builtin without a signature: no options
        return ()
    try:
        hints = typing.get_type_hints(factory.__init__ if inspect.isclass(factory) else factory)
    except Exception:  # noqa: BLE001 - unresolvable string annotations: take every option as text
        hints = {}
    params = []
    for p in signature.parameters.values():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        found = _annotation_kind(hints.get(p.name, p.annotation if not isinstance(p.annotation, str)
                                           else inspect.Parameter.empty))
        kind, allows_none = found if found is not None else (str, False)
        params.append(AgentParam(p.name, kind, REQUIRED if p.default is p.empty else p.default,
                                 optional_none=allows_none))
    return tuple(params)


def validate(agent: str, params: tuple[AgentParam, ...], given: Mapping[str, Any]) -> dict[str, OptionValue]:
    """``given`` converted to each option's type, with the values equal to a default dropped (so
    ``sb3:DIR`` and ``--agent-args path=DIR,sample=false`` are the same agent, and the same run)."""
    by_name = {p.name: p for p in params}
    for key in given:
        if key not in by_name:
            if not params:
                raise AgentArgsError(f"agent {agent!r} takes no options, got {key!r}")
            valid = "; ".join(p.usage() for p in params)
            raise AgentArgsError(f"agent {agent!r} has no option {key!r}; valid keys: {valid}."
                                 f"{suggest(key, list(by_name))}")
    converted = {key: by_name[key].convert(value, agent) for key, value in given.items()}
    missing = [p for p in params if p.required and p.name not in converted]
    if missing:
        needed = ", ".join(f"{p.name}=..." + (f" ({p.help})" if p.help else "") for p in missing)
        raise AgentArgsError(f"agent {agent!r} needs {needed}: --agent {agent} --agent-args "
                             + ",".join(f"{p.name}=..." for p in missing))
    return {k: v for k, v in converted.items() if by_name[k].required or v != by_name[k].default}
