"""The ground station's view of a running swarm: per-step metrics from truth and telemetry.

It judges each step exactly as ``netsim.sim.simulator.run`` does (``netsim.sim.evaluation``, on
the functions of ``netsim.sim.metrics``, fed the vehicles' true positions and the cells, n/d/e,
progress, v and o each robot reports), so ``swarm up`` prints the same summary as
``swarm sim``, and a lockstep run gives the same numbers.

Lockstep: row k is computed once every robot expected at step k has sent its telemetry for
step k and the truth of its vehicle at stamp k has arrived; a robot whose report of k was lost
but who reported a later step skips the row (lost in flight), and once a later step's first
report came ``row_deadline_s`` ago, the row goes on without the robots still missing.
Realtime: a row every period T from the latest truth and telemetry of the robots that are
alive.  Where the rows are kept: ``groundstation.record.run_record``.
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from agent.codec.control import ControlError
from agent.codec.mission import MissionSpec, TimeMode
from agent.codec.telemetry import Telemetry
from agent.codec.truth import decode_truth
from agent.core.cell import Cell
from agent.core.controller import Method
from agent.core.units import from_ned_m
from agent.net import topics
from groundstation.record.run_record import MemoryRecord, RunRecord
from groundstation.record.sketch import QuantileSketch
from netsim.sim.evaluation import (
    MetricRow,
    at_final_cvt,
    inadmissible_move,
    measured_view,
    metric_row,
    outcome,
    region_progress,
    step_failure,
)
from netsim.sim.metrics import pair_stats
from netsim.sim.simulator import SimConfig, SimResult, constant_speed_schedule

Point = tuple[float, float]


@dataclass(frozen=True, slots=True)
class Row:
    """One computed step: who was in it and where, and how it was judged."""

    step: int
    live: tuple[int, ...]
    true_sigma: float
    at_cvt: bool
    metrics: MetricRow  #: the row of the metrics table (netsim.sim.evaluation.METRIC_COLUMNS)
    positions: np.ndarray  #: (n, 2): every robot's true position, NaN where not in ``live``
    cells: tuple[Cell, ...] = ()  #: the cells the robots in ``live`` computed, in that order


class Monitor:
    """Feed it truth, telemetry and liveliness; it computes rows, kept by its ``record``."""

    def __init__(
        self,
        spec: MissionSpec,
        sim_config: SimConfig,
        row_deadline_s: float = 10.0,
        record: RunRecord | None = None,
    ) -> None:
        self.spec = spec
        #: where the rows go (groundstation.record.run_record); the result has them after
        #: :meth:`finish`, and as they come only with the default MemoryRecord
        self.record: RunRecord = MemoryRecord() if record is None else record
        self.rows_computed = 0
        self.last_row_step = -1  #: the step of the latest row (-1: none yet)
        self.config = sim_config
        self.row_deadline_s = row_deadline_s
        self.result = SimResult(sim_config)
        self.n = spec.n
        self.lockstep = spec.time_mode is TimeMode.LOCKSTEP
        self.alive: set[int] = set()
        self.dead: set[int] = set()  #: lost or removed: out until revived (mark_dead)
        self.silent: set[int] = set()  #: liveliness token gone: out until it comes back
        self.joined_at: dict[int, int] = {}  #: a robot back (restarted): expected from then
        self.truth_at: dict[int, dict[int, Point]] = defaultdict(dict)  #: lockstep
        self.truth_latest: dict[int, tuple[int, Point]] = {}
        self.telemetry_at: dict[int, dict[int, Telemetry]] = defaultdict(dict)  #: lockstep
        self.telemetry_latest: dict[int, Telemetry] = {}
        self.first_seen_s: dict[int, float] = {}
        self.next_step = 0
        self.cvt_reached_at: int | None = None
        self.prev_region: np.ndarray | None = None
        self.malformed: dict[str, int] = defaultdict(int)
        self.left_out: dict[int, int] = defaultdict(int)
        self.skipped_rows: list[int] = []  #: lockstep steps of which nothing came
        #: every received message's latency and every step's duration, as counts in bounded
        #: buckets (a list of them grew with the run: docs/failures.md "Soak")
        self.latencies_ms = QuantileSketch()
        self.step_durations_s = QuantileSketch()
        self.schedule = (
            constant_speed_schedule(
                spec.mission.trajectory,
                sim_config.constant_eta,
                spec.mission.params.r,
                sim_config.max_steps + 1,
            )
            if spec.mission.method is not Method.PROPOSED
            else None
        )
        self.last_row_s = time.monotonic()
        self.first_row_s = self.latest_row_s = 0.0  #: monotonic time of the first, latest

    def set_mission(self, spec: MissionSpec) -> None:
        """A new waypoint revision (groundstation.operator.mission_server): the end is decided on
        it."""
        self.spec = spec
        self.config = replace(self.config, trajectory=spec.mission.trajectory)

    # -- events

    def on_alive(self, key: str, deleted: bool) -> None:
        parsed = topics.alive_of(key)
        if parsed is None or parsed[0] != "agent":
            return
        if deleted:
            self.alive.discard(parsed[1])
            self.silent.add(parsed[1])
        else:  # back (its session reconnected after a router restart): counted again
            self.alive.add(parsed[1])
            self.silent.discard(parsed[1])

    def mark_dead(self, robots: list[int]) -> None:
        self.dead.update(robots)
        self.alive.difference_update(robots)

    def revive(self, robot: int, from_step: int) -> None:
        """A lost robot back (its agent restarted): a member again, expected in the rows of
        ``from_step`` on (lockstep: the step after its first, whose truth it has)."""
        self.dead.discard(robot)
        self.silent.discard(robot)
        self.alive.add(robot)
        self.joined_at[robot] = from_step

    def on_truth(self, payload: bytes) -> None:
        try:
            stamp, items = decode_truth(payload)
        except ValueError:
            self.malformed["truth"] += 1
            return
        scale = self.spec.scale_m
        for index, north_m, east_m in items:
            if not 0 <= index < self.n:
                continue
            p = from_ned_m(north_m, east_m, scale)
            if self.lockstep and stamp >= self.next_step:
                self.truth_at[stamp][index] = p
            seen = self.truth_latest.get(index)
            if seen is None or stamp >= seen[0]:
                self.truth_latest[index] = (stamp, p)

    def on_telemetry(self, key: str, payload: bytes, now_s: float) -> None:
        try:
            t = topics.TELEMETRY.decode(key, payload)
        except ControlError:
            self.malformed["telemetry"] += 1
            return
        if not 0 <= t.robot < self.n:
            self.malformed["telemetry"] += 1
            return
        t = replace(t, received_s=now_s)
        self.latencies_ms.extend(t.rx_latency_ms)
        self.step_durations_s.add(t.step_s)
        self.telemetry_latest[t.robot] = t
        if self.lockstep and t.step >= self.next_step:
            self.telemetry_at[t.step][t.robot] = t
            self.first_seen_s.setdefault(t.step, now_s)

    # -- rows

    def expected(self, step: int | None = None) -> set[int]:
        """Who a row waits for (of ``step``; None: the next one)."""
        k = self.next_step if step is None else step
        out = set(range(self.n)) - self.dead - self.silent
        return {i for i in out if self.joined_at.get(i, 0) <= k}

    def poll(self, now_s: float) -> list[Row]:
        """The rows that became computable."""
        rows = []
        if self.lockstep:
            while True:
                k = self.next_step
                tele = self.telemetry_at.get(k, {})
                truth = self.truth_at.get(k, {})
                out = self.dead | self.silent
                members = [i for i in sorted(tele) if i in truth and i not in out]
                waiting = self.expected(k) - set(members)
                late = k in self.first_seen_s and now_s - self.first_seen_s[k] > self.row_deadline_s
                moved_on = self._moved_on(k, now_s)
                if (not members and moved_on) or (
                    waiting and late and self._reported_later(waiting, k)
                ):  # what is missing of it was lost in flight (a router restart): a row of
                    # part of the swarm would judge robots that did step on their absence
                    self.skipped_rows.append(k)
                    for kept in (self.telemetry_at, self.truth_at, self.first_seen_s):
                        kept.pop(k, None)
                    self.next_step = k + 1
                    continue
                # a row without some expected robot only once the swarm has stepped on without
                # it for the deadline: counted from step k's own reports, a router restart
                # that outlasts the deadline (its sessions reconnecting under load) would cut a
                # row of the robots whose reports came before the router died
                if not members or (waiting and not moved_on):
                    break
                for i in waiting:
                    self.left_out[i] += 1
                rows.append(self._row(k, members, {i: truth[i] for i in members}, tele))
                self.telemetry_at.pop(k, None)
                self.truth_at.pop(k, None)
                self.first_seen_s.pop(k, None)
                self.next_step = k + 1
                if self.done():
                    break
        elif now_s >= self.last_row_s + self.spec.period_s:
            self.last_row_s = now_s
            members = [
                i
                for i in sorted(self.alive & self.expected())
                if i in self.telemetry_latest and i in self.truth_latest
            ]
            if members and not self.rows_computed:  # the first row: everyone in
                first = min(t.received_s for t in self.telemetry_latest.values())
                if self.expected() - set(members) and now_s - first < self.row_deadline_s:
                    members = []
            if members:
                k = self.next_step
                truth = {i: self.truth_latest[i][1] for i in members}
                rows.append(self._row(k, members, truth, self.telemetry_latest))
                self.next_step = k + 1
        return rows

    def _row(
        self, k: int, live: list[int], truth: dict[int, Point], tele: dict[int, Telemetry]
    ) -> Row:
        """One step judged as ``netsim.sim.simulator.run`` judges it (``netsim.sim.evaluation``),
        on the reported numbers."""
        cfg = self.config
        p = cfg.params
        traj = cfg.trajectory
        live_pos = np.array([truth[i] for i in live])
        stats = pair_stats(live_pos, p.r, cfg.safety * p.r)
        sig = np.array([tele[i].progress for i in live])
        true_sigma = region_progress(k, sig, self.schedule)
        region = traj.vertices_at(true_sigma)
        reports = [tele[i] for i in live]
        view = measured_view(
            live_pos,
            stats.neighbours,
            region,
            p.r,
            [t.cell for t in reports],
            [t.e_i for t in reports],
            [t.d_i for t in reports],
            [t.v for t in reports],
            [t.o for t in reports],
        )
        at_cvt = at_final_cvt(
            true_sigma, sig, view.residual, traj.final, self.schedule, cfg.cvt_tolerance
        )
        if at_cvt and self.cvt_reached_at is None:
            self.cvt_reached_at = k
        metrics = metric_row(k, true_sigma, sig, stats, view, region, self.prev_region, p.r,
                             self.schedule)  # fmt: skip
        full = np.full((self.n, 2), np.nan)
        full[live] = live_pos
        self.record.keep(self.result, metrics, full)
        self.prev_region = region
        self.latest_row_s = time.monotonic()
        if not self.rows_computed:
            self.first_row_s = self.latest_row_s
        self.rows_computed += 1
        self.last_row_step = k
        # the row that reaches the CVT ends the mission before it is judged, as in the simulator
        failure = "" if k == self.cvt_reached_at else step_failure(k, stats)
        if failure and not self.result.failure:
            self.result.failure = failure
        self.last_row_s = time.monotonic() if self.lockstep else self.last_row_s
        return Row(k, tuple(live), true_sigma, at_cvt, metrics, full,
                   tuple(t.cell for t in reports))  # fmt: skip

    def done(self) -> bool:
        """The mission has ended: CVT over the final region, or the step budget spent."""
        if self.cvt_reached_at is not None:
            return True
        return self.next_step > self.config.max_steps

    def finish(self, removed: list[int], removed_at: int | None, failure: str = "") -> SimResult:
        """The result, as ``netsim.sim.simulator.run`` would have returned it; ``failure``: why
        the run stopped early, if it did (a step's own failure comes first)."""
        r = self.result
        self.record.fill(r)
        r.removed = sorted(removed)
        r.removed_at = removed_at
        end = outcome(
            self.cvt_reached_at,
            len(r.metrics["step"]),
            r.metrics["coverage_cell"],
            r.failure or failure or inadmissible_move(r.metrics),
            self.config.max_steps,
            self.config.min_coverage_mean,
        )
        r.success, r.steps, r.failure = end.success, end.steps, end.failure
        return r

    def _moved_on(self, k: int, now_s: float) -> bool:
        """Lockstep: whether the swarm stepped on past ``k`` long ago: a later step's first
        telemetry came more than the row deadline ago.  Then what of ``k`` is still missing
        will not come (lost in flight, or its robot is gone); without this the rows would
        wait for it forever."""
        later = [s for s in self.first_seen_s if s > k]
        return bool(later) and now_s - self.first_seen_s[min(later)] > self.row_deadline_s

    def _reported_later(self, robots: set[int], k: int) -> bool:
        """Lockstep: whether each of ``robots`` has reported a step after ``k`` (it stepped
        on: its report of ``k`` was lost, it did not stall)."""
        later = [tele for s, tele in self.telemetry_at.items() if s > k]
        return all(any(i in tele for tele in later) for i in robots)

    def report(self) -> dict[str, Any]:
        """Counters beyond the summary: what was dropped, who was left out, agent counters."""
        lat, dur, rows = self.latencies_ms, self.step_durations_s, self.rows_computed
        span_s = self.latest_row_s - self.first_row_s
        return {
            "rows": rows,
            "rows_per_s": (rows - 1) / span_s if rows > 1 and span_s > 0 else 0.0,
            "monitor_malformed": dict(self.malformed),
            "left_out": {str(i): c for i, c in sorted(self.left_out.items())},
            "skipped_rows": self.skipped_rows,
            "agent_counters": {
                str(i): t.counters for i, t in sorted(self.telemetry_latest.items())
            },
            "agent_link": {
                str(i): t.raw.get("link", {}) for i, t in sorted(self.telemetry_latest.items())
            },
            # the quantiles: within 0.5% of numpy's (groundstation.record.sketch)
            "rx_latency_ms": None
            if not lat.count
            else {"count": lat.count, "median": lat.quantile(0.5), "p99": lat.quantile(0.99)},
            "step_s": None
            if not dur.count
            else {"median": dur.quantile(0.5), "p99": dur.quantile(0.99)},
        }

