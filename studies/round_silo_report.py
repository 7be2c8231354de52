"""Issue 14's round silo and cone: tables and figures from studies/silo_matrix.py's CSVs.

    PYTHONPATH=. .venv/bin/python studies/round_silo_report.py

Reads docs/silo/matrix/matrix_round.csv, matrix_round_mesh.csv, matrix_cone.csv and (the
planar hopper and silo, for comparison) matrix_hopper.csv and matrix_planar_mesh.csv
(``--matrix``; the cone, and the planar hopper if its CSV is there, from ``--cone-matrix``
if given, where the cone's case and the round silo's were last measured with different
settings);
writes docs/axisymmetric/round_silo.md (every number in it is read from those CSVs),
round_silo_beverloo.png, round_silo_orifice_cells.png and cone.png. Discharge rates of the
round scenes are kg/s for the whole circle (summary.json ``mass_flow_rate``).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from solver.case import load_case
from studies.silo_fits import beverloo_fit, shifted_power_law_fit

ROOT = Path(__file__).resolve().parents[1]
CASE = load_case(ROOT / "cases/silo_axisymmetric.yaml")    # the runs' base
D_GRAIN = CASE.material.grain_diameter
RHO_B = CASE.material.grain_density * CASE.material.rheology.phi_max
G = CASE.gravity_magnitude
CASE_KAPPA = CASE.solver.regularization.outlet_floor


def read(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as stream:
        rows = list(csv.DictReader(stream))
    for r in rows:
        r["overrides"] = json.loads(r["overrides"] or "{}")
        for key in ("mass_flow_rate", "cost_in_linear_solves", "wall_time_s", "load_mean"):
            r[key] = float(r[key]) if r[key] else None
    return rows


def table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(row) + " |" for row in rows]


def new_figure() -> tuple[Any, Any]:
    """(figure, axes) of one off-screen plot."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt.subplots(figsize=(5.5, 4), constrained_layout=True)


def save(fig: Any, path: Path) -> None:
    import matplotlib.pyplot as plt
    fig.savefig(path, dpi=130)
    plt.close(fig)


def run_row(r: dict, what: str) -> list[str]:
    ok = r["status"] == "converged"
    return [what, r["status"] if ok else f"**{r['status']}**: {r['reason']}", r["attempts"],
            r["newton_iterations"], f"{r['cost_in_linear_solves']:.0f}" if ok else "-",
            r["dofs"], f"{r['wall_time_s']:.1f}", f"{r['mass_flow_rate']:.5g}" if ok else "-",
            f"{r['load_mean']:.1f}"]


HEADER = ["run", "status", "attempts", "Newton its", "cost [solves]", "dofs", "wall [s]",
          "rate", "load"]


def beverloo(rows: list[dict], figure: Path) -> list[str]:
    series = [r for r in rows if r["label"].startswith("round_D") and r["label"].endswith("d")]
    lines = table(HEADER, [run_row(r, f"D = {r['label'][7:-1]} d") for r in series])
    conv = [r for r in series if r["status"] == "converged"]
    if len(conv) < 4:
        return lines + ["", f"{len(conv)} outlets converged: too few to fit."]
    D = np.array([r["overrides"]["geometry.orifice_width"] for r in conv])
    W = np.array([r["mass_flow_rate"] for r in conv])
    free = shifted_power_law_fit(D, W, D_GRAIN)
    fixed = beverloo_fit(D, W, RHO_B, G, D_GRAIN, exponent=2.5)
    lines += ["", f"Fits over the {len(conv)} converged outlets (`studies.silo_fits`): "
              f"Beverloo's 3D law W = C rho_b sqrt(g) (D - k d)^(5/2): **C = {fixed.C:.3f}, "
              f"k = {fixed.k:.2f}** (rms {fixed.rms:.2%}); free exponent **n = {free.n:.3f}** "
              f"(k = {free.k:.2f}, rms {free.rms:.2%})."]
    fig, ax = new_figure()
    ax.loglog(D / D_GRAIN, W, "o", label="granflow, round silo (r, z)")
    s = np.linspace(D.min(), D.max(), 100)
    ax.loglog(s / D_GRAIN, fixed.C * RHO_B * np.sqrt(G) * (s - fixed.k * D_GRAIN) ** 2.5, "-",
              label=f"Beverloo 3D: C = {fixed.C:.3f}, k = {fixed.k:.2f}")
    ax.set_xlabel("outlet diameter D / d")
    ax.set_ylabel("discharge rate [kg/s]")
    ax.set_title(f"Round silo, W = 100 d (free exponent {free.n:.2f})")
    ax.legend()
    save(fig, figure)
    return lines


