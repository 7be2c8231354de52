"""The Jacobian's assembly time per block and integral type, for sets of kernel compile
flags (``solver.kernel_compile_flags``), outside the test run.

    PYTHONPATH=. python studies/kernel_blocks.py CASE [--flags "-O2 -g0" ...]
                                                 [--out docs/decisions/kernel_blocks.csv]

The case's forms at its initial state (the guess) on its mesh; each block of the Jacobian
(velocity, pressure and multiplier rows and columns), split by integral type, compiled with
each flag set into a cache of its own (compilation not timed) and assembled ``REPEATS``
times: ms per assembly. Blocks under 0.1 ms with every flag set are left out.
"""

from __future__ import annotations

import solver.environment  # noqa: F401  (MPI before dolfinx)

import argparse
import tempfile
import time
from pathlib import Path

import dolfinx.fem.petsc
import ufl
from dolfinx import fem
from dolfinx.fem.forms import derivative_block
from dolfinx.jit import DOLFINX_DEFAULT_JIT_OPTIONS
from mpi4py import MPI

from solver.case import SolverOptions, load_case
from solver.progress import Progress
from solver.simulate import _set_up
from studies.silo_before import ROOT, write_csv

REPEATS = 5
FIELDS = ("velocity", "pressure", "multiplier")
DOLFINX_FLAGS = DOLFINX_DEFAULT_JIT_OPTIONS["cffi_extra_compile_args"][0]   # dolfinx's own
DEFAULT_FLAGS = (" ".join(DOLFINX_FLAGS), " ".join(SolverOptions().kernel_compile_flags))


def integrals(jacobian: list[list[ufl.Form | None]]):
    """(row, column, integral type, form) of every block's integrals of one type."""
    for i, row in enumerate(jacobian):
        for j, block in enumerate(row):
            if block is None or block.empty():
                continue
            for kind in sorted({it.integral_type() for it in block.integrals()}):
                yield i, j, kind, ufl.Form([it for it in block.integrals()
                                            if it.integral_type() == kind])


def assembly_ms(form: ufl.Form, flags: list[str], cache: Path) -> float:
    compiled = fem.form(form, jit_options={"cffi_extra_compile_args": flags,
                                           "cache_dir": str(cache)})
    matrix = dolfinx.fem.petsc.assemble_matrix(compiled)
    matrix.assemble()
    start = time.perf_counter()
    for _ in range(REPEATS):
        matrix.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(matrix, compiled)
        matrix.assemble()
    return 1e3 * (time.perf_counter() - start) / REPEATS


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("case", type=Path)
    parser.add_argument("--flags", action="append", help="one flag set, quoted")
    parser.add_argument("--out", type=Path, default=ROOT / "docs/decisions/kernel_blocks.csv")
    args = parser.parse_args(argv)
    flag_sets = args.flags or list(DEFAULT_FLAGS)
    run = _set_up(load_case(args.case), MPI.COMM_WORLD, Progress(), lambda text: None)
    forms = run.forms
    trials = [ufl.TrialFunction(f.function_space) for f in forms.unknowns]
    jacobian = derivative_block(forms.residual, forms.unknowns, trials)
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        for i, j, kind, form in integrals(jacobian):
            row = {"block": f"{FIELDS[i]}-{FIELDS[j]}", "integral": kind}
            for k, flags in enumerate(flag_sets):
                row[flags] = round(assembly_ms(form, flags.split(), Path(scratch) / str(k)), 2)
            if max(row[flags] for flags in flag_sets) >= 0.1:
                rows.append(row)
    rows.append({"block": "all", "integral": "",
                 **{flags: round(sum(r[flags] for r in rows), 1) for flags in flag_sets}})
    run.solver.close()
    write_csv(args.out, rows)
    for row in rows:
        print(row)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
