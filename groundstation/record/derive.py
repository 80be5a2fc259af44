"""The per-step metrics of a swarm from its recorded (or live) samples, one way for both.

:class:`Derivation` takes the swarm's samples by topic (the MCAP topic: ``/`` and the Zenoh
key relative to the swarm, :func:`agent.net.topics.relative`), in the order they arrived,
each with its receive time, and feeds a
:class:`groundstation.record.monitor.Monitor` exactly as ``swarm up`` does: the mission starts it,
truth and telemetry fill its steps (judged by ``netsim.sim.evaluation``), the ground station's
acknowledgements remove the robots it killed after their step, and a robot's liveliness end
counts only :data:`DEAD_GRACE_S` after it came.  The recorder runs it live
(``/derived/metrics``); ``swarm gs report`` runs it over a recording, with the receive times as
its clock, and so gets the same rows.

Time is seconds since the epoch (the receive times, ``time.time_ns()``), given by the caller,
never read here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TypeVar

from agent.codec.control import ControlError
from agent.codec.mission import MissionError, MissionSpec, decode_mission, same_but_plan
from agent.net import topics
from agent.net.topics import decode_ack
from groundstation.record.monitor import Monitor, Row
from groundstation.record.run_record import MemoryRecord, NoRecord
from netsim.scenario.loader import Fault
from netsim.sim.simulator import SimConfig

#: a robot's liveliness end counts only this long after it came: Zenoh delivers liveliness
#: ahead of queued data, so the robot's last samples may still be coming
DEAD_GRACE_S = 1.0
#: a lockstep step is computed without the robots still missing this long after its first data
ROW_DEADLINE_S = 11.0

_TELEMETRY = topics.TELEMETRY.mcap_pattern()
_AGENT_MISSION = topics.AGENT_MISSION.mcap_pattern()  #: a teleoperated revision (mission_server)


@dataclass(frozen=True)
class RunInfo:
    """What a recording says of the run beyond the mission (``swarm up --record`` writes it as
    the MCAP metadata ``run``); the defaults are ``SimConfig``'s."""

    scenario: str = ""
    seed: int | None = None
    max_steps: int | None = None
    cvt_tolerance: float | None = None
    fault_fraction: float | None = None
    fault_at_progress: float | None = None

    @staticmethod
    def from_metadata(meta: dict[str, str]) -> RunInfo:
        """From the MCAP metadata strings; raises ValueError naming a bad field."""
        return RunInfo(
            scenario=meta.get("scenario", ""),
            seed=_opt(meta, "seed", int),
            max_steps=_opt(meta, "max_steps", int),
            cvt_tolerance=_opt(meta, "cvt_tolerance", float),
            fault_fraction=_opt(meta, "fault_fraction", float),
            fault_at_progress=_opt(meta, "fault_at_progress", float),
        )


_T = TypeVar("_T", int, float)


def _opt(meta: dict[str, str], name: str, kind: type[_T]) -> _T | None:
    text = meta.get(name, "")
    if text == "":
        return None
    try:
        return kind(text)
    except ValueError:
        raise ValueError(f"run metadata {name}: not {kind.__name__}: {text!r}") from None


def sim_config(spec: MissionSpec, run: RunInfo) -> SimConfig:
    """The simulator's configuration of a mission as the swarm ran it."""
    m = spec.mission
    fault = None
    if run.fault_fraction is not None and run.fault_at_progress is not None:
        fault = Fault(fraction=run.fault_fraction, at_progress=run.fault_at_progress)
    defaults = SimConfig(m.trajectory, m.params)
    return SimConfig(
        trajectory=m.trajectory,
        params=m.params,
        method=m.method,
        seed=run.seed if run.seed is not None else defaults.seed,
        constant_eta=spec.constant_eta if spec.constant_eta is not None else 0.1,
        fault=fault,
        max_steps=run.max_steps if run.max_steps is not None else defaults.max_steps,
        cvt_tolerance=run.cvt_tolerance
        if run.cvt_tolerance is not None
        else defaults.cvt_tolerance,
        vehicle_scale_m=spec.scale_m,
    )


