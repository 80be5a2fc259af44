"""Where the shipped scenarios are: inside the package, so an installed wheel has them too."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

#: the shipped scenario files (``corridor.toml``, ``two_rooms.toml``); a real directory for any
#: ordinary install (wheel or editable), so it can be listed and opened as a path
SCENARIO_DIR = Path(str(files("netsim.scenario") / "data"))
