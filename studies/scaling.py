"""Scaling benchmark: cost of a Newton iteration and peak memory against the number of dofs.

Not part of the test run. The fully developed chute of cases/chute_fully_developed.yaml
(W = 50 d, delta = 25 deg), 0.01 m long, with every mesh size divided by a refinement
factor r (cell 2e-3/r, wall cells 5e-4/r: about 1.4e3 r^2 dofs), solved from the exact
1D solution for one continuation stage at eps_hat = 1e-2 (the Newton iterations of
every later stage cost the same), from the case's own guess (the regularised 1D
solution at that eps). Each size runs in its own process (peak RSS is per
process); per size it reports the time per Newton iteration (the stage's wall time over
its iterations) and, at the converged state, the best of three of: residual assembly,
Jacobian assembly, factorisation + solve (MUMPS; with --linear-solver iterative: PC
set-up + Krylov solve).

    python studies/scaling.py table          # sizes 1e3 .. 1e6, writes docs/benchmarks/
    python studies/scaling.py ranks --refine 12   # 1 vs 2 ranks, twice, appends ranks.csv
    python studies/scaling.py one --refine 4      # one size, prints one JSON line

Each row records the machine's load average (`uptime`) when it started: the machine
is shared, so compare rows of one run.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "benchmarks"
REFINEMENTS = (1.0, 2.9, 9.0, 13.0, 28.5)      # ~1.4e3, 1e4, 1e5, 2e5, 1e6 dofs
COLUMNS = ("ranks", "refine", "dofs", "cells", "newton_iterations", "time_per_iteration_s",
           "residual_assembly_s", "jacobian_assembly_s", "factor_solve_s", "linear_iterations",
           "peak_rss_mb_max_rank", "peak_rss_mb_all_ranks", "bytes_per_dof", "load_1min",
           "linear_solver")


def load_average() -> float:
    return os.getloadavg()[0]


def chute_case(refine: float, linear_solver: str):
    from solver.case import Case, load_case

    data = load_case(ROOT / "cases" / "chute_fully_developed.yaml").model_dump(mode="json")
    data["name"] = f"scaling_r{refine:g}"
    data["geometry"]["length"] = 0.01
    data["mesh"].update(cell_size=2e-3 / refine, wall_cell_size=5e-4 / refine)
    data["solver"] = {"linear_solver": linear_solver,
                      "continuation": {"start": 1e-2},
                      "regularization": {"shear_rate_eps": 1e-2, "slip_eps": 1e-2}}
    data["output"] = {"vtk": False, "profiles": []}
    return Case.model_validate(data)


def best_of(repeats: int, action, comm, prepare=lambda: None) -> float:
    """Shortest of ``repeats`` wall times of ``action`` (slowest rank), each after an
    untimed ``prepare``."""
    from mpi4py import MPI

    times = []
    for _ in range(repeats):
        prepare()
        comm.Barrier()
        start = time.perf_counter()
        action()
        times.append(comm.allreduce(time.perf_counter() - start, op=MPI.MAX))
    return min(times)


def one(refine: float, linear_solver: str) -> dict:
    """Measure one size (this process; under mpirun, all ranks)."""
    import solver.environment  # noqa: F401

    from mpi4py import MPI

    from solver.guess import initial_guess
    from solver.newton import ContinuationSolver, EpsSchedule
    from solver.runs import chute_reference
    from solver.scenes import build_scene
    from solver.simulate import build_forms
    from solver.snes import NewtonOptions

    comm = MPI.COMM_WORLD
    load = load_average()
    case = chute_case(refine, linear_solver)
    ref = chute_reference(case)
    scene = build_scene(case, comm, ref)
    forms = build_forms(case, scene)
    accurate = initial_guess(case, scene, forms, ref)
    with ContinuationSolver(forms, NewtonOptions.from_solver(case.solver),
                            EpsSchedule.from_solver(case.solver)) as solver:
        result = solver.solve(initial_state_is_limit=not accurate)
        if not result.converged:
            raise RuntimeError(f"refine {refine}: {result.message}")
        snes, problem = solver.snes.snes, solver.snes.problem
        x, b, A = problem.x, problem.b, problem.A
        P = problem.P_mat or A
        ksp = snes.getKSP()
        dx = x.duplicate()
        residual = best_of(3, lambda: snes.computeFunction(x, b), comm)
        jacobian = best_of(3, lambda: snes.computeJacobian(x, A, P), comm)

        def factor_solve() -> None:
            ksp.setOperators(A, P)
            ksp.setUp()
            ksp.solve(b, dx)
        # a fresh Jacobian before each: its new values make setUp refactorise
        linear = best_of(3, factor_solve, comm, lambda: snes.computeJacobian(x, A, P))
        linear_its = ksp.getIterationNumber()
        dx.destroy()
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    row = {"ranks": comm.size, "refine": refine, "dofs": forms.dofs,
           "cells": forms.mesh.topology.index_map(2).size_global,
           "newton_iterations": result.total_iterations,
           "time_per_iteration_s": result.wall_time_s / result.total_iterations,
           "residual_assembly_s": residual, "jacobian_assembly_s": jacobian,
           "factor_solve_s": linear, "linear_iterations": linear_its,
           "peak_rss_mb_max_rank": comm.allreduce(peak_mb, op=MPI.MAX),
           "peak_rss_mb_all_ranks": comm.allreduce(peak_mb),
           "load_1min": load, "linear_solver": linear_solver}
    row["bytes_per_dof"] = row["peak_rss_mb_all_ranks"] * 2**20 / row["dofs"]
    return row


def run_one(refine: float, ranks: int, linear_solver: str) -> dict:
    """``one`` in a fresh process (under mpirun for ranks > 1)."""
    python = sys.executable
    command = [python, __file__, "one", "--refine", str(refine), "--linear-solver", linear_solver]
    if ranks > 1:
        command = [str(Path(python).parent / "mpirun"), "-n", str(ranks), *command]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    result = subprocess.run(command, capture_output=True, text=True, env=env, cwd=ROOT)
    if result.returncode != 0:
        raise RuntimeError(result.stderr[-3000:])
    return json.loads(result.stdout.strip().splitlines()[-1])


def write_csv(path: Path, rows: list[dict], append: bool = False) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    new = not (append and path.exists())
    with path.open("a" if append else "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=COLUMNS)
        if new:
            writer.writeheader()
        for row in rows:
            writer.writerow({k: row[k] for k in COLUMNS})


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    dofs = np.array([r["dofs"] for r in rows], dtype=float)
    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(10, 4))
    for key, label in (("time_per_iteration_s", "Newton iteration"),
                       ("residual_assembly_s", "residual assembly"),
                       ("jacobian_assembly_s", "Jacobian assembly"),
                       ("factor_solve_s", "factorisation + solve")):
        ax_t.loglog(dofs, [r[key] for r in rows], "o-", label=label)
    ax_t.loglog(dofs, rows[-1]["time_per_iteration_s"] * dofs / dofs[-1], "k:", label="∝ dofs")
    ax_t.set_xlabel("dofs"), ax_t.set_ylabel("wall time [s]"), ax_t.legend(fontsize=8)
    ax_m.loglog(dofs, [r["peak_rss_mb_all_ranks"] for r in rows], "o-")
    ax_m.set_xlabel("dofs"), ax_m.set_ylabel("peak RSS [MB]")
    fig.suptitle("fully developed chute, 1 rank, MUMPS")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=("one", "table", "ranks"))
    parser.add_argument("--refine", type=float, default=12.0)
    parser.add_argument("--refinements", type=float, nargs="*", default=list(REFINEMENTS))
    parser.add_argument("--linear-solver", default="mumps", choices=("mumps", "iterative"))
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    if args.mode == "one":
        row = one(args.refine, args.linear_solver)
        from mpi4py import MPI
        if MPI.COMM_WORLD.rank == 0:
            print(json.dumps(row))
        return
    if args.mode == "table":
        rows = []
        for refine in args.refinements:
            rows.append(run_one(refine, 1, args.linear_solver))
            print(json.dumps(rows[-1]), flush=True)
        write_csv(OUT / "scaling.csv", rows)
        plot(rows, OUT / "scaling.png")
        return
    for _ in range(args.repeats):            # ranks: 1 then 2, repeated
        for ranks in (1, 2):
            row = run_one(args.refine, ranks, args.linear_solver)
            print(json.dumps(row), flush=True)
            write_csv(OUT / "ranks.csv", [row], append=True)


if __name__ == "__main__":
    main()
