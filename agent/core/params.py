"""Algorithm parameters, with the paper's values as defaults (Sec. IV-A, IV-C, IV-D, V)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace


def default_radius(n: int, area: float = 1.0) -> float:
    """Sec. V: r = 3 sqrt(A / (n pi)), so that the region is not overpopulated."""
    return 3.0 * math.sqrt(area / (n * math.pi))


@dataclass(frozen=True, slots=True)
class Params:
    """Everything one robot needs besides the waypoints. Lengths in normalised units."""

    n: int  #: robots the mission started with (virtual mass delta*n, T_d)
    r: float  #: perception / communication radius
    eta: float = 0.4  #: prudency, eq. (4)
    lead_force: float = 0.25  #: F_L, Sec. IV-C
    density: float = 1.0  #: delta, virtual density, Sec. IV-C
    kp: float = math.nan  #: K_p; NaN means the paper's 1.2 F_L (Sec. V)
    td: float = math.nan  #: T_d; NaN means the paper's sqrt(n)/5
    n_warning: float = 0.2  #: n_min warning value / r (Def. 4 table)
    n_alarm: float = 0.1  #: n_min alarming value / r
    e_warning: float = 0.1  #: e_max warning value / r
    e_alarm: float = 0.2  #: e_max alarming value / r
    flood_max_age: int = 0  #: hops after which a flooded entry is dropped; 0 means auto
    cell_margin: float = 0.0  #: shrink of Voronoi half-planes / r (collision avoidance, [19])
    consensus_kp: float = 0.5  #: proportional gain of the PI average consensus
    consensus_ki: float = 0.5  #: integral gain of the PI average consensus
    #: average the region pose (progress) with the neighbours before eq. (2) (module
    #: agent.core.controller); False runs Alg. 2 l.6 literally, each robot integrating its own v
    pose_consensus: bool = True
    #: age-aware neighbours (agent.core.hearing): remember each neighbour's newest message for
    #: up to this many steps of age and use it with its age; 0 is the paper's Assumption 3
    #: (what is heard is current, nothing is remembered: a message is used as if it were fresh)
    max_age: int = 0
    #: staleness alarm (eq. 1, third term; docs/radio.md): warning and alarming value / r of
    #: the mean distance the neighbours may have moved since their messages
    stale_warning: float = 0.0
    stale_alarm: float = 0.03
    #: age-aware cells: a neighbour's Voronoi half-plane is shrunk by this fraction of the
    #: distance it may have rearranged since its message (agent.core.hearing, ref. [19])
    stale_shrink: float = 0.25
    #: age-aware cells: ... and by this fraction of delta_ij, how far apart the two robots'
    #: feedforwards take the midpoint between them (agent.core.hearing.feedforward_mismatch;
    #: 0.5: each of the pair takes half, so that the moved cells stay apart); 0 is the paper's
    mismatch_shrink: float = 0.5
    #: spread alarm (eq. 1, fourth term; docs/radio.md): warning and alarming value / r of the
    #: distance between the robot's region estimate and its farthest neighbour's
    spread_warning: float = 0.05
    spread_alarm: float = 0.5
    #: partitions (agent.core.hearing, "Partitions"; docs/lab.md): a neighbour silent for more
    #: than max_age steps inside the range is kept, held, this many steps more, and a robot
    #: that heard none of its neighbours for more than max_age steps holds; 0: forgotten
    silent_hold: int = 0

    def __post_init__(self) -> None:
        if self.n < 1:
            raise ValueError(f"n must be >= 1, got {self.n}")
        for name in ("r", "lead_force", "density"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not 0 < self.eta <= 1:
            raise ValueError(f"eta must be in (0, 1], got {self.eta}")
        if not self.n_alarm < self.n_warning:
            raise ValueError("n_alarm must be below n_warning")
        if not self.e_warning < self.e_alarm:
            raise ValueError("e_warning must be below e_alarm")
        if not 0.0 <= self.stale_warning < self.stale_alarm:
            raise ValueError("stale_warning must be >= 0 and below stale_alarm")
        if not 0.0 <= self.spread_warning < self.spread_alarm:
            raise ValueError("spread_warning must be >= 0 and below spread_alarm")
        if not 0.0 <= self.stale_shrink <= 1.0:
            raise ValueError(f"stale_shrink must be in [0, 1], got {self.stale_shrink}")
        if not 0.0 <= self.mismatch_shrink <= 1.0:
            raise ValueError(f"mismatch_shrink must be in [0, 1], got {self.mismatch_shrink}")
        if self.max_age < 0:
            raise ValueError(f"max_age must be >= 0, got {self.max_age}")
        if self.silent_hold < 0:
            raise ValueError(f"silent_hold must be >= 0, got {self.silent_hold}")
        if self.silent_hold and not self.max_age:
            raise ValueError("silent_hold needs max_age >= 1 (age-aware neighbours)")
        if self.cell_margin < 0 or self.cell_margin >= 0.5:
            raise ValueError(f"cell_margin must be in [0, 0.5), got {self.cell_margin}")
        if math.isnan(self.kp):
            object.__setattr__(self, "kp", 1.2 * self.lead_force)  # Sec. V
        if math.isnan(self.td):
            object.__setattr__(self, "td", math.sqrt(self.n) / 5.0)  # Sec. V
        if self.flood_max_age == 0:
            object.__setattr__(self, "flood_max_age", auto_flood_max_age(self.n))

    @classmethod
    def for_swarm(cls, n: int, area: float = 1.0, **overrides: float) -> Params:
        """The paper's parameters for n robots over a region whose largest area is ``area``."""
        known = {f.name for f in fields(cls)}
        unknown = set(overrides) - known
        if unknown:
            raise ValueError(f"unknown parameter(s): {', '.join(sorted(unknown))}")
        overrides.setdefault("r", default_radius(n, area))
        return cls(n=n, **overrides)  # type: ignore[arg-type]

    def with_(self, **changes: float) -> Params:
        """A copy with some fields changed."""
        return replace(self, **changes)  # type: ignore[arg-type]


def auto_flood_max_age(n: int) -> int:
    """A hop age that exceeds the swarm's diameter in hops.

    With r = 3 sqrt(A/(n pi)) the hop count between the most distant robots grows like
    sqrt(n) (Assumption 2); elongated regions need a few times more, hence the factor.
    """
    return max(8, math.ceil(4.0 * math.sqrt(n)))
