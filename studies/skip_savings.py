"""What skipping saves on the default case (issue 4, item 4): docs/benchmarks/skip_savings.csv.

Runs cases/chute_fully_developed.yaml as it is and with one thing changed at a time:

* ``exact_guess_continuation``: the exact (eps = 0) 1D solution as the guess and the
  continuation in eps from 1e-2 (what the chute did before the regularised guess);
* ``whole_width``: geometry.symmetry false (no half domain);
* ``inertia_on`` / ``inertia_off``: solver.inertia (the convective term vanishes in a
  fully developed chute, but its assembly costs);
* ``no_output``: output.vtk false and no profiles.

Each variant runs ``--repeats`` times, interleaved, after one warm-up run (forms compiled);
the CSV holds the medians and each variant's run and Newton-solve times over the
default's, measured in the same session. Usage:

    OMP_NUM_THREADS=1 python studies/skip_savings.py [--repeats 3] [--out docs/benchmarks]
"""

from __future__ import annotations

import solver.environment  # noqa: F401  (MPI before dolfinx)

import argparse
import csv
import os
import statistics
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

import solver.guess
from solver.case import Case, load_case
from solver.rheology import RheologyError
from solver.simulate import run_case

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "cases" / "chute_fully_developed.yaml"


@contextmanager
def without_regularised_guess() -> Iterator[None]:
    """The guess falls back to the exact 1D solution, the solve to the continuation."""
    def unavailable(*args: Any, **kwargs: Any):
        raise RheologyError("regularised guess switched off for the benchmark")
    original = solver.guess.regularised_chute
    solver.guess.regularised_chute = unavailable
    try:
        yield
    finally:
        solver.guess.regularised_chute = original


def variant(change: Callable[[dict], None]) -> Case:
    data = load_case(DEFAULT).model_dump(mode="json")
    change(data)
    return Case.model_validate(data)


VARIANTS: dict[str, tuple[Callable[[dict], None], Callable[[], Any]]] = {
    "default": (lambda d: None, nullcontext),
    "exact_guess_continuation": (lambda d: None, without_regularised_guess),
    "whole_width": (lambda d: d["geometry"].update(symmetry=False), nullcontext),
    "inertia_off": (lambda d: d["solver"].update(inertia=False), nullcontext),
    "no_output": (lambda d: d["output"].update(vtk=False, profiles=[]), nullcontext),
}

def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks")
    args = parser.parse_args()
    cases = {name: variant(change) for name, (change, _) in VARIANTS.items()}
    runs: dict[str, list[dict]] = {name: [] for name in VARIANTS}
    with tempfile.TemporaryDirectory() as tmp:
        run_case(cases["default"], Path(tmp) / "warmup")
        for k in range(args.repeats):
            for name, (_, context) in VARIANTS.items():
                with context():
                    summary = run_case(cases[name], Path(tmp) / f"{name}_{k}")
                runs[name].append(summary)
                print(f"{name:26s} {summary['wall_time_s']:6.2f} s  "
                      f"{summary['newton_iterations']:3d} its  "
                      f"cost {summary['cost_in_linear_solves']:5.1f}", flush=True)
    load = os.getloadavg()[0]

    def median(name: str, key: str, within: str | None = None) -> float:
        return statistics.median(s[within][key] if within else s[key] for s in runs[name])

    reference_wall = median("default", "wall_time_s")
    reference_solve = median("default", "solve_time_s", "newton")
    rows = []
    for name in VARIANTS:
        wall, solve = median(name, "wall_time_s"), median(name, "solve_time_s", "newton")
        rows.append({
            "variant": name, "dofs": runs[name][0]["dofs"],
            "newton_iterations": runs[name][0]["newton_iterations"],
            "wall_time_s": round(wall, 3),
            "solve_time_s": round(solve, 3),
            "initial_guess_time_s": round(median(name, "initial_guess_time_s"), 3),
            "linear_solve_time_s": round(median(name, "linear_solve_time_s"), 4),
            "cost_in_linear_solves": round(median(name, "cost_in_linear_solves"), 2),
            "wall_time_ratio_to_default": round(wall / reference_wall, 3),
            "solve_time_ratio_to_default": round(solve / reference_solve, 3),
            "repeats": args.repeats, "load_average_1min": round(load, 2)})
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "skip_savings.csv").open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    for row in rows:
        print(row)


if __name__ == "__main__":
    main()
