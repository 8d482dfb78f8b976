"""The ``rovid`` command line."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any, Callable

from drivers.errors import DriverError

log = logging.getLogger("rovid")


def _add_cell_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=("sim", "real"), default="sim", help="sim (pybullet) or real hardware")
    p.add_argument("--config", metavar="FILE", help="cell.toml (required for --backend real)")
    p.add_argument("--arm", choices=("xarm6", "ur5", "dual"), help="sim only: which shipped sim cell (default xarm6)")


def _report(args: argparse.Namespace, measure: Callable[[], dict[str, Any]], show: Callable[[dict[str, Any]], None],
            keys: tuple[str, ...] | None = None) -> dict[str, Any]:
    """Run ``measure`` with C-level stdout kept off ours, then print JSON (``--json``) or text."""
    from rovid.console import print_json, stdout_to_stderr

    with stdout_to_stderr():
        report = measure()
    if args.json:
        print_json(report if keys is None else {k: report[k] for k in keys})
    else:
        show(report)
    return report


def _check_tasks(names: list[str]) -> None:
    from rovid.tasks import TASKS

    unknown = sorted(set(names) - set(TASKS))
    if unknown:
        raise DriverError(f"--task: no sim task {unknown}; tasks are {', '.join(TASKS)}")


def cmd_doctor(args: argparse.Namespace) -> int:
    from rovid.backends import build_cell, resolve_config
    from rovid.doctor import print_report, run_doctor

    report = _report(args, lambda: run_doctor(build_cell(resolve_config(args.backend, args.config, args.arm))), print_report)
    return 0 if report["ok"] else 1


def cmd_bench_control(args: argparse.Namespace) -> int:
    from rovid.bench_control import print_control_report, run_control_bench

    _report(args, lambda: run_control_bench(args.rate, args.seconds, args.arm, busy=not args.idle), print_control_report)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from rovid.demo import print_demo, run_demo
    from rovid.sketch_synth import Style

    if args.backend != "sim":
        raise DriverError("rovid demo draws its own sketch on a sim scene: use --backend sim (real cells take jobs from tablets)")
    _check_tasks([args.task])
    info = _report(args, lambda: run_demo(args.task, Path(args.out), args.seed, Style(args.style)), print_demo,
                   keys=("task", "success", "steps", "plan", "timings_ms", "report_dir"))
    return 0 if info["success"] else 1


def cmd_bench_tasks(args: argparse.Namespace) -> int:
    from rovid.demo import print_task_bench, run_task_bench
    from rovid.sketch_synth import Style

    _check_tasks(args.task or [])
    styles = [Style.GEOMETRIC, Style.LOOSE] if args.style == "both" else [Style(args.style)]
    _report(args, lambda: run_task_bench(args.trials, styles, args.task or None), print_task_bench)
    return 0


def run_daemon_cmd(args: argparse.Namespace) -> int:
    from rovid.daemon import DaemonConfig, run_daemon
    from rovid.zenoh_config import config_from_args

    config = DaemonConfig(backend=args.backend, config=args.config, journal=args.journal, zenoh=config_from_args(args),
                          skip_motion=args.skip_motion, preview_hz=args.preview_hz, keep_payloads=args.keep_payloads)
    return run_daemon(config)


def _non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    from rovid.client import add_client_parsers
    from rovid.zenoh_config import add_zenoh_args

    parser = argparse.ArgumentParser(
        prog="rovid", description="rovid: command a robot arm by drawing on its camera image. "
        "With --backend and no command it runs the daemon in the foreground.")
    parser.add_argument("--log-level", default=None, choices=("debug", "info", "warning", "error"))
    parser.add_argument("--backend", choices=("sim", "real"), help="run the daemon on this backend")
    parser.add_argument("--config", metavar="FILE", help="the daemon's cell.toml (required for --backend real)")
    parser.add_argument("--journal", default="rovid-journal.sqlite", metavar="PATH", help="the job journal (SQLite)")
    parser.add_argument("--preview-hz", type=float, default=0.5, help="camera preview rate [Hz], 0 = off")
    parser.add_argument("--skip-motion", action="store_true", help="plan jobs without moving (dry runs, API benchmarks)")
    parser.add_argument("--keep-payloads", type=_non_negative_int, default=1000, metavar="N",
                        help="keep the sketches of the newest N finished jobs in the journal (default 1000); "
                             "older jobs keep their records, hashes, plans and events")
    add_zenoh_args(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    add_client_parsers(sub)

    doctor = sub.add_parser("doctor", help="connect to every arm and camera, read once, print a health table")
    _add_cell_args(doctor)
    doctor.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    doctor.set_defaults(func=cmd_doctor)

    bench = sub.add_parser("bench", help="measure a part of rovid and print numbers (and --json)")
    benches = bench.add_subparsers(dest="bench", metavar="BENCH", required=True)
    control = benches.add_parser("control", help="the control loop on the sim cell, in real time, other core busy")
    control.add_argument("--rate", type=float, default=20.0, help="control rate [Hz] (20, 50, 100 or 125)")
    control.add_argument("--seconds", type=float, default=10.0, help="how long to run [s]")
    control.add_argument("--arm", choices=("xarm6", "ur5"), default="xarm6")
    control.add_argument("--idle", action="store_true", help="leave the other core idle")
    control.add_argument("--json", action="store_true")
    control.set_defaults(func=cmd_bench_control)

    demo = sub.add_parser("demo", help="build a sim scene, draw a sketch, run the whole pipeline, write a report")
    demo.add_argument("--backend", choices=("sim", "real"), default="sim")
    demo.add_argument("--task", default="move_to_spot", help="a task of the sim suite (README lists them)")
    demo.add_argument("--out", default="rovid-demo", help="report folder (default ./rovid-demo)")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--style", choices=("geometric", "loose"), default="geometric")
    demo.add_argument("--json", action="store_true")
    demo.set_defaults(func=cmd_demo)

    tasks = benches.add_parser("tasks", help="the sim task suite: success rates, path and final errors")
    tasks.add_argument("--trials", type=int, default=20, help="seeds per task and style")
    tasks.add_argument("--style", choices=("geometric", "loose", "both"), default="both")
    tasks.add_argument("--task", action="append", help="only this task (repeatable)")
    tasks.add_argument("--json", action="store_true")
    tasks.set_defaults(func=cmd_bench_tasks)

    from rovid.keypoints_cli import add_bench_keypoints_parser, add_keypoints_parser, run_bench_keypoints, run_keypoints

    from rovid.bench_api import add_bench_api_parser
    from rovid.calibrate_cli import add_calibrate_parser, run_calibrate

    add_calibrate_parser(sub).set_defaults(func=run_calibrate)

    add_bench_api_parser(benches)
    add_keypoints_parser(sub).set_defaults(func=run_keypoints)
    add_bench_keypoints_parser(benches).set_defaults(func=run_bench_keypoints)
    return parser


def main(argv: list[str] | None = None) -> int:
    from rovid.client import NoAnswer
    from rovid.logs import setup_logging

    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None and args.backend is not None:
        args.func, args.command = run_daemon_cmd, "daemon"
    setup_logging(args.log_level or ("info" if args.command == "daemon" else "warning"))
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except (DriverError, NoAnswer) as e:
        print(f"rovid {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
