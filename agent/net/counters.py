"""What one robot process dropped or missed, by reason (sent with every telemetry sample).

In agent.net because the inbox counts what it drops; the runtime loop and pacers count the rest."""

from __future__ import annotations

from dataclasses import dataclass, fields


@dataclass(slots=True)
class Counters:
    """What the robot dropped or missed, by reason (sent with every telemetry sample)."""

    rx_malformed: int = 0  #: rx batches / tx messages that did not decode
    rx_spoofed: int = 0  #: direct mode: a tx whose key names another sender than the payload
    rx_foreign: int = 0  #: messages of robots outside the mission
    #: messages that moved farther than possible since their sender's last (plausibility)
    rx_implausible: int = 0
    rx_stale: int = 0  #: lockstep: batches for a step already computed
    clock_malformed: int = 0
    clock_stale: int = 0
    clock_jump: int = 0  #: lockstep: ticks ahead of the next step, refused until confirmed
    mission_malformed: int = 0
    mission_rejected: int = 0  #: valid, but not for this swarm / robot, or a second mission
    #: waypoint revisions flooded by a neighbour, newer than the robot's, without the mission
    #: server's seal (agent.codec.plan_seal): made up, not the server's
    plan_unsealed: int = 0
    cmd_malformed: int = 0
    cmd_stale: int = 0  #: operator commands older than a newer one they would undo (replays)
    timeouts_rx: int = 0  #: lockstep: stepped without the rx batch (deadline)
    timeouts_position: int = 0  #: stepped on an older vehicle position (deadline)
    skipped_steps: int = 0  #: lockstep: ticks jumped over; realtime: periods missed
    deadline_missed: int = 0  #: realtime: steps that finished after their period
    steps: int = 0
    fence_clamped: int = 0  #: targets the geofence moved (agent.core.safety)
    step_clamped: int = 0  #: targets the max step distance moved
    holds: int = 0  #: times the robot started holding (a silent vehicle or Zenoh link)
    tx_repeated: int = 0  #: lockstep: broadcasts sent again, no tick having come (a relay restart)
    events_dropped: int = 0  #: inputs the full event queue turned away (events.EVENT_LIMIT)

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}
