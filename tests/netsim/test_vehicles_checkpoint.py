"""The vehicle emulator's checkpoint (netsim.vehicle.checkpoint) over real UDP: an emulator
closed mid-flight and a new one resumed from its file on the same ports is, to the agent's link
(agent.mavlink.link), the same vehicle: where it was, armed, in offboard, on its clock.

Emulators run on threads with ephemeral ports; every wait polls a condition with a timeout.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from harness import drive, emulator_thread

from agent.codec.truth import decode_truth
from agent.mavlink.autopilot import Mode, Phase
from agent.mavlink.link import ANSWER_WAIT_S, VehicleLink
from netsim.vehicle.autopilot import Autopilot, AutopilotConfig
from netsim.vehicle.checkpoint import load_checkpoint
from netsim.vehicle.config import TimeMode, VehiclesConfig
from netsim.vehicle.main import run

T_MS = 100


def _config(mode: TimeMode, checkpoint: Path, ports: tuple[int, ...] | None = None):
    return VehiclesConfig(
        initial_m=((10.0, 20.0), (-5.0, 3.0)), base_port=0, ports=ports, zenoh=None,
        time_mode=mode, period_ms=T_MS, rate_hz=50.0, down_m=-5.0, checkpoint=checkpoint,
    )  # fmt: skip


def _engaged(port: int, mode: TimeMode) -> VehicleLink:
    """The agent's link to the vehicle on ``port``, armed and in offboard (``--arm``); in
    realtime it keeps the setpoint stream up."""
    link = VehicleLink(f"udpout:127.0.0.1:{port}", 1)
    link.start_control(arm=True, keepalive=mode is TimeMode.REALTIME)
    drive(link, link.ready)
    return link


def test_a_resumed_lockstep_vehicle_is_where_it_was_armed_and_takes_the_unanswered_setpoint(
    tmp_path: Path,
) -> None:
    """Lockstep: two steps flown, the emulator closed, a setpoint sent while none runs (lost);
    the resumed emulator has the vehicle at its step time and target, armed in offboard;
    the link's repeat of the unanswered setpoint drives it on, exactly."""
    ckpt = tmp_path / "vehicles.json"
    with emulator_thread(_config(TimeMode.LOCKSTEP, ckpt)) as first:
        ports = tuple(first.ports)
        link = _engaged(ports[0], TimeMode.LOCKSTEP)
        for k, north in ((0, 11.5), (1, 12.25)):
            link.send_target(north, 20.0, -5.0, k * T_MS)
            drive(link, lambda k=k: (link.position() or (0, 0, -1))[2] == (k + 1) * T_MS)
    assert not link.repeat_unanswered(time.monotonic() + 2 * ANSWER_WAIT_S, T_MS)  # answered
    link.send_target(13.0, 20.0, -5.0, 2 * T_MS)  # nobody listens: lost
    doc = load_checkpoint(ckpt)
    with (
        link,
        emulator_thread(_config(TimeMode.LOCKSTEP, ckpt, ports), resume=doc) as second,
    ):
        assert second.ports == list(ports)
        v = second.vehicles[0]
        assert v.time_ms == 2 * T_MS and v.started
        assert second.positions()[0] == (12.25, 20.0, -5.0)  # where it was, exactly
        assert v.autopilot.armed and v.autopilot.mode is Mode.OFFBOARD
        assert second.vehicles[1].time_ms == 0 and not second.vehicles[1].autopilot.armed
        assert second.autopilot_totals() == first.autopilot_totals()  # commands, refusals...
        # the lost setpoint: unanswered, so sent again, with its stamp, and taken
        link.poll()  # as the agent's loop does first (the socket's refusal is read here)
        assert link.repeat_unanswered(time.monotonic() + ANSWER_WAIT_S, T_MS)
        drive(link, lambda: (link.position() or (0, 0, -1))[2] == 3 * T_MS)
        assert link.position() == (13.0, 20.0, 3 * T_MS)
        assert second.totals().stale == 0 and link.stats.repeated == 1
        # and a repeat of a setpoint it has is only answered: nothing moves
        link.send_target(13.0, 20.0, -5.0, 2 * T_MS)
        drive(link, lambda: second.totals().stale == 1)
        assert v.time_ms == 3 * T_MS and second.positions()[0] == (13.0, 20.0, -5.0)
        drive(link, lambda: link.stats.heartbeats_in >= 2)  # the new process's HEARTBEATs
        assert link.autopilot.phase is Phase.ENGAGED and link.autopilot.released is None


