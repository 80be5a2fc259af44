"""The vehicle emulator's checkpoint: the simulated world, so that the emulator's process can
restart without the vehicles noticing (docs/failures.md, "Vehicle-emulator restart").

The emulator is part of the simulated world: its process dying must not teleport, disarm or
reboot the vehicles it simulates.  So it writes, with ``--checkpoint FILE``, everything that
changes in flight: each vehicle's position, velocity, setpoint, its own time (lockstep) and
its autopilot's state (armed, mode, failsafe, the last setpoint's time,
:meth:`netsim.vehicle.autopilot.Autopilot.state`), and the process's clocks (the realtime
millisecond clock, its stalls, the lockstep step time).  ``--resume-from FILE`` starts from it.

When: after every loop round that changed the state (a setpoint, a command, a failsafe
stage; in realtime every telemetry tick, ``--rate-hz``, which is when the positions move),
before that round's truth is published.  So a restarted realtime vehicle is where it last
reported itself, and in lockstep a truth the relay has is in the checkpoint: the relay ticks
step k only once every vehicle's state at k is written, so a resumed vehicle is never more
than one step behind the swarm's latest setpoint (its offboard failsafe, which counts the
swarm's step time, does not fire for the restart), and a step's setpoint that died with the
process is sent again by its agent (agent.mavlink.link.VehicleLink.repeat_unanswered).  (A
first version wrote lockstep checkpoints at most every 50 ms: a vehicle resumed two steps
behind the others then failed safe, 4 of 10 robots lost in a run.)  A clean stop writes the
last state.  A command's new state is written at
once, before its COMMAND_ACK goes out, so an agent never hears an ACK its restarted vehicle
forgot (an arming is not repeated).  Written aside and renamed (``os.replace``): a SIGKILL
leaves the old file or the new one, never half of one.

Why a file and not a replay of MAVLink: the state is small (N vehicles of a few numbers),
the write is one rename, and the restarted process needs nobody else to rebuild it.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

__all__ = ["VERSION", "CheckpointError", "finite_vector", "load_checkpoint", "write_checkpoint"]

VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: the message names the file and why."""


def write_checkpoint(path: Path, doc: dict[str, Any]) -> None:
    """``doc`` as JSON in ``path``, whole or not at all (written aside, then renamed)."""
    part = path.with_name(path.name + ".part")
    part.write_text(json.dumps(doc, separators=(",", ":")))
    os.replace(part, path)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """The checkpoint in ``path`` (its version checked; the emulator checks the rest when it
    restores it).  Raises :class:`CheckpointError`."""
    try:
        doc = json.loads(path.read_text(), parse_constant=_no_constant)
    except OSError as exc:
        raise CheckpointError(f"checkpoint {path}: {exc.strerror or exc}") from None
    except (ValueError, RecursionError) as exc:
        raise CheckpointError(f"checkpoint {path}: not JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path}: not a version {VERSION} vehicle checkpoint")
    return doc


def _no_constant(name: str) -> float:
    """NaN and infinities are not a state: refused as malformed."""
    raise ValueError(f"{name} is not a finite number")


def finite_vector(value: object, length: int) -> list[float]:
    """``value`` (a JSON list) as ``length`` finite floats; ValueError otherwise."""
    if not isinstance(value, list) or len(value) != length:
        raise ValueError(f"not {length} numbers: {value!r}")
    out = []
    for c in value:
        if not isinstance(c, int | float) or isinstance(c, bool) or not math.isfinite(c):
            raise ValueError(f"not {length} finite numbers: {value!r}")
        out.append(float(c))
    return out
