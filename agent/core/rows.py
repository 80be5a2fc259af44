"""The two primitives that let a control stage be written once for one robot and a swarm.

A stage of Alg. 2 (``agent.core.speed``, ``agent.core.consensus``, ``agent.core.regulation``)
takes floats for one robot (``agent.core.controller.step``) or arrays with one row per robot
(``netsim.sim.batch``), and its neighbours as a trailing axis: ``(K,)`` for one robot, ``(m, K)``
for a swarm.  Arithmetic is the same IEEE operation on a float and on an array element, so
only choosing and summing need a word:

* ``select`` is Python's conditional for a float, ``np.where`` for an array;
* ``cumulative_sum`` adds in slot order, exactly as ``acc = 0.0; for t in terms: acc += t``
  (that loop for one robot, ``np.add.accumulate`` for rows; not ``sum()``: Python 3.12's
  compensated float sum would change the bits).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def select(condition: object, if_true: Any, if_false: Any) -> Any:
    """``if_true if condition else if_false``, elementwise when ``condition`` is an array.

    Both branches are evaluated, so neither may raise for the rows it does not pick; a float
    (or NumPy scalar) condition picks as Python's conditional does.
    """
    if isinstance(condition, np.ndarray):
        return np.where(condition, if_true, if_false)
    return if_true if condition else if_false


def column(x: Any) -> Any:
    """``x`` set against its neighbours: an (m,) array as (m, 1); a float as it is."""
    return x[..., None] if isinstance(x, np.ndarray) else x


def cumulative_sum(terms: np.ndarray, axis: int = 0) -> Any:
    """``acc = 0.0; for t in terms: acc += t`` along ``axis``, in that order, for every other
    index; for a 1-D ``terms`` (one robot's neighbours) that loop itself, giving a float.

    Along an axis, ``np.add.accumulate`` (sequential, unlike ``np.sum``) starts from the first
    term instead of 0.0, which changes at most the sign of a zero partial sum (0.0 + -0.0 is
    +0.0), and so of a zero total: the final + 0.0 restores it.
    """
    if terms.ndim == 1:
        acc = 0.0
        for t in terms.tolist():
            acc += t
        return acc
    if terms.shape[axis] == 0:
        return np.zeros(np.delete(terms.shape, axis))
    return np.add.accumulate(terms, axis=axis).take(-1, axis=axis) + 0.0
