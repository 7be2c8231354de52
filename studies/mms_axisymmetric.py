"""Manufactured-solution study in (r, z) beside the planar one (issue 14, must show):
docs/axisymmetric/mms.csv and mms.png, quoted in the README.

Series (each: errors per mesh and the observed rate from the previous mesh):

* ``rz_bulk``: tests/mms_axisymmetric.py's solution, Dirichlet wall, h = L/8 ... L/128;
* ``rz_coulomb``: the same with the Coulomb wall by Nitsche (friction threshold
  "nitsche", as the planar test), u.n on the wall;
* ``rz_coulomb_stress``: the default threshold -n.sigma.n (planar: velocity L2 rate 2);
* ``planar_bulk``, ``planar_coulomb``: tests/mms.py's planar study, L/8 ... L/64, rerun
  here for the side-by-side.

Usage (about 4 minutes on one core):

    OMP_NUM_THREADS=1 python studies/mms_axisymmetric.py [--out docs/axisymmetric]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import dolfinx_solver  # noqa: E402,F401  (MPI before dolfinx)

from matplotlib.figure import Figure  # noqa: E402
from mpi4py import MPI  # noqa: E402

from solver import forms as gf  # noqa: E402
from solver.case import SolverOptions  # noqa: E402
from solver.snes import NewtonOptions  # noqa: E402

import mms  # noqa: E402
import mms_axisymmetric as ma  # noqa: E402

COMM = MPI.COMM_WORLD
OPTIONS = dataclasses.replace(gf.FormOptions.from_solver(SolverOptions()), eps_hat=1e-3,
                              eps_u_hat=1e-3, inertia=True, pressure_stabilization=0.0,
                              shear_rate_resolution=0.0)
NITSCHE = dataclasses.replace(OPTIONS, friction_threshold="nitsche")
NEWTON = dataclasses.replace(NewtonOptions.from_solver(SolverOptions()), max_iterations=30)
RZ = ma.ManufacturedRZ()
PLANAR = mms.Manufactured()
RZ_BULK = {"wall": "dirichlet", "inlet": "inflow", "outlet": "traction"}
RZ_COULOMB = RZ_BULK | {"wall": "coulomb"}
PLANAR_BULK = {"wall": "dirichlet", "top": "dirichlet", "inlet": "inflow", "outlet": "traction"}
PLANAR_COULOMB = PLANAR_BULK | {"wall": "coulomb"}


def rz_series(kinds: dict[str, str], options: gf.FormOptions, meshes: tuple[int, ...]
              ) -> list[mms.Record]:
    records = []
    for cells in meshes:
        domain = ma.truncated_cone(COMM, RZ.bottom_radius, RZ.height, RZ.angle_deg,
                                   RZ.height / cells)
        records.append(ma.solve_and_measure(ma.build(domain, RZ, kinds, options), NEWTON))
    return records


def planar_series(kinds: dict[str, str], angle_deg: float, options: gf.FormOptions,
                  meshes: tuple[int, ...]) -> list[mms.Record]:
    records = []
    for cells in meshes:
        domain = mms.rotated_square(COMM, PLANAR.side, angle_deg, PLANAR.side / cells)
        problem = mms.build(domain, PLANAR, angle_deg, kinds, options)
        records.append(mms.solve_and_measure(problem, NEWTON))
    return records


def rows(name: str, records: list[mms.Record]) -> list[dict]:
    """One CSV row per mesh: errors and the rate from the previous mesh."""
    out = []
    for i, record in enumerate(records):
        row = {"series": name, "h_over_d": record.h / 1e-3, "cells": record.cells,
               "dofs": record.dofs, "newton_iterations": record.iterations}
        for key, value in record.errors.items():
            row[key] = value
            row[f"{key}_rate"] = mms.rates(records[i - 1:i + 1], key)[0] if i else ""
        out.append(row)
    return out


def plot(series: dict[str, list[mms.Record]], path: Path) -> None:
    figure = Figure(figsize=(12, 4), layout="constrained")
    for ax, key, order in zip(figure.subplots(1, 3), ("u_L2", "u_H1", "p_L2"), (3, 2, 2),
                              strict=True):
        for name, records in series.items():
            h = [r.h / 1e-3 for r in records]
            ax.loglog(h, [r.errors[key] for r in records], "o-" if "rz" in name else "s--",
                      label=name)
        h = [r.h / 1e-3 for r in series["rz_bulk"]]
        top = series["rz_bulk"][0].errors[key]
        ax.loglog(h, [top * (x / h[0]) ** order for x in h], "k:", label=f"h^{order}")
        ax.set_xlabel("h / d")
        ax.set_title(f"relative error {key}")
        ax.legend(fontsize=7)
    figure.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "axisymmetric")
    out = parser.parse_args().out
    out.mkdir(parents=True, exist_ok=True)
    series = {
        "rz_bulk": rz_series(RZ_BULK, OPTIONS, (8, 16, 32, 64, 128)),
        "rz_coulomb": rz_series(RZ_COULOMB, NITSCHE, (8, 16, 32, 64, 128)),
        "rz_coulomb_stress": rz_series(RZ_COULOMB, OPTIONS, (8, 16, 32, 64)),
        "planar_bulk": planar_series(PLANAR_BULK, 0.0, OPTIONS, (8, 16, 32, 64)),
        "planar_coulomb": planar_series(PLANAR_COULOMB, 30.0, NITSCHE, (8, 16, 32, 64)),
    }
    table = [row for name, records in series.items() for row in rows(name, records)]
    columns = list(dict.fromkeys(key for row in table for key in row))
    with (out / "mms.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, columns)
        writer.writeheader()
        writer.writerows(table)
    plot(series, out / "mms.png")
    for name, records in series.items():
        print(mms.table(name, records))


if __name__ == "__main__":
    main()
