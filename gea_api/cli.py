"""What every GEA Suite console script shares: ``--help`` that names each option's default."""

from __future__ import annotations

import argparse
import copy


class DefaultsHelpFormatter(argparse.RawDescriptionHelpFormatter):
    """``--help`` names each option's default where it has one and its help does not already state it.

    Unlike ``argparse.ArgumentDefaultsHelpFormatter`` it does so for an option without help text too
    (the trainers' flags built from dataclass fields, which argparse prints bare), and it leaves out
    unset defaults (``None``, ``False``). The description keeps its line breaks, so a docstring's
    examples stay readable.
    """

    @staticmethod
    def _has_default(action: argparse.Action) -> bool:
        return not (action.default is None or action.default is False or action.default == argparse.SUPPRESS)

    def _format_action(self, action: argparse.Action) -> str:
        if not action.help and self._has_default(action):  # argparse prints no help line at all for these
            action = copy.copy(action)
            action.help = "default: %(default)s"
        return super()._format_action(action)

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if self._has_default(action) and "default" not in text:
            text += " (default: %(default)s)"
        return text
