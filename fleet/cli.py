"""The ``fleet`` command line (console script ``fleet``, or ``python -m fleet``).

Subcommands (this issue; the ground-station commands come with later issues):

``fleet sim MISSION.toml --out DIR [--seed N] [--duration S] [--quiet] [--json] [--progress] [--no-plots]``
    Validate the mission, run it in one process (:func:`fleet.sim.run_mission`), write
    ``DIR/telemetry.csv``, ``DIR/summary.json``, ``DIR/mission.toml`` and ``DIR/plots/``
    (atomically: see :func:`fleet.report.write_outputs`), and print a summary table
    (or the summary as JSON with ``--json``).
``fleet validate MISSION.toml [--json]``
    Validate only, and describe what would run.

Exit status: 0 on success; 2 for an invalid mission, a bad option or an output directory
that cannot be used (nothing is written: the message on stderr names the file, the key,
the value and what was expected); 1 when the run itself fails; 130 after Ctrl-C (one
line on stderr; the outputs are written whole or not at all).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
from importlib.metadata import version
from pathlib import Path
from typing import Sequence

from vehicle_sim.mission import Mission, MissionError, load_mission

from .gcs_cli import add_subcommands  # ground station: run, launch, status, arm, ...
from .mission_check import coordination_lines, ineffective_keys
from .progress import Progress
from .report import (OutputDirError, check_out_dir, compute_summary, format_summary_table,
                     merge_extra, write_outputs)
from .sim import run_mission

__all__ = ["main", "build_parser", "EXIT_OK", "EXIT_FAILED", "EXIT_INVALID",
           "EXIT_INTERRUPTED"]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INVALID = 2
EXIT_INTERRUPTED = 130      # 128 + SIGINT, the shells' convention


def _version() -> str:
    try:
        return version("auv-fleet")
    except Exception:  # noqa: BLE001 - not installed (run from a checkout)
        return "0+unknown"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (importable for documentation and tests)."""
    parser = argparse.ArgumentParser(
        prog="fleet",
        description="Fleet autopilot supervisor for underactuated AUVs: simulate missions "
                    "(coordinated motion control after X. Xiang's thesis).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    sim = sub.add_parser("sim", help="run a mission in one process and write its outputs",
                         description="Run a mission in one process (no sockets), "
                                     "deterministic for a seed, and write telemetry.csv, "
                                     "summary.json and plots/ to DIR.")
    sim.add_argument("mission", metavar="MISSION.toml", help="mission file (docs/mission.md)")
    sim.add_argument("--out", metavar="DIR", required=True,
                     help="output directory (created; a previous run's outputs there are "
                          "replaced; any other non-empty directory is refused)")
    sim.add_argument("--seed", type=int, metavar="N", help="override [mission] seed")
    sim.add_argument("--duration", type=float, metavar="S",
                     help="override [mission] duration_s (s)")
    sim.add_argument("--quiet", action="store_true",
                     help="print nothing on success (errors still go to stderr)")
    sim.add_argument("--json", action="store_true",
                     help="print summary.json to stdout instead of the table")
    sim.add_argument("--progress", action="store_true",
                     help="draw the progress bar even when stderr is not a terminal")
    sim.add_argument("--no-plots", action="store_true", help="skip plots/*.png")

    val = sub.add_parser("validate", help="check a mission file and describe it",
                         description="Validate a mission file; print what would run.")
    val.add_argument("mission", metavar="MISSION.toml", help="mission file (docs/mission.md)")
    val.add_argument("--json", action="store_true", help="describe the mission as JSON")

    add_subcommands(sub)
    return parser


def _err(cmd: str, msg: str) -> None:
    print(f"fleet {cmd}: error: {msg}", file=sys.stderr)


def _warn(cmd: str, mission: Mission) -> None:
    for w in list(mission.warnings) + ineffective_keys(mission):
        print(f"fleet {cmd}: warning: {w}", file=sys.stderr)


