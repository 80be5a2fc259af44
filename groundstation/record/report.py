"""``swarm gs report FILE.mcap``: a mission's summary, Fig. 1-style PNG, CSV and Markdown, from
its recording alone.

The metrics are recomputed from what the swarm sent (``/mission``, ``/truth``, the agents'
``/agent/<i>/telemetry``, the ground station's ``/ground/ack`` and ``/alive``), in the order
the recorder received it, by :class:`groundstation.record.derive.Derivation`: the ``Monitor`` of
``swarm up``, on the functions of ``netsim.sim.metrics`` the simulator uses, polled after every
received sample on its receive time, as the recorder does live (so the rows are the same).
The recording's own ``/derived/metrics`` channel is not read.  The run's seed, step budget,
CVT tolerance and fault come from the MCAP metadata ``run`` (``swarm up --record`` writes
it), else the simulator's defaults.

A recording cut short (SIGKILL, power loss) is read up to the last whole chunk and reported
with a note.  Exit code: 0 mission success, 1 mission failure, 2 bad input (a missing file,
not MCAP, no mission, no step).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.records import Channel, DataEnd, Footer, Message, Metadata

from agent.net.topics import TELEMETRY
from groundstation.analysis.summary import format_summary
from groundstation.record.derive import Derivation, RunInfo
from groundstation.record.recorder import UsageError, _Parser, mcap_records, open_mcap
from netsim.sim.evaluation import Summary
from netsim.sim.simulator import SimResult, write_metrics_csv

RUN_METADATA = "run"  #: the MCAP metadata record with the run's settings (``RunInfo``)
#: the topics the report reads (the rest of the recording is for viewers), and telemetry
INPUT_TOPICS = ("/mission", "/truth", "/ground/ack", "/alive")
_TELEMETRY = TELEMETRY.mcap_pattern()
#: what the recorder writes itself besides each received sample (not one of its events): its
#: stats carry the wall clock of a flush, ahead of the samples still queued, so they must not
#: move the replay's clock
_WRITTEN_BY_RECORDER = ("/derived/", "/scene/", "/recorder/")


@dataclass
class Recording:
    """The readable part of an MCAP file, in file order (the order the recorder wrote)."""

    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    #: (topic, log ns, data) of every sample the recorder received, in its order; data only
    #: for the topics the report reads (:data:`INPUT_TOPICS`, telemetry), else None
    messages: list[tuple[str, int, bytes | None]] = field(default_factory=list)
    complete: bool = False  #: read to the end of the data section
    stopped_by: str = ""  #: why reading stopped early


def _wanted(topic: str) -> bool:
    return topic in INPUT_TOPICS or _TELEMETRY.fullmatch(topic) is not None


def _received(topic: str) -> bool:
    """Whether messages on ``topic`` are samples the recorder received (after each of which
    its live metrics were polled), not its decoded mirrors, metrics or scenes."""
    return not (topic.endswith("/decoded") or topic.startswith(_WRITTEN_BY_RECORDER))


def read_recording(path: Path) -> Recording:
    """Every message the report needs, and the metadata; raises UsageError when ``path`` is not
    a readable MCAP file.  A file cut short gives its whole chunks, ``complete`` False."""
    out = Recording(path)
    with open_mcap(path) as f:
        records = mcap_records(f, path)
        topics: dict[int, str] = {}
        try:
            for record in records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = topics.get(record.channel_id, "")
                    if _received(topic):
                        data = record.data if _wanted(topic) else None
                        out.messages.append((topic, record.log_time, data))
                elif isinstance(record, Metadata):
                    out.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, DataEnd | Footer):
                    out.complete = True
                    break
        except Exception as exc:  # a cut or corrupt tail: McapError, EOFError, zstd, struct
            out.stopped_by = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        if not out.complete and not out.stopped_by:
            out.stopped_by = "no end of data"
    return out


@dataclass
class Report:
    result: SimResult
    run: RunInfo
    swarm: str
    note: str  #: "" for a complete recording of a whole mission


def replay(recording: Recording) -> Report:
    """The mission's result, recomputed from the recording (raises UsageError without a
    mission or without a single step)."""
    try:
        run = RunInfo.from_metadata(recording.metadata.get(RUN_METADATA, {}))
    except ValueError as exc:
        raise UsageError(f"{recording.path}: {exc}") from None
    derivation = Derivation(run=run, joined="gap" in recording.metadata)
    for topic, log_ns, data in recording.messages:  # as the recorder took them live
        now_s = log_ns / 1e9
        if data is None:
            pass  # a sample the metrics do not read; the clock still moves
        elif topic == "/alive":
            try:
                change = json.loads(data)
                derivation.on_alive(str(change["key"]), bool(change["alive"]), now_s)
            except (ValueError, KeyError, TypeError):
                pass  # not a liveliness change this recorder wrote: no effect on the metrics
        else:
            derivation.on_sample(topic, data, now_s)
        derivation.poll(now_s)
    monitor = derivation.monitor
    cut = "" if recording.complete else f" (cut short: {recording.stopped_by})"
    if monitor is None:
        raise UsageError(f"{recording.path}: no valid mission on /mission{cut}")
    steps = monitor.result.metrics["step"]
    if not steps:
        raise UsageError(f"{recording.path}: no step to report (no truth and telemetry of step 0)"
                         + cut)  # fmt: skip
    notes = []
    if not recording.complete:
        notes.append(f"the recording was cut short ({recording.stopped_by}); read up to there")
    failure = ""
    if not monitor.done():
        failure = f"the recording ends at step {steps[-1]}, before the mission's end"
        notes.append(failure)
    result = monitor.finish(derivation.removed, derivation.removed_at, failure)
    return Report(result, run, monitor.spec.swarm, "; ".join(notes))


# ----------------------------------------------------------------------------------------
# outputs


def _pct(x: object) -> str:
    return f"{100 * float(x):.1f}%"  # type: ignore[arg-type]


def markdown(report: Report, summary: Summary, source: Path, files: dict[str, Path]) -> str:
    """The short Markdown report; links are relative to the report's folder."""
    r = report.result
    cfg = r.config
    v = np.asarray(r.metrics["v"], dtype=float)
    run = report.run
    if r.removed:
        faults = f"robots {', '.join(map(str, r.removed))} removed after step {r.removed_at}"
    else:
        faults = "none"
    if run.fault_fraction is not None:
        faults += (
            f" (scenario: {run.fault_fraction:.0%} of the robots at progress "
            f"{run.fault_at_progress:g})"
        )
    success = "yes" if summary["success"] else f"no: {summary['failure']}"
    rows = [
        ("scenario", run.scenario or "(not recorded)"),
        ("robots", f"{summary['robots_start']} -> {summary['robots_end']}"),
        ("method", f"{summary['method']}, eta = {float(summary['eta']):g}"),
        ("seed", str(run.seed) if run.seed is not None else "(not recorded)"),
        ("success", success),
        ("steps", str(summary["steps"])),
        ("coverage (cells)", f"mean {_pct(summary['coverage_mean'])}, "
                             f"min {_pct(summary['coverage_min'])}"),
        ("coverage (disks)", f"mean {_pct(summary['coverage_disk_mean'])}, "
                             f"min {_pct(summary['coverage_disk_min'])}"),
        ("n_min / r", f"{float(summary['n_min']):.3f}"),
        ("e_max / r", f"{float(summary['e_max']):.3f}"),
        ("v (leg / step)", f"mean {float(np.mean(v)):.4f}, max {float(np.max(v)):.4f}"),
        ("disconnected steps", str(summary["disconnected_steps"])),
        ("collisions", str(summary["collisions"])),
        ("faults", faults),
        ("r, CVT tolerance", f"{cfg.params.r:.4f}, {cfg.cvt_tolerance:g}"),
    ]  # fmt: skip
    lines = [
        f"# Mission report: {run.scenario or 'mission'}, {summary['method']}, "
        f"n = {summary['robots_start']}",
        "",
        f"From `{source.name}` (swarm `{report.swarm}`). The metrics are recomputed from the "
        "recording's mission, truth and telemetry with the simulator's functions "
        "(`swarm gs report`), not read from its `/derived` channel.",
    ]
    if report.note:
        lines += ["", f"**Note:** {report.note}."]
    lines += ["", "| | |", "|---|---|", *(f"| {k} | {v} |" for k, v in rows), ""]
    if "png" in files:
        lines += [f"![the mission]({files['png'].name})", ""]
    lines += [f"Per-step metrics: [{files['csv'].name}]({files['csv'].name})", ""]
    return "\n".join(lines)