def mesh_and_height(rows: list[dict]) -> list[str]:
    by = {r["label"]: r for r in rows}
    picks = [("round_D20d", "case mesh (5 / 1.25 mm)"),
             ("round_D20d_mesh1.41", "sqrt(2) finer"), ("round_D20d_mesh2", "2 times finer")]
    lines = ["Mesh series at D = 20 d, H = 0.2 m:", ""]
    lines += table(HEADER, [run_row(by[k], what) for k, what in picks if k in by])
    rates = [by[k]["mass_flow_rate"] for k, _ in picks if k in by]
    if len(rates) == 3 and None not in rates:
        lines += ["", f"Change between the two finest: {rates[2] / rates[1] - 1:+.2%} "
                  f"(case to sqrt(2): {rates[1] / rates[0] - 1:+.2%})."]
    heights = [("round_H1W", "H = 1 W"), ("round_H1.5W", "H = 1.5 W"),
               ("round_D20d", "H = 2 W (the case)"), ("round_H3W", "H = 3 W")]
    lines += ["", "Fill height at D = 20 d (W = 0.1 m, the silo's diameter):", ""]
    lines += table(HEADER, [run_row(by[k], what) for k, what in heights if k in by])
    planar = by.get("round_planar_D20d")
    if planar and by.get("round_D20d") and planar["status"] == by["round_D20d"]["status"] == \
            "converged":
        round_ = by["round_D20d"]

        def ratio(key: str) -> float:
            return float(round_[key]) / float(planar[key])
        lines += ["", f"Cost: the round silo {round_['cost_in_linear_solves']:.0f} "
                  f"linear solves, the planar cases/silo_flat.yaml on the same mesh "
                  f"{planar['cost_in_linear_solves']:.0f}: ratio "
                  f"**{ratio('cost_in_linear_solves'):.2f}** "
                  f"(Newton iterations {ratio('newton_iterations'):.2f}, wall time "
                  f"{ratio('wall_time_s'):.2f}, loads {round_['load_mean']:.1f} and "
                  f"{planar['load_mean']:.1f}; the unit, one assemble + factor + solve, is timed "
                  "at each run's end and varies up to 2x between runs on a shared machine)."]
    return lines


def cell_series(rows: list[dict]) -> tuple[list[list[str]], list[tuple[float, float]]]:
    """Table rows with the change from the next coarser converged mesh, and the converged
    (h [mm], rate)."""
    body, points, previous = [], [], None
    for r in rows:
        rate = r["mass_flow_rate"] if r["status"] == "converged" else None
        h = 1e3 * r["overrides"]["mesh.wall_cell_size"]
        body.append(run_row(r, f"{h:.3g} mm") + [
            f"{rate / previous - 1:+.2%}" if rate and previous else "-"])
        points += [(h, rate)] if rate else []
        previous = rate or previous
    return body, points


def orifice_cells(rows: list[dict], planar: list[dict], figure: Path) -> list[str]:
    """The rate against the orifice's cells and the floor (``round_mesh``, ``planar_mesh``)."""
    walls = [r for r in rows if r["label"].startswith("round_mesh_wall")]
    round_body, round_points = cell_series(walls)
    planar_body, planar_points = cell_series(planar)
    lines = ["Orifice, floor and wall cells refined at D = 20 d, the bulk at 5 mm, "
             "`shear_rate_resolution: 0.125`, the case's top (not imposed) and outlet floor "
             f"(kappa = {CASE_KAPPA:g}); change: from the next coarser converged mesh. The "
             "round silo (kg/s):", ""]
    lines += table(HEADER + ["change"], round_body)
    lines += ["", "The planar cases/silo_flat.yaml (outlet floor kappa = 1) on the same meshes "
              "(kg/(m s)):", ""]
    lines += table(HEADER + ["change"], planar_body)
    base = walls[0] if walls and walls[0]["status"] == "converged" else None   # 1.25 mm
    floors = [r for r in rows if r["label"].startswith("round_mesh_floor")]
    lines += ["", "The round silo's outlet floor (kappa rho_b g h at the orifice) on the 1.25 mm "
              "mesh:", ""]
    lines += table(HEADER + [f"change from kappa = {CASE_KAPPA:g}"], [
        run_row(r, f"kappa = {r['overrides']['solver.regularization.outlet_floor']:g}")
        + [f"{r['mass_flow_rate'] / base['mass_flow_rate'] - 1:+.2%}"
           if base and r["mass_flow_rate"] else "-"] for r in floors])
    fig, ax = new_figure()
    for points, label in ((round_points, "round silo (r, z)"), (planar_points, "planar silo")):
        if points:
            h, rate = np.array(points).T
            ax.semilogx(h, rate / rate[0], "o-", label=label)
    ax.set_xlabel("orifice, floor and wall cell size [mm]")
    ax.set_ylabel("rate / rate at the coarsest converged mesh")
    ax.set_title("D = 20 d: the rate against the orifice's cells")
    ax.invert_xaxis()
    ax.legend()
    save(fig, figure)
    return lines + ["", f"![]({figure.name})"]


