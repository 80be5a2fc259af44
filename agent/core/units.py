"""Normalised paper units <-> the vehicle's local NED frame in metres.

The paper is adimensional; a mission carries ``scale_m``, the metres of one normalised unit
(r = 100 m with normalised r = 0.24 gives about 417 m).  Normalised (x, y) is an east/north
plane: x east, y north.  MAVLink's LOCAL_NED has x north, y east, z down, in float32.

Every position that reaches a vehicle goes through float32 in MAVLink, so the simulator runs
its targets through :func:`vehicle_roundtrip` too: that is what makes a lockstep run of real
processes reproduce the in-process simulator exactly (to the last bit, not just to 1e-9).
"""

from __future__ import annotations

import numpy as np

Point = tuple[float, float]


def to_ned_m(point: Point, scale_m: float) -> tuple[float, float]:
    """(north_m, east_m) of a normalised point, as float32 values (what MAVLink carries)."""
    north = np.float32(point[1] * scale_m)
    east = np.float32(point[0] * scale_m)
    return float(north), float(east)


def from_ned_m(north_m: float, east_m: float, scale_m: float) -> Point:
    """The normalised point of a (north_m, east_m) position."""
    return (float(east_m) / scale_m, float(north_m) / scale_m)


def vehicle_roundtrip(point: Point, scale_m: float) -> Point:
    """Where a vehicle ends up when told to go to ``point`` over MAVLink (float32 metres)."""
    north, east = to_ned_m(point, scale_m)
    return from_ned_m(north, east, scale_m)