def write_report(report: Report, source: Path, out: Path, plot: bool = True) -> Summary:
    """CSV, PNG and Markdown into ``out``; the summary (as ``swarm sim --json``) with their
    paths, and ``note`` when there is one."""
    out.mkdir(parents=True, exist_ok=True)
    stem = source.stem
    result = report.result
    summary = result.summary()
    files = {"csv": write_metrics_csv(result.metrics, out / f"{stem}.csv")}
    if plot:
        from groundstation.analysis.plots import mission_figure  # matplotlib: only for the PNG

        cfg = result.config
        title = (
            f"{report.run.scenario or 'mission'}: {cfg.method.value}, n={cfg.params.n}, "
            f"eta={summary['eta']:g}  (from {source.name})"
        )
        files["png"] = mission_figure(result, out / f"{stem}.png", title=title)
    md = out / f"{stem}.md"
    md.write_text(markdown(report, summary, source, files))
    files["md"] = md
    summary["csv"] = str(files["csv"])
    if "png" in files:
        summary["png"] = str(files["png"])
    summary["md"] = str(md)
    if report.note:
        summary["note"] = report.note
    return summary


# ----------------------------------------------------------------------------------------
# command line


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="swarm gs report", description=__doc__.splitlines()[0])
    p.add_argument("file", type=Path, help="the MCAP recording")
    p.add_argument("--out", type=Path, help="folder for CSV, PNG, Markdown (default: the file's)")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list[:1] == ["report"]:  # as ``swarm gs report ...``
        args_list = args_list[1:]
    try:
        args = build_parser().parse_args(args_list)
        report = replay(read_recording(args.file))
        out = args.out if args.out is not None else args.file.parent
        summary = write_report(report, args.file, out, plot=not args.no_plot)
    except UsageError as exc:
        print(f"swarm gs: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary))
    else:
        print(format_summary(summary))
        print(f"{'md':<18} {summary['md']}")
        if report.note:
            print(f"note               {report.note}")
    return 0 if report.result.success else 1


if __name__ == "__main__":
    sys.exit(main())
