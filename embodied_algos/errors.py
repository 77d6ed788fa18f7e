"""The error a user's input causes, and how the ``embodied`` command shows it.

:class:`UsageError` is the base of every "you asked for something that cannot be": a bad argument,
an unknown config key or a value out of range, a run folder that is not one, a conflict between
two settings. The Python API (:mod:`embodied_algos.api`) raises it (or a subclass such as
:class:`~embodied_algos.edpf_bdr.config.ConfigError` or
:class:`~embodied_algos.zoo.ZooConfigError`); the command prints it as one line,
``embodied <command>: error: <message>``, and exits with status 2.

This module imports nothing: the command line loads it before it knows which command runs.
"""

from __future__ import annotations

import sys

#: the exit status of a command whose input was wrong (argparse's, for every error of that kind)
USAGE_EXIT = 2

#: errors of the environments that are a user's bad input too: (module, class name); they are
#: matched only when their module is already imported (an error of it cannot exist otherwise),
#: so that checking for them imports nothing
_ENV_USAGE_ERRORS = (
    ("embodied_envs.deck.config", "DeckConfigError"),
    ("embodied_envs.deck.layout", "MapError"),
)


class UsageError(ValueError):
    """A bad input: the message names it and what is allowed instead."""


def is_usage_error(err: BaseException) -> bool:
    """Whether ``err`` is a user's bad input (shown as one line) rather than a bug (a traceback).

    :class:`UsageError` and its subclasses, :class:`FileNotFoundError` (a path given that does not
    exist), and the deck's :class:`~embodied_envs.deck.config.DeckConfigError` and
    :class:`~embodied_envs.deck.layout.MapError`.
    """
    if isinstance(err, UsageError | FileNotFoundError):
        return True
    for module, name in _ENV_USAGE_ERRORS:
        cls = getattr(sys.modules.get(module), name, None)
        if isinstance(cls, type) and isinstance(err, cls):
            return True
    return False


def error_line(command: str, err: BaseException | str) -> str:
    """``embodied <command>: error: <message>`` on one line (a multi-line message is joined);
    ``embodied: error: ...`` when no command was given."""
    text = " ".join(str(err).split("\n")).strip() or type(err).__name__
    return f"embodied {command}: error: {text}" if command else f"embodied: error: {text}"
