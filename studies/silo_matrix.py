"""Issue 12's robustness matrix, Beverloo on a fine mesh and the sandglass mesh series.

    PYTHONPATH=. .venv/bin/python studies/silo_matrix.py [--only GROUP ...] [--reuse]
        [--set KEY=VALUE ...]

Every run is one `granflow run` in its own process (``studies.silo_before.run_one``: its
case file, log and 1-minute load average under ``--runs``, default results/silo_matrix/),
one at a time. Groups:

- ``robustness``: the flat silo (cases/silo_flat.yaml, H = 0.1 m) at D = 5, 8, 12, 20, 30,
  40 d x Coulomb (25 deg) and no-slip walls and floor x top surcharge 0 and 2 rho_p g d,
  on the case mesh;
- ``beverloo``: D = 6 ... 30 d on the finest mesh of session 3's study (2.5 mm, walls and
  orifice 0.625 mm), Coulomb walls, surcharge 2 rho_p g d;
- ``hopper``: cases/hopper.yaml at half-angles 15 ... 75 deg on the case mesh and the
  finest, walked to eps_hat = 1e-6 (no early stop);
- ``height``: the flat silo at H = W ... 3 W;
- ``sandglass``: cases/sandglass.yaml at Basilisk's six orifices on the case mesh and on
  a mesh sqrt(2) finer (``SANDGLASS_MESHES``; add 2 times finer where time allows);
- ``round``: cases/silo_axisymmetric.yaml (issue 14): outlets D = 6 ... 30 d on the case
  mesh (Beverloo's 3D law), D = 20 d on meshes sqrt(2) and 2 times finer, fill heights
  H = 1 ... 3 silo diameters, and the planar cases/silo_flat.yaml on the same mesh (cost);
- ``round_mesh``: the round silo at D = 20 d (the shear rate's cell term, 0.125, was an
  override here until it became the default in session 16) on orifice, floor and wall
  cells 1.25 mm / sqrt(2)^k, k = 0 ... 4, the bulk at 5 mm, and on the case mesh with its
  outlet floor halved and doubled (kappa 0.75, 3; the case: 1.5);
  ``planar_mesh``: cases/silo_flat.yaml on the same meshes;
- ``cone``: cases/hopper_conical.yaml at half-angles 15 ... 75 deg, with the case's
  accuracy stop (walked to eps_hat = 1e-6, 15 ... 30 deg stalled near 1e-3, session 6).

Every run keeps the case's defaults but for the keys named here (``--top-imposed`` adds
``top.pressure_imposed: true``: the free top's pressure imposed, docs/decisions/orifice.md);
no error estimate (it is a second solve) and no VTK or picture. The summaries go to
``<docs>/matrix.csv`` (default docs/silo/matrix/), one row per run: status, attempts,
iterations, cost, rate, eps reached.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from solver.sweep import Setting
from studies.silo_before import HALF_WIDTHS, ROOT, published, run_one

D = 1.0e-3
SURCHARGE_2 = 2 * 2500.0 * 9.81 * D       # 2 rho_p g d [Pa]
QUIET = {"solver.error_estimate": False, "output.vtk": False, "output.pictures": False,
         "output.profiles": []}
FINEST = {"mesh.cell_size": 2.5e-3, "mesh.wall_cell_size": 6.25e-4}


def robustness() -> list[tuple[str, str, dict]]:
    runs = []
    for walls, wall in (("coulomb", {"friction_angle_deg": 25.0}), ("noslip", {"no_slip": True})):
        for surcharge in (0.0, SURCHARGE_2):
            for n in (5, 8, 12, 20, 30, 40):
                runs.append((f"robust_D{n}d_{walls}_s{surcharge:.0f}", "cases/silo_flat.yaml",
                             {**QUIET, "geometry.height": 0.1, "geometry.orifice_width": n * D,
                              "walls": wall, "floor": wall, "top.surcharge": surcharge}))
    return runs


def beverloo() -> list[tuple[str, str, dict]]:
    return [(f"beverloo_D{n}d", "cases/silo_flat.yaml",
             {**QUIET, **FINEST, "geometry.height": 0.1, "geometry.orifice_width": n * D,
              "top.surcharge": SURCHARGE_2}) for n in (6, 8, 10, 12, 15, 20, 25, 30)]


def hopper() -> list[tuple[str, str, dict]]:
    runs = []
    for mesh, sizes in (("case", {}), ("finest", FINEST)):
        for angle in (15.0, 22.5, 30.0, 45.0, 60.0, 75.0):
            runs.append((f"hopper_{angle:g}deg_{mesh}", "cases/hopper.yaml",
                         {**QUIET, **sizes, "geometry.half_angle_deg": angle,
                          "solver.accuracy": None}))
    return runs


def height() -> list[tuple[str, str, dict]]:
    return [(f"height_{k:g}W", "cases/silo_flat.yaml", {**QUIET, "geometry.height": k * 0.1})
            for k in (1.0, 1.5, 2.0, 2.5, 3.0)]


SANDGLASS_MESHES = (("case", 1.0), ("fine", 2**0.5))     # ("finest", 2.0): 4x the case's time
SANDGLASS_TIME_LIMIT_S = 900.0   # the widest orifice on the sqrt(2) mesh takes ~310 s at load 1


def sandglass() -> list[tuple[str, str, dict]]:
    runs = []
    for mesh, factor in SANDGLASS_MESHES:
        for w in HALF_WIDTHS:
            runs.append((f"sandglass_W{w:g}_{mesh}", "cases/sandglass.yaml",
                         {**QUIET, "geometry.orifice_width": round(2 * w, 10),
                          "mesh.cell_size": 0.1 / factor, "mesh.wall_cell_size": 0.025 / factor,
                          "solver.time_limit_s": SANDGLASS_TIME_LIMIT_S}))
    return runs


def round_silo() -> list[tuple[str, str, dict]]:
    case = "cases/silo_axisymmetric.yaml"
    runs = [(f"round_D{n}d", case, {**QUIET, "geometry.orifice_width": n * D})
            for n in (6, 8, 10, 12, 15, 20, 25, 30)]
    runs += [(f"round_D20d_mesh{factor:.3g}", case,
              {**QUIET, "mesh.cell_size": 5.0e-3 / factor, "mesh.wall_cell_size": 1.25e-3 / factor})
             for factor in (2**0.5, 2.0)]
    runs += [(f"round_H{k:g}W", case, {**QUIET, "geometry.height": k * 0.1})
             for k in (1.0, 1.5, 3.0)]
    return runs + [("round_planar_D20d", "cases/silo_flat.yaml", QUIET)]


ORIFICE_CELL_SIZES = tuple(1.25e-3 / 2 ** (k / 2) for k in range(5))    # 1.25 ... 0.3125 mm


def orifice_cells(prefix: str, case: str) -> list[tuple[str, str, dict]]:
    """``case`` at D = 20 d on walls, floor and orifice of ORIFICE_CELL_SIZES (bulk 5 mm)."""
    return [(f"{prefix}_wall{1e3 * h:.3g}mm", case,
             {**QUIET, "mesh.wall_cell_size": h, "solver.time_limit_s": 1800.0})
            for h in ORIFICE_CELL_SIZES]


def round_mesh() -> list[tuple[str, str, dict]]:
    """The round silo's rate against its orifice cells (bulk 5 mm) and its outlet floor."""
    case = "cases/silo_axisymmetric.yaml"
    return orifice_cells("round_mesh", case) + [
        (f"round_mesh_floor{kappa:g}", case,
         {**QUIET, "solver.regularization.outlet_floor": kappa})
        for kappa in (0.75, 3.0)]