def describe(mission: Mission) -> dict:
    """A JSON-ready description of a validated mission (``fleet validate --json``)."""
    return {
        "file": mission.file,
        "name": mission.name,
        "duration_s": mission.duration_s,
        "seed": mission.seed,
        "plant": mission.sim.plant.value,
        "physics_dt_s": mission.sim.physics_dt_s,
        "control_rate_hz": mission.sim.control_rate_hz,
        "log_rate_hz": mission.sim.log_rate_hz,
        "pace_quantum_s": mission.sim.pace_quantum_s,
        "path": {"type": mission.path_spec.type.value,
                 **{k: list(v) if isinstance(v, tuple) else v
                    for k, v in mission.path_spec.params.items()}},
        "current_m_s": list(mission.world.current_m_s),
        "vehicles": [
            {"id": v.id, "name": v.name, "controller": v.controller.value,
             "mode": v.mode.name, "model": v.model.name, "actuation": v.actuation.value,
             "start": {"x": v.start.x, "y": v.start.y, "psi": v.start.psi, "u": v.start.u,
                       "v": v.start.v, "r": v.start.r},
             "tau0": v.tau0}
            for v in mission.vehicles
        ],
        "coordination": coordination_lines(mission) or None,
        "warnings": list(mission.warnings) + ineffective_keys(mission),
    }


def _cmd_validate(args) -> int:
    try:
        mission = load_mission(args.mission)
    except MissionError as exc:
        _err("validate", str(exc))
        return EXIT_INVALID
    _warn("validate", mission)
    if args.json:
        print(json.dumps(describe(mission), indent=2))
        return EXIT_OK
    print(f"ok: {mission.file}: mission '{mission.name}', {len(mission.vehicles)} vehicle(s), "
          f"{mission.duration_s:g} s, seed {mission.seed}, {mission.sim.plant.value} plant, "
          f"path {mission.path_spec.type.value}")
    for v in mission.vehicles:
        s = v.start
        print(f"  id {v.id:3d} {v.name!r}: {v.controller.value} ({v.mode.name}), model "
              f"{v.model.name}, actuation {v.actuation.value}, start x {s.x:g} m, "
              f"y {s.y:g} m, psi {s.psi:.4g} rad, u {s.u:g} m/s")
    for line in coordination_lines(mission):
        print(line)
    return EXIT_OK


def _cmd_sim(args) -> int:
    try:
        mission = load_mission(args.mission).with_overrides(seed=args.seed,
                                                            duration_s=args.duration)
    except MissionError as exc:
        _err("sim", str(exc))
        return EXIT_INVALID
    try:
        check_out_dir(args.out)
    except OutputDirError as exc:
        _err("sim", str(exc))
        return EXIT_INVALID
    _warn("sim", mission)
    enabled = True if args.progress else (False if args.quiet else None)
    progress = Progress(mission.duration_s, label=mission.name, enabled=enabled)
    try:
        with progress:
            result = run_mission(mission, progress=progress)
        summary = compute_summary(result.telemetry, mission)
        merge_extra(summary, getattr(result, "summary_extra", None))
        out = write_outputs(args.out, mission, result.telemetry, summary,
                            plots=not args.no_plots)
    except KeyboardInterrupt:     # write_outputs removes its half-written work itself
        _err("sim", f"interrupted (Ctrl-C): nothing was written to {args.out}")
        return EXIT_INTERRUPTED
    except Exception as exc:  # noqa: BLE001 - report any failure of the run, exit 1
        traceback.print_exc(file=sys.stderr)
        _err("sim", f"run failed: {type(exc).__name__}: {exc} (nothing was written to "
                    f"{args.out})")
        return EXIT_FAILED
    if args.json:
        print(json.dumps(json.loads((out / "summary.json").read_text()), indent=2))
    elif not args.quiet:
        print(format_summary_table(summary))
        d = Path(out).resolve()
        print(f"\noutputs: {d / 'telemetry.csv'}, {d / 'summary.json'}"
              + ("" if args.no_plots else f", {d / 'plots'}/"))
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fleet`` console script; returns the exit status.

    A reader that closes standard output early (``fleet validate M.toml | head -1``) ends
    the command with status 1 and no traceback; what was being written is dropped."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return _dispatch(parser, args)
    except BrokenPipeError:
        # the interpreter's own flush at exit would raise again: stdout goes nowhere now
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return EXIT_FAILED


def _dispatch(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    if args.command == "sim":
        return _cmd_sim(args)
    if args.command == "validate":
        return _cmd_validate(args)
    if getattr(args, "gcs_handler", None) is not None:
        return args.gcs_handler(args)
    parser.error(f"unknown command {args.command!r}")  # pragma: no cover
    return EXIT_INVALID  # pragma: no cover


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