def cone(rows: list[dict], planar: list[dict], figure: Path) -> list[str]:
    flat = {r["overrides"].get("geometry.half_angle_deg"): r for r in planar
            if r["label"].endswith("_case")}
    body = []
    for r in rows:
        angle = r["overrides"]["geometry.half_angle_deg"]
        p = flat.get(angle)
        body.append(run_row(r, f"{angle:g} deg") + [
            f"{p['mass_flow_rate']:.4g}" if p and p["mass_flow_rate"] else "-"])
    lines = table(HEADER + ["planar hopper [kg/(m s)]"], body)
    fig, ax = new_figure()
    conv = [r for r in rows if r["mass_flow_rate"]]
    ax.plot([r["overrides"]["geometry.half_angle_deg"] for r in conv],
            [r["mass_flow_rate"] for r in conv], "o-", label="cone, kg/s")
    ax.set_xlabel("half-angle [deg]")
    ax.set_ylabel("discharge rate of the cone [kg/s]")
    twin = ax.twinx()
    pconv = [r for r in flat.values() if r["mass_flow_rate"]]
    twin.plot([r["overrides"]["geometry.half_angle_deg"] for r in pconv],
              [r["mass_flow_rate"] for r in pconv], "s--", color="C1",
              label="planar hopper, kg/(m s)")
    twin.set_ylabel("planar hopper [kg/(m s)]")
    fig.legend(loc="upper right")
    ax.set_title("Conical hopper against the planar hopper, D = 20 d")
    save(fig, figure)
    return lines


def _relative(path: Path) -> str:
    """``path`` relative to the repository where it lies inside it."""
    path = path.resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--matrix", type=Path, default=ROOT / "docs/silo/matrix")
    parser.add_argument("--cone-matrix", type=Path, help="matrix_cone.csv and (if there) "
                        "matrix_hopper.csv from here (default: --matrix)")
    parser.add_argument("--docs", type=Path, default=ROOT / "docs/axisymmetric")
    args = parser.parse_args()
    cones = args.cone_matrix or args.matrix
    hoppers = cones if (cones / "matrix_hopper.csv").exists() else args.matrix
    round_rows = read(args.matrix / "matrix_round.csv")
    imposed = all(r["overrides"].get("top.pressure_imposed") for r in round_rows)
    lines = ["# Round silo and conical hopper (generated by studies/round_silo_report.py)", "",
             "Runs by `studies/silo_matrix.py --only round cone` (one `granflow run` each, "
             "the case's defaults but for the keys named; no error estimate"
             + ("; every run with `top.pressure_imposed: true`" if imposed else "")
             + "). Rates in kg/s for the whole circle; load: the 1-minute load average "
             "during the run. The round silo from "
             f"{_relative(args.matrix)}, the cone from {_relative(cones)}, the planar "
             f"hopper from {_relative(hoppers)}.", "",
             "## Beverloo's 3D law: cases/silo_axisymmetric.yaml, H = 0.2 m, case mesh", ""]
    lines += beverloo(round_rows, args.docs / "round_silo_beverloo.png")
    lines += ["", "![](round_silo_beverloo.png)", "", "## Mesh, fill height and cost", ""]
    lines += mesh_and_height(round_rows)
    mesh_rows = read(args.matrix / "matrix_round_mesh.csv")
    if mesh_rows:
        lines += ["", "## The rate against the orifice's cells", ""]
        lines += orifice_cells(mesh_rows, read(args.matrix / "matrix_planar_mesh.csv"),
                               args.docs / "round_silo_orifice_cells.png")
    lines += ["", "## Conical hopper: cases/hopper_conical.yaml (its accuracy stop), beside the "
              "planar hopper (case mesh, walked to eps_hat = 1e-6)", ""]
    lines += cone(read(cones / "matrix_cone.csv"), read(hoppers / "matrix_hopper.csv"),
                  args.docs / "cone.png")
    lines += ["", "![](cone.png)", ""]
    (args.docs / "round_silo.md").write_text("\n".join(str(x) for x in lines))
    print(f"wrote {args.docs / 'round_silo.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
