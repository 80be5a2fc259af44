"""Where the Monitor keeps a run's per-step record: the metrics rows and true positions that
the summary, the CSV and ``--positions-out`` are made of (``netsim.sim.simulator.SimResult``).

Kept in memory, the record grows with the run: 866 bytes a row at N = 20
(``bench/bench_memory_structures.py``), 0.4 MB a minute at the soak's 8 rows a second, which a
process that follows a long mission cannot afford.  So there are three places for it:

* :class:`MemoryRecord`: in the ``SimResult`` as the rows come (``swarm gs report``, tests);
* :class:`FileRecord`: appended to a file as the rows come and read back once, when the run
  is summarised (``swarm up``): its memory stays flat, and the summary is made of the same
  numbers (pickled: an int stays an int, a float is the same float);
* :class:`NoRecord`: not kept at all (the recorder, which writes each row into the recording
  as it comes and never summarises the run).
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Protocol

import numpy as np

from netsim.sim.evaluation import MetricRow, append_row
from netsim.sim.simulator import SimResult


class RunRecord(Protocol):
    """Keeps each row of a run; puts them all in the result when it is summarised."""

    def keep(self, result: SimResult, row: MetricRow, positions: np.ndarray) -> None: ...

    def fill(self, result: SimResult) -> None: ...


class MemoryRecord:
    """The rows in ``result`` as they come."""

    def keep(self, result: SimResult, row: MetricRow, positions: np.ndarray) -> None:
        append_row(result.metrics, row)
        result.positions.append(positions)

    def fill(self, result: SimResult) -> None:
        pass


class NoRecord:
    """The rows not kept: ``result`` has none of them."""

    def keep(self, result: SimResult, row: MetricRow, positions: np.ndarray) -> None:
        pass

    def fill(self, result: SimResult) -> None:
        pass


class FileRecord:
    """The rows appended to ``path`` as they come (created, or emptied), read back into the
    result by :meth:`fill`, which then removes the file."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file = path.open("w+b")

    def keep(self, result: SimResult, row: MetricRow, positions: np.ndarray) -> None:
        pickle.dump((row, positions), self._file, protocol=pickle.HIGHEST_PROTOCOL)

    def fill(self, result: SimResult) -> None:
        """Every row kept so far into ``result``, in order (once: the file is gone after)."""
        if self._file.closed:
            return
        self._file.seek(0)
        while True:
            try:
                row, positions = pickle.load(self._file)  # our own file, written just before
            except EOFError:  # every row kept
                break
            append_row(result.metrics, row)
            result.positions.append(positions)
        self._file.close()
        self.path.unlink(missing_ok=True)