def test_a_resumed_realtime_vehicle_goes_on_from_its_clock_without_a_failsafe(
    tmp_path: Path,
) -> None:
    """Realtime: a vehicle flying toward its setpoint; the emulator closed for 1.5 s (longer
    than the 1 s offboard timeout); the resumed one starts where the checkpoint has it, its
    clock goes on from the checkpoint's millisecond (the gap is not time the vehicle lived),
    and the link's stream keeps it in offboard: no failsafe."""
    ckpt = tmp_path / "vehicles.json"
    with emulator_thread(_config(TimeMode.REALTIME, ckpt)) as first:
        ports = tuple(first.ports)
        link = _engaged(ports[0], TimeMode.REALTIME)
        link.send_target(60.0, 20.0, -5.0, 0)
        drive(link, lambda: (link.position() or (0.0,))[0] > 11.0)
    time.sleep(1.5)
    doc = load_checkpoint(ckpt)
    at_ms = doc["sim_ms"]
    resumed_s = time.monotonic()
    with (
        link,
        emulator_thread(_config(TimeMode.REALTIME, ckpt, ports), resume=doc) as second,
    ):
        drive(link, lambda: (link.position() or (0, 0, 0))[2] > at_ms + 500, 20.0)
        ap = second.vehicles[0].autopilot
        assert ap.armed and ap.mode is Mode.OFFBOARD and ap.counters.failsafes == 0
        assert link.autopilot.phase is Phase.ENGAGED
        lived_ms = (time.monotonic() - resumed_s) * 1000.0  # since the resume, at most
        assert link.position()[2] <= at_ms + lived_ms  # type: ignore[index]
    resumed = doc["vehicles"][0]
    assert resumed["position"][0] > 11.0 and resumed["velocity"][0] > 0  # in flight


def test_an_autopilot_state_round_trips() -> None:
    ap = Autopilot(AutopilotConfig(step_ms=T_MS))
    ap.armed, ap.mode, ap.target, ap.last_setpoint_ms = True, Mode.OFFBOARD, (1.0, 2.0, -3.0), 700
    ap.counters.commands = 3
    again = Autopilot(AutopilotConfig(step_ms=T_MS))
    again.restore(json.loads(json.dumps(ap.state())))
    assert again == ap


def test_a_checkpoint_that_does_not_fit_is_one_line_and_exit_2(tmp_path: Path) -> None:
    """Not JSON, NaN, another process's vehicles: ``swarm vehicles --resume-from`` exits 2
    with one line naming the file or what does not fit."""
    ckpt = tmp_path / "vehicles.json"
    with emulator_thread(_config(TimeMode.LOCKSTEP, ckpt)):
        pass
    good = json.loads(ckpt.read_text())
    cases = {
        "garbage": "{not json",
        "nan": ckpt.read_text().replace('"sim_ms":0', '"sim_ms":NaN'),
        "count": json.dumps({**good, "count": 3}),
        "position": json.dumps(
            {**good, "vehicles": [{**good["vehicles"][0], "position": [1, 2]}, good["vehicles"][1]]}
        ),
    }
    for name, text in cases.items():
        bad = tmp_path / f"{name}.json"
        bad.write_text(text)
        lines: list[str] = []
        assert run(_config(TimeMode.LOCKSTEP, ckpt), lines.append, resume_from=bad) == 2, name
        assert len(lines) == 1 and lines[0].startswith("error: checkpoint"), (name, lines)


def test_every_lockstep_truth_is_in_the_checkpoint_when_it_is_published(tmp_path: Path) -> None:
    """The relay ticks step k once every vehicle's truth of k is in, so a truth published
    before its state is written could let the swarm run a step ahead of a restarted vehicle,
    whose failsafe would then fire (netsim.vehicle.checkpoint): each truth's stamp is, when
    it goes out, at most each of its vehicles' time in the checkpoint file."""
    ckpt = tmp_path / "vehicles.json"
    behind: list[tuple[int, int, int]] = []
    stamps: list[int] = []

    def on_truth(payload: bytes) -> None:
        stamp, items = decode_truth(payload)
        times = {v["index"]: v["time_ms"] for v in load_checkpoint(ckpt)["vehicles"]}
        stamps.append(stamp)
        behind.extend((stamp, i, times[i]) for i, *_ in items if times[i] < stamp * T_MS)

    with emulator_thread(_config(TimeMode.LOCKSTEP, ckpt), publish_truth=on_truth) as emu:
        link = _engaged(emu.ports[0], TimeMode.LOCKSTEP)
        with link:
            for k in range(5):
                link.send_target(11.0 + k, 20.0, -5.0, k * T_MS)
                drive(link, lambda k=k: (link.position() or (0, 0, -1))[2] == (k + 1) * T_MS)
            drive(link, lambda: 5 in stamps)
    assert behind == []
