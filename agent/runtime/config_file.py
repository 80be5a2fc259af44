"""``swarm agent --config FILE``: the agent's flags, read from a TOML file.

A key is a long flag's name without the leading dashes, ``-`` written ``_`` (``--id`` is
``id``, ``--step-timeout-s`` is ``step_timeout_s``, ``--connect`` is ``connect``); a value has
the flag's type: a string, an integer, a number, ``true``/``false`` for a switch, a list of
strings for a flag that may be repeated.  Flags given on the command line win over the file
(a repeatable one, such as ``--connect``, adds to the file's list).
Anything else (an unknown key, a wrong type, a value outside a flag's choices, a file that is
not TOML) is refused with one line naming the file and the key.  ``deploy/agent.toml`` is the
example.
"""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path
from typing import Any

__all__ = ["ConfigFileError", "apply_config_file", "config_keys"]


class ConfigFileError(ValueError):
    """A config file that cannot be used; the message names the file and the key."""


def config_keys(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """The keys a config file may set for ``parser``, with the action each one feeds."""
    keys = {}
    for action in parser._actions:  # argparse has no public list of its actions
        longs = [o for o in action.option_strings if o.startswith("--")]
        if not longs or action.dest in ("help", "config"):
            continue
        keys[longs[0][2:].replace("-", "_")] = action
    return keys


def _check(path: Path, key: str, value: Any, action: argparse.Action) -> Any:
    def wrong(want: str) -> ConfigFileError:
        return ConfigFileError(
            f"config {path}: {key} must be {want}, got {type(value).__name__} {value!r}"
        )

    if isinstance(action, argparse._StoreTrueAction):
        if not isinstance(value, bool):
            raise wrong("true or false")
        return value
    if isinstance(action, argparse._AppendAction):
        if not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
            raise wrong("a list of strings")
        return list(value)
    if action.type is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise wrong("an integer")
    elif action.type is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise wrong("a number")
        value = float(value)
    elif not isinstance(value, str):
        raise wrong("a string")
    if action.choices is not None and value not in action.choices:
        choices = ", ".join(map(str, action.choices))
        raise ConfigFileError(f"config {path}: {key} must be one of {choices}, got {value!r}")
    return value


def apply_config_file(parser: argparse.ArgumentParser, path: str | Path) -> dict[str, Any]:
    """Make the values in the TOML file at ``path`` the defaults of ``parser``'s flags (a
    required flag given in the file is then no longer required).  Returns them by ``dest``.
    Raises :class:`ConfigFileError`."""
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text())
    except OSError as exc:
        raise ConfigFileError(f"config {p}: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigFileError(f"config {p}: not TOML: {exc}") from None
    keys = config_keys(parser)
    values: dict[str, Any] = {}
    for key, value in doc.items():
        action = keys.get(key)
        if action is None:
            raise ConfigFileError(
                f"config {p}: unknown key {key!r} (known: {', '.join(sorted(keys))})"
            )
        values[action.dest] = _check(p, key, value, action)
        action.required = False
    parser.set_defaults(**values)
    return values
