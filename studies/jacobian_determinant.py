"""The Jacobian's determinant along a run's walks, outside the test run.

    PYTHONPATH=. python studies/jacobian_determinant.py CASE ... [--out determinant.csv]

Each case is run as ``granflow run`` would (``solver.simulate.run_case``); after every
Newton stage that converged, the Jacobian at the converged state is assembled and factored
again by MUMPS with its determinant on (ICNTL(33)): its sign and base-2 exponent, and an
inverse-iteration estimate of its smallest eigenvalue's modulus (``INVERSE_ITERATIONS``
solves from a random vector). A sign change between two converged stages says a real
eigenvalue crossed zero between them: the discrete solution branch passed a singular point
(a fold or a bifurcation), which a step-by-step walk in eps cannot see otherwise. The stage
solves are wrapped (``SnesProblem.solve``); the run's own results are unchanged. One rank.
"""

from __future__ import annotations

import solver.environment  # noqa: F401  (MPI before dolfinx)

import argparse
import tempfile
from pathlib import Path

from solver import snes
from solver.case import load_case
from solver.simulate import SolveFailed, run_case
from studies.silo_before import write_csv

INVERSE_ITERATIONS = 15


def determinant(problem: snes.SnesProblem) -> tuple[float, int, float]:
    """(mantissa, base-2 exponent, smallest |eigenvalue| estimate) of the Jacobian at the
    problem's current state."""
    nonlinear, solver = problem.problem, problem.snes
    x, b, A = nonlinear.x, nonlinear.b, nonlinear.A
    P = nonlinear.P_mat or A
    ksp = solver.getKSP()
    factor = ksp.getPC().getFactorMatrix()      # the Newton solves' MUMPS factor
    factor.setMumpsIcntl(33, 1)                 # from the next factorisation on: det too
    solver.computeFunction(x, b)
    solver.computeJacobian(x, A, P)             # a new matrix state: factored again
    ksp.setOperators(A, P)
    ksp.setUp()
    v, w = x.duplicate(), x.duplicate()
    v.setRandom()
    v.normalize()
    for _ in range(INVERSE_ITERATIONS):
        ksp.solve(v, w)
        growth = w.norm()
        w.copy(v)
        v.scale(1.0 / growth)
    v.destroy()
    w.destroy()
    return factor.getMumpsRinfog(12), factor.getMumpsInfog(34), 1.0 / growth


def recorded(case_path: Path, rows: list[dict]):
    """``SnesProblem.solve`` that appends one row per converged stage of this case."""
    solve = snes.SnesProblem.solve

    def solve_and_record(self: snes.SnesProblem, stage: int = 0) -> snes.StageRecord:
        record = solve(self, stage)
        if record.converged:
            mantissa, exponent, smallest = determinant(self)
            rows.append({"case": case_path.name, "stage": stage,
                         "eps_hat": self.forms.regularization[0],
                         "det_sign": "+" if mantissa > 0 else "-", "det_exponent2": exponent,
                         "smallest_eigenvalue_estimate": smallest})
            print(f"{case_path.name} stage {stage}: eps_hat {rows[-1]['eps_hat']:.4g}, "
                  f"det {rows[-1]['det_sign']} 2^{exponent}, |lambda|_min ~ {smallest:.3e}",
                  flush=True)
        return record
    return solve_and_record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=Path("determinant.csv"))
    args = parser.parse_args(argv)
    rows: list[dict] = []
    original = snes.SnesProblem.solve
    for case_path in args.cases:
        snes.SnesProblem.solve = recorded(case_path, rows)
        with tempfile.TemporaryDirectory() as out:
            try:
                run_case(load_case(case_path), Path(out))
            except SolveFailed as failure:
                print(f"{case_path.name}: {failure}", flush=True)
        snes.SnesProblem.solve = original
    write_csv(args.out, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