def planar_mesh() -> list[tuple[str, str, dict]]:
    """The planar cases/silo_flat.yaml on round_mesh's meshes."""
    return orifice_cells("planar_mesh", "cases/silo_flat.yaml")


def cone() -> list[tuple[str, str, dict]]:
    return [(f"cone_{angle:g}deg", "cases/hopper_conical.yaml",
             {**QUIET, "geometry.half_angle_deg": angle})
            for angle in (15.0, 22.5, 30.0, 45.0, 60.0, 75.0)]


GROUPS = {"robustness": robustness, "beverloo": beverloo, "hopper": hopper, "height": height,
          "sandglass": sandglass, "round": round_silo, "round_mesh": round_mesh,
          "planar_mesh": planar_mesh, "cone": cone}
KEYS = ("status", "reason", "attempts", "newton_iterations", "cost_in_linear_solves", "dofs",
        "wall_time_s", "mass_flow_rate", "outflow_solid_fraction", "outlet_integral")


def row(group: str, label: str, overrides: dict, runs_dir: Path, basilisk: dict) -> dict:
    out = runs_dir / label
    path = out / "summary.json" if (out / "summary.json").exists() else out / "failed/summary.json"
    summary = json.loads(path.read_text()) if path.exists() else {"status": "no summary"}
    run = json.loads((out / "study_run.json").read_text())
    newton = summary.get("newton", {})
    geometry = summary.get("parameters", {}).get("geometry", {})
    opening = geometry.get("orifice_width", geometry.get("outlet_width"))
    half = round(opening / 2, 6) if opening else None
    return {"group": group, "label": label, **{k: summary.get(k) for k in KEYS},
            "final_eps_hat": newton.get("final_eps_hat"),
            "stages": len(newton.get("stages", [])),
            "basilisk_Q_published": basilisk.get(half) if group == "sandglass" else None,
            "overrides": json.dumps({k: v for k, v in overrides.items() if k not in QUIET}),
            "exit_code": run["exit_code"], "load_mean": round(run["load_mean"], 2)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", choices=sorted(GROUPS), help="groups to run")
    parser.add_argument("--runs", type=Path, default=ROOT / "results" / "silo_matrix")
    parser.add_argument("--docs", type=Path, default=ROOT / "docs" / "silo" / "matrix")
    parser.add_argument("--reuse", action="store_true", help="tables from the runs there")
    parser.add_argument("--top-imposed", action="store_true",
                        help="every run with top.pressure_imposed: true")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="every run with this case key (as granflow sweep --set, one value)")
    args = parser.parse_args()
    settings = {"top.pressure_imposed": True} if args.top_imposed else {}
    for text in args.set:
        setting = Setting.parse(text)
        if len(setting.values) != 1:
            parser.error(f"--set {text!r}: one value")
        settings[setting.key] = setting.values[0]
    basilisk, rows = published(), []
    for group in args.only or list(GROUPS):
        for label, case_file, overrides in GROUPS[group]():
            overrides = {**overrides, **settings}
            if not args.reuse:
                run_one(label, case_file, overrides, args.runs)
            if (args.runs / label / "study_run.json").exists():
                rows.append(row(group, label, overrides, args.runs, basilisk))
    args.docs.mkdir(parents=True, exist_ok=True)
    path = args.docs / ("matrix.csv" if not args.only else f"matrix_{'_'.join(args.only)}.csv")
    with path.open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    print(f"{sum(r['status'] == 'converged' for r in rows)}/{len(rows)} converged -> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
