"""The `granflow` command line: run, sweep, validate, reference, figures.

Exit codes (DESIGN.md §5): 0 converged / valid, 2 invalid input, 3 no convergence.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rich.console import Console

from solver.case import CaseError, load_case, physical_checks

EXIT_OK, EXIT_INVALID, EXIT_FAILED = 0, 2, 3
console = Console(stderr=True, highlight=False)


def _load(path: str):
    """Validated case, or print one line per problem and exit 2."""
    try:
        return load_case(path)
    except CaseError as err:
        for line in err.problems:
            console.print(f"[red]error[/red] {line}", soft_wrap=True)
        sys.exit(EXIT_INVALID)


def _warn(path: str, case) -> None:
    for line in physical_checks(case)[1]:
        console.print(f"[yellow]warning[/yellow] {path}: {line}", soft_wrap=True)


def cmd_validate(args: argparse.Namespace) -> int:
    case = _load(args.case)
    _warn(args.case, case)
    console.print(f"{args.case}: valid ({case.geometry.kind} case {case.name!r})")
    return EXIT_OK


def cmd_reference(args: argparse.Namespace) -> int:
    from solver.runs import UnsupportedCase, run_reference

    case = _load(args.case)
    _warn(args.case, case)
    out = Path(args.out) if args.out else case.output_dir
    try:
        summary = run_reference(case, out)
    except UnsupportedCase as err:
        console.print(f"[red]error[/red] {args.case}: {err}", soft_wrap=True)
        return EXIT_INVALID
    console.print(f"1D reference ({summary['branch']} branch): p = {summary['pressure']:.6g} Pa, "
                  f"u_slip = {summary['slip_velocity']:.6g} m/s -> {out}")
    return EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    import solver.environment  # noqa: F401  (MPI before dolfinx)
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    root = comm.rank == 0
    case = _load(args.case)
    if root:
        _warn(args.case, case)
    out = Path(args.out) if args.out else case.output_dir
    from solver.simulate import SolveFailed, run_case
    from solver.progress import terminal_progress

    with terminal_progress(console, enabled=root) as progress:
        try:
            summary = run_case(case, out, comm, progress)
        except SolveFailed as err:
            if root:
                console.print(f"[red]failed[/red] {args.case}: {err} -> {out / 'summary.json'}",
                              soft_wrap=True)
                if err.summary.get("diagnosis"):
                    console.print(f"  {err.summary['diagnosis']['text']}", soft_wrap=True)
            return EXIT_FAILED
    if root:
        console.print(f"[green]converged[/green] {summary['newton_iterations']} Newton iterations, "
                      f"{summary['dofs']} dofs, {summary['wall_time_s']:.1f} s, mass flow rate "
                      f"{summary['mass_flow_rate']:.6g} {summary['mass_flow_rate_unit']} -> {out}",
                      soft_wrap=True)
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    import solver.environment  # noqa: F401  (MPI before dolfinx)
    from mpi4py import MPI

    from solver.sweep import SWEEP_CSV, Setting, run_sweep, sweep_cases

    comm = MPI.COMM_WORLD
    root = comm.rank == 0
    case = _load(args.case)
    try:
        settings = [Setting.parse(text) for text in args.set]
        cases = sweep_cases(case, args.case, settings)
    except ValueError as err:
        if root:
            console.print(f"[red]error[/red] {args.case}: {err}", soft_wrap=True)
        return EXIT_INVALID
    except CaseError as err:
        if root:
            for line in err.problems:
                console.print(f"[red]error[/red] {line}", soft_wrap=True)
        return EXIT_INVALID
    out = Path(args.out) if args.out else case.output_dir / "sweep"

    def on_run(index: int, row: dict) -> None:
        if not root:
            return
        warm = "warm start" if row.get("warm_start.converged") else "own guess"
        result = (f"[green]converged[/green] {row['newton_iterations']} its ({warm}), "
                  f"{row['wall_time_s']:.1f} s, mass flow rate {row['mass_flow_rate']:.6g}"
                  if row["status"] == "converged" else f"[red]failed[/red] {row['reason']}")
        console.print(f"[{index + 1}/{len(cases)}] {row['run']}: {result}", soft_wrap=True)

    rows = run_sweep(cases, out, comm, warm_start=not args.no_warm_start, on_run=on_run)
    failed = sum(row["status"] != "converged" for row in rows)
    if root:
        console.print(f"{len(rows) - failed}/{len(rows)} converged -> {out / SWEEP_CSV}")
    return EXIT_FAILED if failed else EXIT_OK


def cmd_figures(args: argparse.Namespace) -> int:
    import solver.environment  # noqa: F401  (MPI before dolfinx)
    from postprocess.report import FULL, QUICK, make_report
    from solver.simulate import SolveFailed

    try:
        results = make_report(args.out, QUICK if args.quick else FULL, args.runs,
                              say=lambda text: console.print(text, soft_wrap=True),
                              reuse=args.reuse)
    except SolveFailed as err:
        console.print(f"[red]failed[/red] a run of the report: {err}", soft_wrap=True)
        return EXIT_FAILED
    console.print(f"report: {Path(args.out) / 'report.md'} ({len(results['figures'])} figures, "
                  f"{results['wall_time_s']:.0f} s)")
    return EXIT_OK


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
    args = parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
