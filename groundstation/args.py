"""The ground station's command-line types: what every ``swarm`` subcommand's flags are parsed
with, and the one error bad input raises.

Each ``type=`` function raises ``argparse.ArgumentTypeError`` (argparse names the flag);
:class:`UsageError` is bad input found after parsing (reported as one line, exit code 2).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from agent.core import limits
from agent.core.controller import Method
from agent.core.hearing import max_age_for
from netsim.scenario.shipped import SCENARIO_DIR  # a name without a suffix is looked up here

if TYPE_CHECKING:
    from netsim.sim.impairment import Impairment


class UsageError(ValueError):
    """Bad input on the command line, or a request the mission server refused: one line,
    exit code 2."""


def positive_int(text: str) -> int:
    """An integer >= 1 (robots, steps, workers)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def int_list(text: str) -> list[int]:
    """Comma-separated :func:`positive_int` s."""
    return [positive_int(t) for t in text.split(",") if t.strip()]


def _bounded(check: Callable[[int, str], int]) -> Callable[[str], int]:
    """An argparse type: a positive integer within one of agent.core.limits' bounds."""

    def parse(text: str) -> int:
        try:
            return check(positive_int(text), "")
        except limits.OutOfBounds as exc:
            raise argparse.ArgumentTypeError(exc.reason) from None

    return parse


robot_count = _bounded(limits.check_robots)  #: ``-n``: 1..MAX_ROBOTS
step_count = _bounded(limits.check_steps)  #: ``--max-steps``: 1..MAX_STEPS


def robot_counts(text: str) -> list[int]:
    """Comma-separated :data:`robot_count` s."""
    return [robot_count(t) for t in text.split(",") if t.strip()]


def eta(text: str) -> float:
    """The prudency eta of eq. (4), in (0, 1]; the baselines' constant speed likewise."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {value}")
    return value


def eta_list(text: str) -> list[float]:
    """Comma-separated :func:`eta` s."""
    return [eta(t) for t in text.split(",") if t.strip()]


def methods(text: str) -> list[Method]:
    """Comma-separated method names (proposed, ff14, lloyd)."""
    try:
        return [Method(t.strip()) for t in text.split(",") if t.strip()]
    except ValueError:
        choices = ", ".join(m.value for m in Method)
        raise argparse.ArgumentTypeError(f"methods are {choices}; got {text!r}") from None


def finite(text: str) -> float:
    """A finite number (normalised coordinates, degrees, scales)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def coordinate(text: str) -> float:
    """A waypoint coordinate: within limits.MAX_COORDINATE here; the mission server checks it
    against the mission's own extent (agent.core.limits, in MissionSpec)."""
    try:
        return limits.check_coordinate(finite(text), "")
    except limits.OutOfBounds as exc:
        raise argparse.ArgumentTypeError(exc.reason) from None


def angle_deg(text: str) -> float:
    """An angle in degrees, within limits' bound (so radians stay exact enough)."""
    try:
        return limits.check_angle_deg(finite(text), "")
    except limits.OutOfBounds as exc:
        raise argparse.ArgumentTypeError(exc.reason) from None


def robot_ids(text: str) -> list[int]:
    """Comma-separated robot ids >= 0, at least one."""
    try:
        ids = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"robot ids separated by commas, got {text!r}") from None
    if not ids or min(ids) < 0:
        raise argparse.ArgumentTypeError(f"robot ids >= 0, got {text!r}")
    return ids


def scenario_path(text: str) -> Path:
    """A scenario file path, or the name of a shipped scenario (``corridor``)."""
    path = Path(text)
    if path.suffix == "" and not path.exists():
        path = SCENARIO_DIR / f"{text}.toml"
    if not path.is_file():
        raise UsageError(f"{text}: no such scenario file")
    return path


def add_radio_arguments(parser: argparse.ArgumentParser, realtime: bool) -> None:
    """The radio's impairments (netsim.sim.impairment) and the robots' age-awareness
    (``Params.max_age``), the same flags for ``swarm sim`` and ``swarm up``."""
    parser.add_argument("--loss", type=float, default=0.0, help="radio: loss probability")
    parser.add_argument("--latency-steps", type=int, default=0, help="radio: delay in steps")
    parser.add_argument("--jitter-steps", type=int, default=0, help="radio: up to this more")
    if realtime:
        parser.add_argument("--latency-ms", type=float, default=0.0, help="realtime: delay")
        parser.add_argument("--jitter-ms", type=float, default=0.0, help="realtime: up to more")
    parser.add_argument(
        "--max-age",
        type=max_age_arg,
        help="robots: use neighbours' messages up to this many steps old, with their age "
        "(agent.core.hearing; 0: as if fresh, the paper; auto: what the radio flags need, "
        "max_age_for; default the scenario's)",
    )
    parser.add_argument(
        "--silent-hold",
        type=int,
        help="robots (with --max-age): keep a neighbour silent inside the range, held, this "
        "many steps past max_age, and hold when hearing nobody (partitions: docs/lab.md)",
    )


def max_age_arg(text: str) -> int | str:
    """``--max-age``: a whole number of steps, or ``auto``."""
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"steps or auto, got {text!r}") from None


def radio_from_args(
    args: argparse.Namespace, period_s: float | None = None
) -> tuple[Impairment, dict[str, int]]:
    """The impairment and the Params overrides the radio flags ask for (raises UsageError).
    ``--max-age auto`` is ``agent.core.hearing.max_age_for`` of the flags' loss and latency in
    whole steps, jitter included: the realtime milliseconds in periods of ``period_s``,
    rounded up."""
    from netsim.sim.impairment import Impairment

    try:
        radio = Impairment(
            args.loss,
            args.latency_steps,
            args.jitter_steps,
            getattr(args, "latency_ms", 0.0),
            getattr(args, "jitter_ms", 0.0),
        )
    except ValueError as exc:
        raise UsageError(f"radio: {exc}") from None
    max_age = args.max_age
    if max_age == "auto":
        if radio.loss >= 1.0:
            raise UsageError("--max-age auto needs --loss below 1")
        steps = radio.latency_steps + radio.jitter_steps
        late_ms = radio.latency_ms + radio.jitter_ms
        if late_ms and period_s is not None:
            steps += math.ceil(late_ms / round(period_s * 1000))
        max_age = max_age_for(steps, radio.loss)
    overrides: dict[str, int] = {}
    for name, value in (("max_age", max_age), ("silent_hold", args.silent_hold)):
        if value is not None and value < 0:
            raise UsageError(f"--{name.replace('_', '-')} must be >= 0, got {value}")
        if value is not None:
            overrides[name] = value
    return radio, overrides
