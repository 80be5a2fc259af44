"""Alg. 2 l.2-3: flooding of (n_j, d_j, e_j) and dynamic average consensus of o and v.

Flooding.  Every robot keeps, for every robot j of the mission, the most recent (n_j, d_j, e_j)
it has heard of and that entry's age in hops.  Each step it takes its own entry at age 0 and,
for every other robot, the youngest entry among its own previous table and its neighbours'
tables, one hop older.  A robot that stops talking stops refreshing its entry, so its age grows
by one per step everywhere and the entry is dropped past ``flood_max_age``: dead robots age out.

Average consensus (written once for one robot and a swarm, ``agent.core.rows``).  The PI dynamic
average consensus estimator of Freeman, Yang and Lynch (2006, "Stability and convergence
properties of dynamic average consensus estimators"), in the form of Kia, Van Scoy, Cortes,
Freeman, Lynch and Martinez (2019, "Tutorial on dynamic average consensus", IEEE Control
Systems Magazine, Sec. "robust to initialization"), discretised with a
unit step and the proportional state replaced by the reference each step:

    x_i+ = u_i - K_P sum_j a_ij (x_i - x_j) + K_I sum_j a_ij (z_i - z_j)
    z_i+ = z_i - K_I sum_j a_ij (x_i - x_j)

with Metropolis weights a_ij = 1 / (1 + max(deg_i, deg_j)) (symmetric, so the Laplacian's
eigenvalues lie in [0, 2), where K_P = K_I = 0.5 is stable).  For constant references, x of a
connected swarm converges to their mean *whatever the z are*: the sum of z, the invariant that
the plain first-order rule x_i+ = x_i + sum a_ij (x_j - x_i) + u_i(k+1) - u_i(k) must conserve,
never enters the equilibrium.  So robots that vanish with nonzero states leave no bias.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agent.core.rows import column, cumulative_sum, select

#: age of an entry never heard of (or aged out)
UNKNOWN_AGE = 1 << 20


@dataclass(frozen=True, slots=True, eq=False)
class FloodTable:
    """Per robot j of the mission: age in hops and (n_j, d_j, e_j), normalised units."""

    ages: np.ndarray  #: (n,) int32
    values: np.ndarray  #: (n, 3) float64: n_j, d_j, e_j

    @classmethod
    def empty(cls, n: int) -> FloodTable:
        """A table that knows nobody."""
        return cls(np.full(n, UNKNOWN_AGE, dtype=np.int32), np.zeros((n, 3)))

    def known(self) -> np.ndarray:
        """Mask of the robots whose entry is current."""
        return self.ages < UNKNOWN_AGE

    def count(self) -> int:
        """How many robots the table knows of (itself included)."""
        return int(np.count_nonzero(self.known()))

    def n_min(self) -> float:
        """Def. 4: n_min = min n_j over the known robots (inf when none has a neighbour)."""
        known = self.known()
        return float(self.values[known, 0].min()) if known.any() else float("inf")

    def e_max(self) -> float:
        """Def. 4: e_max = max e_j over the known robots."""
        known = self.known()
        return float(self.values[known, 2].max()) if known.any() else 0.0

    def d_max(self) -> float:
        """Largest distance travelled in one step among the known robots."""
        known = self.known()
        return float(self.values[known, 1].max()) if known.any() else 0.0

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, FloodTable):
            return NotImplemented
        return bool(
            np.array_equal(self.ages, other.ages) and np.array_equal(self.values, other.values)
        )


def merge_flood(
    previous: FloodTable,
    robot: int,
    own: tuple[float, float, float],
    heard: Sequence[FloodTable],
    max_age: int,
) -> FloodTable:
    """Alg. 2 l.2: the robot's new table from its own entry, its old table and its neighbours'.

    Ties between equally old entries go to the robot's own previous table, then to neighbours
    in the order given, so the result is deterministic for a deterministic inbox order.
    """
    n = previous.ages.shape[0]
    tables = [previous, *(h for h in heard if h.ages.shape[0] == n)]
    if len(tables) == 1:
        ages = previous.ages + 1
        values = previous.values.copy()
    else:
        all_ages = np.stack([t.ages for t in tables]) + 1
        pick = np.argmin(all_ages, axis=0)
        cols = np.arange(n)
        ages = all_ages[pick, cols]
        values = np.stack([t.values for t in tables])[pick, cols]
    ages[ages > max_age] = UNKNOWN_AGE
    ages = ages.astype(np.int32, copy=False)
    ages[robot] = 0
    values[robot] = own
    return FloodTable(ages, values)


@dataclass(frozen=True, slots=True)
class ConsensusState:
    """A robot's estimate ``x`` of the swarm average and the integral state ``z``."""

    x: float = 0.0
    z: float = 0.0


def metropolis_weights(degree: Any, their_degrees: Any) -> Any:
    """a_ij = 1 / (1 + max(deg_i, deg_j)) of each neighbour j: symmetric, Laplacian spectrum
    within [0, 2).  ``degree`` a robot's (int) or one per row, shaped against its neighbours
    (``agent.core.rows.column``); ``their_degrees`` the neighbours' announced degrees."""
    return 1.0 / (1.0 + np.maximum(degree, their_degrees))


def pi_consensus(
    x: Any,
    z: Any,
    reference: Any,
    their_x: np.ndarray,
    their_z: np.ndarray,
    weights: np.ndarray,
    valid: Any,
    kp: float,
    ki: float,
) -> tuple[Any, Any]:
    """One step of the PI dynamic average consensus (module docstring): the new (x, z).

    For one robot (floats, its neighbours as (K,) arrays) or every robot (rows, neighbours
    (m, K)); ``their_x``/``their_z`` are the neighbours' last broadcast states, ``weights``
    a_ij, ``valid`` which slots hold a neighbour (``True`` for all).  The Laplacian sums run
    in slot order (``agent.core.rows.cumulative_sum``).
    """
    lx = cumulative_sum(select(valid, weights * (column(x) - their_x), 0.0), axis=-1)
    lz = cumulative_sum(select(valid, weights * (column(z) - their_z), 0.0), axis=-1)
    return reference - kp * lx + ki * lz, z - ki * lx


def metropolis_average(own: Any, their: np.ndarray, weights: np.ndarray, valid: Any) -> Any:
    """One step of plain average consensus: own + sum_j a_ij (x_j - own), in slot order.

    Shapes as ``pi_consensus``.  With symmetric weights the sum over the robots is preserved
    and the values agree at the rate of the graph's connectivity.
    """
    return own + cumulative_sum(select(valid, weights * (their - column(own)), 0.0), axis=-1)
