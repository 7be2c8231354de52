"""The sandglass's cost against its accuracy (issue 12's cost item), outside the test run.

    PYTHONPATH=. python studies/sandglass_cost.py [--out docs/silo/sandglass_cost] [--reuse]

1. One orifice (2 W = 0.6265, cases/sandglass.yaml) on the case's mesh scaled by
   ``MESH_SCALES`` (bulk and wall cells together; > 1 coarser) with ``solver.accuracy``
   1e-2, and on the case's mesh with the default 1e-3: per run the volume flux Q =
   m_dot / (rho_p phi_out), its difference from the finest run's, Newton iterations, dofs,
   the process's wall time (Python's start, mesh, forms, Newton, output) and the load.
2. The six orifices of the example on the coarsest mesh of part 1 whose Q is within
   ``ACCURACY`` of the finest run's, at accuracy 1e-2: the table's total time.

Every run is one `granflow run` (``studies.silo_before.run_one``), no error estimate, no VTK,
no picture: the rate is what is timed. Writes ``cost.csv``, ``orifices.csv`` and ``cost.png``
(Q's difference from the finest run against wall time, beside Basilisk's LEVEL 7 run's
difference from its LEVEL 8, docs/silo/sandglass/) into ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import yaml

from studies.silo_before import HALF_WIDTHS, ROOT, published, run_one, write_csv

CASE = "cases/sandglass.yaml"
_CASE_DATA = yaml.safe_load((ROOT / CASE).read_text())
ORIFICE = _CASE_DATA["geometry"]["orifice_width"]
CELL, WALL_CELL = _CASE_DATA["mesh"]["cell_size"], _CASE_DATA["mesh"]["wall_cell_size"]
RHO_P = _CASE_DATA["material"]["grain_density"]
MESH_SCALES = (2.0, 2 ** 0.5, 1.0, 2 ** -0.5)
ACCURACY = 0.01
BASILISK_RUNS = ROOT / "docs/silo/sandglass/basilisk_runs.csv"
QUIET = {"solver.error_estimate": False, "output.vtk": False, "output.pictures": False,
         "output.profiles": []}


def overrides(scale: float, accuracy: float, orifice: float = ORIFICE) -> dict:
    return {**QUIET, "geometry.orifice_width": orifice, "solver.accuracy": accuracy,
            "mesh.cell_size": CELL * scale, "mesh.wall_cell_size": WALL_CELL * scale}


def measured(label: str, settings: dict, runs: Path, reuse: bool) -> dict:
    """One run's row (run now unless ``reuse`` and its summary is there)."""
    summary_path = runs / label / "summary.json"
    if not (reuse and summary_path.exists()):
        run_one(label, CASE, settings, runs)
    record = json.loads((runs / label / "study_run.json").read_text())
    s = json.loads(summary_path.read_text()) if summary_path.exists() else {"status": "failed"}
    converged = s["status"] == "converged"
    return {"label": label, "orifice_width": settings["geometry.orifice_width"],
            "cell_size": settings["mesh.cell_size"],
            "wall_cell_size": settings["mesh.wall_cell_size"],
            "accuracy": settings["solver.accuracy"], "status": s["status"],
            "newton_iterations": s.get("newton_iterations"), "dofs": s.get("dofs"),
            "Q": s["mass_flow_rate"] / (RHO_P * s["outflow_solid_fraction"]) if converged
            else None,
            "process_time_s": record["process_time_s"], "run_wall_time_s": s.get("wall_time_s"),
            "load_mean": record["load_mean"], "load_max": record["load_max"]}


def one_orifice(runs: Path, reuse: bool) -> list[dict]:
    rows = [measured(f"mesh{scale:.3f}_acc1e-2", overrides(scale, 1e-2), runs, reuse)
            for scale in MESH_SCALES]
    rows.append(measured("mesh1.000_acc1e-3", overrides(1.0, 1e-3), runs, reuse))
    finest = next(r for r in rows if r["cell_size"] == CELL * min(MESH_SCALES))
    for r in rows:
        r["Q_change_from_finest"] = None if r["Q"] is None or finest["Q"] is None \
            else r["Q"] / finest["Q"] - 1
    return rows


def six_orifices(scale: float, runs: Path, reuse: bool) -> list[dict]:
    reference = published()
    rows = []
    for half in HALF_WIDTHS:
        r = measured(f"orifice{2 * half:.5f}_mesh{scale:.3f}", overrides(scale, 1e-2, 2 * half),
                     runs, reuse)
        r["Q_published"] = reference[round(half, 6)]
        rows.append(r)
    return rows


def basilisk_levels() -> tuple[dict, dict]:
    """Basilisk's runs of this orifice at LEVEL 7 and 8 with the published table's
    parameters (docs/silo/sandglass/basilisk_runs.csv): wall time and Q."""
    with BASILISK_RUNS.open() as stream:
        runs = {r["run"]: r for r in csv.DictReader(stream)}
    return tuple({"wall_s": float(runs[name]["wall_s"]), "Q": float(runs[name]["Q"])}
                 for name in ("L7_table_params", "L8_table_params"))


def plot(path: Path, rows: list[dict], target_s: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for r in rows:
        if r["Q_change_from_finest"] in (None, 0.0):
            continue
        ax.loglog(r["process_time_s"], abs(r["Q_change_from_finest"]), "o",
                  color="C0" if r["accuracy"] == 1e-2 else "C1")
        ax.annotate(f"h x {r['cell_size'] / CELL:.2f}, acc {r['accuracy']:g}",
                    (r["process_time_s"], abs(r["Q_change_from_finest"])), fontsize=7,
                    xytext=(4, 3), textcoords="offset points")
    level7, level8 = basilisk_levels()
    basilisk = (level7["wall_s"], abs(level7["Q"] / level8["Q"] - 1))
    ax.loglog(*basilisk, "s", color="C3")
    ax.annotate("Basilisk LEVEL 7 against 8", basilisk, fontsize=7, xytext=(-20, 6),
                textcoords="offset points")
    ax.axhline(ACCURACY, color="k", lw=0.7, ls="--")
    ax.axvline(target_s, color="r", lw=0.7, ls=":")
    ax.set_xlabel("wall time of the run [s]")
    ax.set_ylabel("|Q / Q(finest) - 1|")
    ax.set_title(f"sandglass, orifice {ORIFICE}: accuracy against time", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs/silo/sandglass_cost")
    parser.add_argument("--runs", type=Path, default=Path("/tmp/granflow_sandglass_cost"))
    parser.add_argument("--reuse", action="store_true", help="keep runs already there")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = one_orifice(args.runs, args.reuse)
    write_csv(args.out / "cost.csv", rows)
    plot(args.out / "cost.png", rows, target_s=5.0)
    within = [r for r in rows if r["accuracy"] == 1e-2 and r["Q_change_from_finest"] is not None
              and abs(r["Q_change_from_finest"]) <= ACCURACY]
    scale = max(r["cell_size"] for r in within) / CELL
    table = six_orifices(scale, args.runs, args.reuse)
    write_csv(args.out / "orifices.csv", table)
    total = sum(r["process_time_s"] for r in table)
    print(f"one orifice within {ACCURACY:.0%} of the finest: mesh x {scale:.3f}; "
          f"six orifices there: {total:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