@dataclass
class Derivation:
    """Samples in, :class:`~groundstation.record.monitor.Row` s out (see the module's doc)."""

    run: RunInfo = field(default_factory=RunInfo)
    dead_grace_s: float = DEAD_GRACE_S
    row_deadline_s: float = ROW_DEADLINE_S
    monitor: Monitor | None = None
    malformed: dict[str, int] = field(default_factory=dict)  #: topic -> payloads dropped
    removed: list[int] = field(default_factory=list)  #: robots the acks removed, in order
    removed_at: int | None = None  #: the step of the first removal
    pending_dead: dict[str, float] = field(default_factory=dict)  #: alive key -> end time
    pending_removed: list[tuple[int, list[int]]] = field(default_factory=list)
    #: the recording began mid-mission (a restarted recorder's next segment,
    #: groundstation.launch.recording): lockstep rows from its first whole step, not step 0
    joined: bool = False
    #: liveliness seen before the mission (agents may declare theirs first): key -> (alive, t)
    early_alive: dict[str, tuple[bool, float]] = field(default_factory=dict)
    #: keep the run's per-step record for a summary (``swarm gs report``); the recorder,
    #: which writes each row as it comes, does not (groundstation.record.run_record)
    keep_rows: bool = True

    def on_sample(self, topic: str, payload: bytes, now_s: float) -> None:
        """A sample on MCAP topic ``topic`` (``/truth``, ``/agent/3/telemetry`` ...)."""
        try:
            if topic == "/mission" and self.monitor is None:
                self._start(payload)
            elif self.monitor is None:
                return
            elif topic == "/mission" or _AGENT_MISSION.fullmatch(topic):
                self._revise(topic, payload)
            elif topic == "/truth":
                self.monitor.on_truth(payload)
            elif _TELEMETRY.fullmatch(topic):
                key = topics.key(self.monitor.spec.swarm, topic[1:])
                self.monitor.on_telemetry(key, payload, now_s)
            elif topic == "/ground/ack":  # removed after row ack.step, as swarm up does
                ack = decode_ack(payload)
                removed = [i for i in ack.removed if 0 <= i < self.monitor.n]
                if removed:
                    self.pending_removed.append((ack.step, removed))
                    self.removed += removed
                    if self.removed_at is None:
                        self.removed_at = ack.step
        except ControlError:
            self.malformed[topic] = self.malformed.get(topic, 0) + 1

    def on_alive(self, key: str, alive: bool, now_s: float) -> None:
        """A liveliness change of a token :data:`agent.net.topics.ALIVE`."""
        if self.monitor is None:
            self.early_alive[key] = (alive, now_s)
            return
        if not alive:  # later: the router may deliver a token's end before its last data
            self.pending_dead.setdefault(key, now_s)
        else:
            self.pending_dead.pop(key, None)
            self.monitor.on_alive(key, False)

    def _start(self, payload: bytes) -> None:
        try:
            spec = decode_mission(payload)
        except MissionError:
            self.malformed["/mission"] = self.malformed.get("/mission", 0) + 1
            return
        record = MemoryRecord() if self.keep_rows else NoRecord()
        self.monitor = Monitor(spec, sim_config(spec, self.run), self.row_deadline_s, record)
        self.monitor.last_row_s = -math.inf  # realtime: the first row on our clock, not its own
        for key, (alive, at_s) in self.early_alive.items():
            self.on_alive(key, alive, at_s)
        self.early_alive.clear()

    def _revise(self, topic: str, payload: bytes) -> None:
        """A later waypoint revision, to every robot or to some (teleoperated): the end of the
        mission is decided on the newest, as ``swarm up``'s Monitor does."""
        assert self.monitor is not None
        try:
            spec = decode_mission(payload)
        except MissionError:
            self.malformed[topic] = self.malformed.get(topic, 0) + 1
            return
        if spec.revision > self.monitor.spec.revision and same_but_plan(self.monitor.spec, spec):
            self.monitor.set_mission(spec)

    def poll(self, now_s: float) -> list[Row]:
        """The rows the samples so far complete."""
        monitor = self.monitor
        if monitor is None:
            return []
        rows: list[Row] = []
        if self.joined and monitor.lockstep and not monitor.rows_computed:
            # rows from the first step the recording has whole (it began amid another): every
            # robot that reported the next step (in lockstep, all live robots finished this
            # one) has this one's telemetry and truth
            tele, truth = monitor.telemetry_at, monitor.truth_at
            whole = [k for k in tele if k + 1 in tele
                     and set(tele[k + 1]) <= set(tele[k]) & set(truth.get(k, {}))]  # fmt: skip
            if whole:
                monitor.next_step = max(monitor.next_step, min(whole))
        while True:  # removals due first, then the rows they complete, until nothing changes
            due = [a for a in self.pending_removed if a[0] < monitor.next_step]
            for ack in due:
                self.pending_removed.remove(ack)
                monitor.mark_dead(ack[1])
            gone = [k for k, t in self.pending_dead.items() if now_s - t >= self.dead_grace_s]
            for key in gone:
                del self.pending_dead[key]
                monitor.on_alive(key, True)
            rows += monitor.poll(now_s)
            if not (due or gone):
                return rows
