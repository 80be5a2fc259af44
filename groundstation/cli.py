"""``swarm``: the operator's command line.

Every subcommand parses its flags into values, runs, and returns an exit code: 0 success,
1 mission failure, 2 bad input (one line on stderr naming what and why, no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from agent.core.controller import Method
from groundstation.analysis.summary import format_summary
from groundstation.args import (
    UsageError,
    add_radio_arguments,
    eta,
    eta_list,
    methods,
    positive_int,
    radio_from_args,
    robot_count,
    robot_counts,
    scenario_path,
    step_count,
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, not usage + error
        raise UsageError(f"{self.prog}: {message}")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; ``up``'s flags only when ``command`` is ``up`` or None (they import the
    whole launcher, scipy included: a second of start-up that ``swarm sim`` need not pay)."""
    parser = _Parser(prog="swarm", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sim = sub.add_parser("sim", help="simulate one mission in-process (lockstep)")
    sim.add_argument("scenario", help="scenario file, or a shipped scenario's name")
    sim.add_argument("--method", type=Method, choices=list(Method), default=Method.PROPOSED)
    sim.add_argument("--eta", type=eta, help="proposed: prudency; baselines: constant speed")
    sim.add_argument("-n", type=robot_count, help="robots (default: the scenario's)")
    sim.add_argument("--seed", type=int, help="random seed (default: the scenario's)")
    sim.add_argument("--max-steps", type=step_count, help="default: the scenario's")
    sim.add_argument("--out", type=Path, default=Path("out"), help="folder for CSV and PNG")
    sim.add_argument("--no-plot", action="store_true", help="skip the PNG")
    sim.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    sim.add_argument(
        "--vectorised",
        action="store_true",
        help="step all robots at once (netsim.sim.batch: same result as per robot, faster; "
        "not with an impaired radio or age-aware neighbours)",
    )
    add_radio_arguments(sim, realtime=False)

    exp = sub.add_parser("experiment", help="the paper's experiments")
    exp_sub = exp.add_subparsers(dest="experiment", required=True, parser_class=_Parser)
    fig3 = exp_sub.add_parser("fig3", help="Fig. 3: methods x n x seeds, table and PNG")
    fig3.add_argument("--scenario", default="corridor")
    fig3.add_argument("--n", type=robot_counts, default=None, help="comma list, default 10..300")
    fig3.add_argument("--etas", type=eta_list, default=None, help="default 0.2,0.4,0.6")
    fig3.add_argument("--seeds", type=positive_int, default=1, help="seeds per cell")
    fig3.add_argument("--methods", type=methods, default=list(Method))
    fig3.add_argument("--lloyd-max-n", type=int, default=50, help="Lloyd only up to this n")
    fig3.add_argument("--workers", type=positive_int, default=None)
    fig3.add_argument("--out", type=Path, default=Path("out/fig3"))
    radio = exp_sub.add_parser("radio", help="loss x latency: methods on an impaired radio")
    radio.add_argument("--quick", action="store_true", help="loss 0,30,50%% x latency 0..2")
    radio.add_argument("--scenarios", default="corridor,two_rooms", help="comma list")
    radio.add_argument("--n", type=robot_counts, default=None, help="comma list, default 20,50")
    radio.add_argument("--seeds", type=positive_int, default=2, help="seeds per cell")
    radio.add_argument(
        "--methods", type=methods, default=[Method.PROPOSED, Method.FF14], help="comma list"
    )
    radio.add_argument("--workers", type=positive_int, default=None)
    radio.add_argument(
        "--out",
        type=Path,
        default=Path("out/radio"),
        help="folder; its radio-runs.csv grows run by run, and runs already in it are reused",
    )
    radio.add_argument(
        "--table-only", action="store_true", help="no new run: the table of the runs in --out"
    )

    up = sub.add_parser("up", help="the whole swarm as real processes")
    if command in (None, "up"):
        # here, as every sim-only import of this module: the agent's install (no sim extra)
        # runs ``swarm agent`` through this module, and up needs scipy (test_install.py)
        from groundstation.launch.up import add_arguments as add_up_arguments

        add_up_arguments(up)
    for name, (_module, text) in PROCESSES.items():  # listed for --help; run by main()
        sub.add_parser(name, help=f"{text} (swarm {name} --help)", add_help=False)
    return parser


#: subcommands that are whole processes with their own flags: ``swarm NAME ...`` runs
#: ``MODULE.main(...)`` (also runnable as ``python -m MODULE``)
PROCESSES = {
    "agent": ("agent.main", "one robot: core step + Zenoh links + its MAVLink vehicle"),
    "vehicles": ("netsim.vehicle.main", "the MAVLink vehicle emulator (publishes the truth)"),
    "netsim": ("netsim.radio.relay", "the range-gated radio relay and the lockstep clock"),
    "router": ("groundstation.launch.router", "an embedded Zenoh router"),
    "keys": ("groundstation.keys", "the keystore: a CA, an identity per process, access control"),
    "lab": ("netsim.lab.command", "the network lab: `swarm lab clean` removes crashed runs' hosts"),
    "gs": (
        "groundstation.gs",
        "ground station: mission, waypoint, start/pause/resume/abort, status, serve, record, "
        "recover, report",
    ),
}


#: the modules of the ``sim`` extra (pyproject.toml): a plain ``pip install .`` is the agent's
#: install and lacks them
SIM_MODULES = frozenset({"shapely", "scipy", "matplotlib", "tqdm", "mcap", "foxglove"})


def _missing_extra(exc: ModuleNotFoundError) -> bool:
    """Say which extra a command needs instead of a traceback (True when it was that)."""
    name = (exc.name or "").split(".")[0]
    if name not in SIM_MODULES:
        return False
    print(
        f"error: this command needs the simulation extra (pip install 'cvt-swarm[sim]'): "
        f"no module {name!r}",
        file=sys.stderr,
    )
    return True


def _process_main(name: str, argv: Sequence[str]) -> int:
    module = importlib.import_module(PROCESSES[name][0])
    return int(module.main(list(argv)))


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list and args_list[0] in PROCESSES:
        try:
            return _process_main(args_list[0], args_list[1:])
        except KeyboardInterrupt:
            return 130
        except ModuleNotFoundError as exc:
            if _missing_extra(exc):
                return 2
            raise
    try:
        args = build_parser(args_list[0] if args_list else None).parse_args(args_list)
        if args.command == "sim":
            return cmd_sim(args)
        if args.command == "experiment":
            return cmd_radio(args) if args.experiment == "radio" else cmd_fig3(args)
        if args.command == "up":
            from groundstation.launch.up import cmd_up  # the sim extra (see build_parser)

            return cmd_up(args)
        raise UsageError(f"unknown command {args.command}")
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # ScenarioError and parameter errors: already one line
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except ModuleNotFoundError as exc:
        if _missing_extra(exc):
            return 2
        raise


def _load(text: str):
    from netsim.scenario.loader import load_scenario  # shapely: the sim extra

    return load_scenario(scenario_path(text))


def cmd_sim(args: argparse.Namespace) -> int:
    scenario = _load(args.scenario)  # first: a bad file is told before the heavy imports
    from tqdm import tqdm  # the sim extra, as the simulator's scipy

    from netsim.sim.simulator import SimConfig, run, write_metrics_csv

    n = args.n or scenario.n
    eta = args.eta
    overrides = {"eta": eta} if (eta is not None and args.method is Method.PROPOSED) else {}
    radio, radio_overrides = radio_from_args(args)
    params = scenario.mission_params(n=n, **overrides, **radio_overrides)
    config = SimConfig(
        trajectory=scenario.trajectory,
        params=params,
        method=args.method,
        seed=scenario.seed if args.seed is None else args.seed,
        constant_eta=eta if eta is not None else 0.1,
        fault=scenario.fault,
        max_steps=args.max_steps or scenario.max_steps,
        cvt_tolerance=scenario.cvt_tolerance,
        vectorised=args.vectorised,
        radio=radio,
    )
    with tqdm(
        total=config.max_steps,
        desc=f"{scenario.name} n={n}",
        unit="step",
        disable=None,
        leave=False,
        file=sys.stderr,
    ) as bar:
        result = run(config, on_step=lambda _k: bar.update(1))
    summary = result.summary()
    args.out.mkdir(parents=True, exist_ok=True)
    stem = f"{scenario.name}-{args.method.value}-n{n}"
    summary["csv"] = str(write_metrics_csv(result.metrics, args.out / f"{stem}.csv"))
    if not args.no_plot:
        from groundstation.analysis.plots import mission_figure  # matplotlib: only for the PNG

        title = f"{scenario.name}: {args.method.value}, n={n}, eta={summary['eta']:g}"
        summary["png"] = str(mission_figure(result, args.out / f"{stem}.png", title=title))
    if args.json:
        print(json.dumps(summary))
    else:
        print(format_summary(summary))
    return 0 if result.success else 1


def cmd_fig3(args: argparse.Namespace) -> int:
    scenario = _load(args.scenario)  # first: a bad file is told before the heavy imports
    from tqdm import tqdm  # the sim extra, as the experiments' scipy and matplotlib

    from groundstation.analysis.experiment import (
        DEFAULT_ETAS,
        DEFAULT_NS,
        markdown_table,
        run_sweep,
        table_rows,
        trials_for,
        write_csv,
    )
    from groundstation.analysis.plots import fig3_figure

    seeds = [scenario.seed + i for i in range(args.seeds)]
    trials = trials_for(
        args.n or DEFAULT_NS, args.etas or DEFAULT_ETAS, seeds, args.methods, args.lloyd_max_n
    )
    with tqdm(total=len(trials), desc="fig3", unit="cell", disable=None, file=sys.stderr) as bar:
        outcomes = run_sweep(scenario, trials, args.workers, on_done=lambda _o: bar.update(1))
    rows = table_rows(outcomes)
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, args.out / "fig3.csv")
    table = markdown_table(rows)
    (args.out / "fig3.md").write_text(table + "\n")
    fig3_figure(rows, args.out / "fig3.png")
    print(table)
    print(f"\nwrote {args.out / 'fig3.csv'}, {args.out / 'fig3.md'}, {args.out / 'fig3.png'}")
    return 0


