"""The `granflow` command line: run, sweep, validate, reference, plot, figures.

Exit codes (DESIGN.md §5): 0 converged / valid, 2 invalid input, 3 no convergence,
130 / 143 interrupted by SIGINT / SIGTERM, 1 internal error; on every rank the same, with
one message from rank 0 (``solver.faults``).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.text import Text

from solver.case import load_case, physical_checks
from solver.faults import EXIT_FAILED, EXIT_OK, Outcome, run_command
from solver.interrupts import safe_point

console = Console(stderr=True, highlight=False)
STYLES = {"error": "red", "failed": "red", "internal": "red", "interrupted": "yellow",
          "warning": "yellow", "converged": "green"}


def say(text: str) -> None:
    """Print a message to stderr, its first word coloured by kind (no rich markup, so a
    message may hold brackets)."""
    first, _, rest = text.partition(" ")
    style = STYLES.get(first)
    line = Text.assemble((first, style), " " + rest) if style and rest else Text(text)
    console.print(line, soft_wrap=True)


def _root() -> bool:
    from mpi4py import MPI

    return MPI.COMM_WORLD.rank == 0


def _load(path: str):
    """Validated case (CaseError if invalid); its warnings printed once (rank 0)."""
    case = load_case(path)
    if _root():
        for line in physical_checks(case)[1]:
            say(f"warning {path}: {line}")
    return case


def _with_safe_points(progress: Any, comm: Any) -> Any:
    """The run's progress callbacks, each first a ``safe_point`` (every rank calls them
    at the same points of a run: messages, Newton iterations, continuation stages)."""
    from solver.progress import Progress

    def checked(callback: Callable[..., None] | None) -> Callable[..., None]:
        def call(*args: Any) -> None:
            safe_point(comm)
            if callback is not None:
                callback(*args)
        return call

    return Progress(checked(progress.on_iteration), checked(progress.on_stage),
                    checked(progress.on_message))


def cmd_validate(args: argparse.Namespace) -> Outcome:
    case = _load(args.case)
    return Outcome(EXIT_OK, f"{args.case}: valid ({case.geometry.kind} case {case.name!r})")


def cmd_reference(args: argparse.Namespace) -> Outcome:
    from solver.case import CaseError
    from solver.runs import UnsupportedCase, run_reference

    case = _load(args.case)
    out = Path(args.out) if args.out else case.output_dir
    try:
        summary = run_reference(case, out)
    except UnsupportedCase as err:
        raise CaseError([f"{args.case}: {err}"]) from None
    return Outcome(EXIT_OK, f"1D reference ({summary['branch']} branch): p = "
                            f"{summary['pressure']:.6g} Pa, u_slip = "
                            f"{summary['slip_velocity']:.6g} m/s -> {out}")


def cmd_run(args: argparse.Namespace) -> Outcome:
    from mpi4py import MPI

    case = _load(args.case)                  # before dolfinx: an invalid case fails fast
    from solver.output import OutputFolder
    from solver.progress import terminal_progress
    from solver.simulate import SolveFailed, run_case

    comm = MPI.COMM_WORLD
    out = Path(args.out) if args.out else case.output_dir
    with terminal_progress(console, enabled=comm.rank == 0) as progress:
        try:
            summary = run_case(case, out, comm, _with_safe_points(progress, comm))
        except SolveFailed as err:
            text = (f"failed {args.case}: {err} -> "
                    f"{OutputFolder(out).failure_summary()}")
            if err.summary.get("diagnosis"):
                text += f"\n  {err.summary['diagnosis']['text']}"
            return Outcome(EXIT_FAILED, text)
    rate = f"{summary['mass_flow_rate']:.6g} {summary['mass_flow_rate_unit']}"
    return Outcome(EXIT_OK, f"converged {summary['newton_iterations']} Newton iterations, "
                            f"{summary['dofs']} dofs, {summary['wall_time_s']:.1f} s, mass flow "
                            f"rate {rate} -> {out}")


def cmd_sweep(args: argparse.Namespace) -> Outcome:
    from mpi4py import MPI

    from solver.case import CaseError
    from solver.sweep import SWEEP_CSV, Setting, run_sweep, sweep_cases

    comm = MPI.COMM_WORLD
    case = _load(args.case)
    try:
        settings = [Setting.parse(text) for text in args.set]
    except ValueError as err:
        raise CaseError([f"{args.case}: {err}"]) from None
    cases = sweep_cases(case, args.case, settings)
    out = Path(args.out) if args.out else case.output_dir / "sweep"

    def on_run(index: int, row: dict) -> None:
        if comm.rank != 0:
            return
        warm = "warm start" if row.get("warm_start.converged") else "own guess"
        result = (f"converged {row['newton_iterations']} its ({warm}), "
                  f"{row['wall_time_s']:.1f} s, mass flow rate {row['mass_flow_rate']:.6g}"
                  if row["status"] == "converged" else f"failed {row['reason']}")
        say(f"[{index + 1}/{len(cases)}] {row['run']}: {result}")

    from solver.progress import Progress

    rows = run_sweep(cases, out, comm, progress=_with_safe_points(Progress(), comm),
                     warm_start=not args.no_warm_start, on_run=on_run)
    failed = sum(row["status"] != "converged" for row in rows)
    return Outcome(EXIT_FAILED if failed else EXIT_OK,
                   f"{len(rows) - failed}/{len(rows)} converged -> {out / SWEEP_CSV}")


def cmd_plot(args: argparse.Namespace) -> Outcome:
    from postprocess.pictures import redraw

    path = redraw(Path(args.run_dir), Path(args.out) if args.out else None)
    return Outcome(EXIT_OK, f"{path}")


def cmd_figures(args: argparse.Namespace) -> Outcome:
    from postprocess.report import FULL, QUICK, make_report
    from solver.simulate import SolveFailed

    try:
        results = make_report(args.out, QUICK if args.quick else FULL, args.runs,
                              say=say, reuse=args.reuse)
    except SolveFailed as err:
        return Outcome(EXIT_FAILED, f"failed a run of the report: {err}")
    return Outcome(EXIT_OK, f"report: {Path(args.out) / 'report.md'} "
                            f"({len(results['figures'])} figures, {results['wall_time_s']:.0f} s)")


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="granflow", description=__doc__.splitlines()[0])
    sub = top.add_subparsers(dest="command", required=True)
    for name, func, text in (("run", cmd_run, "solve a case and write its results"),
                             ("validate", cmd_validate, "check a case file"),
                             ("reference", cmd_reference, "write the exact 1D chute solution")):
        p = sub.add_parser(name, help=text, description=text)
        p.add_argument("case", help="case file (YAML)")
        if name != "validate":
            p.add_argument("--out", help="output folder (default: output.dir of the case)")
        p.set_defaults(func=func)
    p = sub.add_parser("sweep", help="run a series of a case, one CSV of the summaries",
                       description="Run CASE for every value (every combination) of the --set "
                       "keys, each run from the previous solution; write <out>/sweep.csv.")
    p.add_argument("case", help="case file (YAML)")
    p.add_argument("--set", action="append", required=True, metavar="KEY.PATH=V1,V2,...",
                   help="case key and its values (repeat for a product)")
    p.add_argument("--out", help="output folder (default: <output.dir of the case>/sweep)")
    p.add_argument("--no-warm-start", action="store_true",
                   help="start every run from the case's own guess")
    p.set_defaults(func=cmd_sweep)
    text = "draw fields.png of a run from its solution.pvd and summary.json"
    p = sub.add_parser("plot", help=text, description=text)
    p.add_argument("run_dir", help="a run's output folder")
    p.add_argument("--out", help="picture file (default: RUN_DIR/fields.png)")
    p.set_defaults(func=cmd_plot)
    text = "run the chute sweeps and the silo, write the paper's figures and report.md"
    p = sub.add_parser("figures", help=text, description=text)
    p.add_argument("--out", default="docs/paper", help="report folder (default docs/paper)")
    p.add_argument("--runs", help="folder of the runs (default results/paper)")
    p.add_argument("--quick", action="store_true",
                   help="coarse meshes, three widths and angles, 2 + 2 flow rates, no silo")
    p.add_argument("--reuse", action="store_true",
                   help="redraw from the runs already in --runs where their case matches")
    p.set_defaults(func=cmd_figures)
    return top


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments, run the command on every rank, return the agreed exit code."""
    import solver.environment  # noqa: F401  (MPI before dolfinx)

    from mpi4py import MPI

    args = parser().parse_args(argv)
    source = getattr(args, "case", None) or getattr(args, "run_dir", None) or args.command
    keys = {"output.dir": "--out"} if getattr(args, "out", None) else {}
    return run_command(MPI.COMM_WORLD, lambda: args.func(args), source, keys, say,
                       at_safe_points=args.command in ("run", "sweep"))


if __name__ == "__main__":
    sys.exit(main())
