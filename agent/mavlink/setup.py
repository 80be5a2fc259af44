"""The one place that selects MAVLink 2 and the dialect, before pymavlink's ``mavutil`` loads.

pymavlink chooses the wire protocol from the environment when ``mavutil`` is first imported
(``MAVLINK20`` set: MAVLink 2, which message signing needs; unset: MAVLink 1), and then keeps it
in module-level state.  Importing this module first makes that choice explicit and the same in
every process: it sets ``MAVLINK20=1`` and, unless the user chose one, ``MAVLINK_DIALECT=common``.

Our own code does not import ``mavutil`` at all: it uses the generated MAVLink 2 ``common``
dialect module directly (:data:`mavlink`), which costs about 20 MB less resident memory per
process than ``mavutil`` (it drags in the MAVLink 1 ``all`` dialect too), and that matters with
one agent process per robot.  Code that wants ``mavutil`` (tests acting as a ground station,
stream transports later) gets it from :func:`import_mavutil`, never by importing it first.
"""

from __future__ import annotations

import logging
import os
from types import ModuleType

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")

from pymavlink.dialects.v20 import common as mavlink  # after the selection

__all__ = ["import_mavutil", "mavlink"]

_log = logging.getLogger(__name__)


def import_mavutil() -> ModuleType:
    """pymavlink's ``mavutil`` module, guaranteed to speak MAVLink 2.

    Returns the module.  If something imported ``mavutil`` before this module set the
    environment, its dialect is MAVLink 1; it is re-selected (with a warning), since existing
    connections made under MAVLink 1 would otherwise silently stay there.
    """
    from pymavlink import mavutil

    if mavutil.mavlink is None or mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
        _log.warning("pymavlink mavutil was imported before agent.mavlink.setup; re-selecting v2")
        mavutil.set_dialect(mavutil.current_dialect)
    return mavutil