def cmd_radio(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from groundstation.analysis import radio_sweep as rs
    from groundstation.analysis.experiment import write_csv

    names = [t.strip() for t in args.scenarios.split(",") if t.strip()]
    for name in names:
        scenario_path(name)  # a scenario that does not exist: one line, exit code 2
    losses, lats = (
        (rs.QUICK_LOSSES, rs.QUICK_LATENCIES) if args.quick else (rs.LOSSES, rs.LATENCIES)
    )
    trials = rs.trials_for(names, args.methods, args.n or rs.NS, args.seeds, losses, lats)
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        log = rs.RunLog(args.out / "radio-runs.csv")
    except (ValueError, KeyError) as exc:
        raise UsageError(
            f"{args.out / 'radio-runs.csv'}: not a radio sweep's runs ({exc})"
        ) from None
    todo = [] if args.table_only else [t for t in trials if t not in log.done]
    with tqdm(total=len(todo), desc="radio", unit="run", disable=None, file=sys.stderr) as bar:

        def done(outcome: rs.RadioOutcome) -> None:
            log.add(outcome)
            bar.update(1)

        rs.run_sweep(todo, args.workers, on_done=done)
    outcomes = [log.done[t] for t in trials if t in log.done]
    if not outcomes:
        raise UsageError(f"{args.out / 'radio-runs.csv'}: no run of this grid yet")
    rows = rs.table_rows(outcomes)
    write_csv(rows, args.out / "radio.csv")
    table = rs.markdown_table(rows)
    (args.out / "radio.md").write_text(table + "\n")
    rs.radio_figure(rows, args.out / "radio.png")
    print(table)
    print(f"wrote {args.out / 'radio.csv'}, {args.out / 'radio.md'}, {args.out / 'radio.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
