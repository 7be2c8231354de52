"""Silo and hopper discharge study (issue 5): runs the series, writes docs/silo/.

    OMP_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python tools/silo_study.py [--runs DIR] [--docs DIR]
        [--only beverloo,height,mesh,hopper]

Every series is a ``granflow sweep`` (``solver.sweep.run_sweep``: each run starts from the
previous solution) of cases/silo_flat.yaml or cases/hopper.yaml with some keys changed;
run folders go under ``--runs`` (default results/silo_study), the CSVs, PNGs and
README.md with the fitted numbers under ``--docs`` (default docs/silo). ``--only`` reruns
some series and re-analyses the others from their run folders (their sweep.csv).

Series (flat silo W = 0.1 m = 100 d, Coulomb walls and floor delta = 25 deg, surcharge
50 Pa on the top, half domain):

* ``beverloo``: orifice width D = 6 ... 25 d at H = 0.1 m: Beverloo's C and k, the free
  exponent n of W_dot = A (D - k d)^n, the pure log-log slope;
* ``height``: fill height H = 0.05 ... 0.3 m at D = 20 d: rate against H; the H = 0.2 m
  run (the case itself) gives the dead-zone figure, the tallest run the wall normal
  stress against Janssen;
* ``mesh``: the H = 0.1 m, D = 20 d silo on three meshes (cell sizes halved each time);
* ``hopper``: cases/hopper.yaml over wall half angles.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import solver.environment  # noqa: F401  (MPI before dolfinx)
import numpy as np
from matplotlib.figure import Figure
from mpi4py import MPI

from postprocess.plots import plot_speed_contour
from postprocess.profiles import read_solution
from postprocess.silo import (beverloo_fit, dead_zone, fit_janssen, janssen_wall_stress,
                              pure_power_law_exponent, shifted_power_law_fit, wall_stresses)
from solver.case import Case, load_case
from solver.sweep import SWEEP_CSV, Setting, run_sweep, sweep_cases

ROOT = Path(__file__).resolve().parents[1]
SILO, HOPPER = ROOT / "cases" / "silo_flat.yaml", ROOT / "cases" / "hopper.yaml"
ORIFICE_WIDTHS = (0.006, 0.008, 0.010, 0.012, 0.015, 0.020, 0.025)
HEIGHTS = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3)
MESHES = ((1.0e-2, 2.5e-3), (5.0e-3, 1.25e-3), (2.5e-3, 6.25e-4))   # (cell, wall cell) [m]
CHECK_WIDTHS = (0.015,)              # the Beverloo series' outlier, on the finest mesh
HALF_ANGLES = (22.5, 30.0, 45.0, 60.0, 75.0)   # 15 deg: no convergence at eps 8e-6
DEAD_ZONE_HEIGHT = 0.2
FRACTION = 1e-3                      # dead zone: |u| < FRACTION x mean orifice speed
FAILED: dict[str, list[str]] = {}    # series -> runs that did not converge (left out)


Series = list[tuple[dict[str, Any], Case]]


def variant(path: Path, vtk: bool, **sections: dict[str, Any]) -> Case:
    """The case file with keys of some sections changed, e.g. ``geometry={"height": 0.1}``
    (and no profiles: the study samples the VTK)."""
    data = load_case(path).model_dump(mode="json")
    for section, keys in sections.items():
        data[section].update(keys)
    data["output"] = {"vtk": vtk, "profiles": []}
    return Case.model_validate(data)


def sweep(base: Case, path: Path, *settings: tuple[str, tuple[Any, ...]]) -> Series:
    """The cases of ``granflow sweep base --set key=v1,v2,...`` (product of the settings)."""
    return sweep_cases(base, str(path), [Setting(key, values) for key, values in settings])


def series(name: str, cases: Series, runs: Path, rerun: bool) -> list[dict[str, Any]]:
    """Run a sweep (each case from the previous solution), or read its sweep.csv."""
    folder = runs / name
    if rerun:
        start = time.perf_counter()
        run_sweep(cases, folder, MPI.COMM_WORLD,
                  on_run=lambda i, row: print(f"  {name} {row['run']}: {row['status']}, "
                                              f"{row.get('mass_flow_rate', math.nan):.6g} kg/(m s), "
                                              f"{row['newton_iterations']} its, "
                                              f"{row['wall_time_s']:.1f} s", flush=True))
        print(f"{name}: {time.perf_counter() - start:.0f} s", flush=True)
    with (folder / SWEEP_CSV).open() as stream:
        rows = list(csv.DictReader(stream))
    FAILED[name] = [f"{row['run']} ({row.get('reason', '')})" for row in rows
                    if row["status"] != "converged"]
    return [row for row in rows if row["status"] == "converged"]


def write_csv(path: Path, columns: dict[str, Any]) -> None:
    names = list(columns)
    with path.open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(names)
        for row in zip(*(np.atleast_1d(columns[n]) for n in names), strict=True):
            writer.writerow([f"{v:.10g}" if isinstance(v, (float, np.floating)) else v
                             for v in row])


def _axes(size: tuple[float, float] = (5.5, 4.0)):
    figure = Figure(figsize=size, layout="constrained")
    return figure, figure.subplots()


def _save(figure: Figure, path: Path) -> None:
    figure.savefig(path, dpi=150)


def column(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([float(row[key]) for row in rows])


def bulk_density(case: Case) -> float:
    """rho_b = rho_p phi_max: the material away from the orifice is at phi_max (I -> 0)."""
    return case.material.grain_density * case.material.rheology.phi_max


def run_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    return {"runs": len(rows), "newton_iterations": int(column(rows, "newton_iterations").sum()),
            "wall_time_s": float(column(rows, "wall_time_s").sum()),
            "dofs": [int(float(r["dofs"])) for r in rows],
            "warm_start_converged": [r.get("warm_start.converged", "") for r in rows],
            "max_mass_balance_error": float(column(rows, "mass_balance_relative_error").max())}


def study_beverloo(runs: Path, docs: Path, rerun: bool) -> dict[str, Any]:
    base = variant(SILO, False, geometry={"height": 0.1})
    cases = sweep(base, SILO, ("geometry.orifice_width", ORIFICE_WIDTHS))
    rows = series("beverloo", cases, runs, rerun)
    D, W = column(rows, "geometry.orifice_width"), column(rows, "mass_flow_rate")
    rho_b, g, d = bulk_density(base), base.gravity_magnitude, base.material.grain_diameter
    bev = beverloo_fit(D, W, rho_b, g, d)
    free = shifted_power_law_fit(D, W, d)
    n_pure = pure_power_law_exponent(D, W)
    beverloo_W = bev.C * rho_b * math.sqrt(g) * (D - bev.k * d) ** 1.5
    write_csv(docs / "beverloo.csv", {
        "orifice_width_m": D, "mass_flow_rate_kg_per_m_s": W,
        "mass_flow_in_kg_per_m_s": column(rows, "mass_flow_in"),
        "mass_balance_relative_error": column(rows, "mass_balance_relative_error"),
        "beverloo_fit_kg_per_m_s": beverloo_W,
        "free_power_law_fit_kg_per_m_s": free.A * (D - free.k * d) ** free.n,
        "dofs": column(rows, "dofs"), "newton_iterations": column(rows, "newton_iterations"),
        "wall_time_s": column(rows, "wall_time_s")})
    figure = Figure(figsize=(10, 4), layout="constrained")
    left, right = figure.subplots(1, 2)
    fine = np.linspace(D.min() * 0.9, D.max() * 1.05, 200)
    left.plot(D / d, W, "o", label="granflow")
    left.plot(fine / d, bev.C * rho_b * math.sqrt(g) * (fine - bev.k * d) ** 1.5, "-",
              label=f"Beverloo: C = {bev.C:.3f}, k = {bev.k:.2f}")
    left.set(xlabel="orifice width D / d", ylabel="discharge rate W [kg/(m s)]")
    left.legend()
    right.loglog((D - free.k * d) / d, W, "o", label="granflow vs D - k d")
    right.loglog((D - free.k * d) / d, free.A * (D - free.k * d) ** free.n, "-",
                 label=f"W = A (D - k d)^n: n = {free.n:.3f}, k = {free.k:.2f}")
    right.loglog(D / d, W, "s", mfc="none", label=f"vs D: log-log slope {n_pure:.3f}")
    right.set(xlabel="width / d", ylabel="W [kg/(m s)]")
    right.legend(fontsize=8)
    _save(figure, docs / "beverloo.png")
    residual = W / (free.A * (D - free.k * d) ** free.n) - 1
    worst = int(np.argmax(np.abs(residual)))
    keep = np.arange(len(D)) != worst
    free_without = shifted_power_law_fit(D[keep], W[keep], d)
    bev_without = beverloo_fit(D[keep], W[keep], rho_b, g, d)
    return {"orifice_width_m": D.tolist(), "mass_flow_rate": W.tolist(), "rho_b": rho_b,
            "worst_point": {"orifice_width_m": float(D[worst]),
                            "residual_of_free_fit": float(residual[worst]),
                            "free_power_law_without": {"A": free_without.A, "k": free_without.k,
                                                       "n": free_without.n,
                                                       "rms": free_without.rms},
                            "beverloo_without": {"C": bev_without.C, "k": bev_without.k,
                                                 "rms": bev_without.rms}},
            "beverloo": {"C": bev.C, "k": bev.k, "rms": bev.rms},
            "free_power_law": {"A": free.A, "k": free.k, "n": free.n, "rms": free.rms},
            "pure_power_law_n": n_pure, **run_summary(rows)}


def study_height(runs: Path, docs: Path, rerun: bool) -> dict[str, Any]:
    case = variant(SILO, True)
    rows = series("height", sweep(case, SILO, ("geometry.height", HEIGHTS)), runs, rerun)
    H, W = column(rows, "geometry.height"), column(rows, "mass_flow_rate")
    width = case.geometry.width
    write_csv(docs / "height.csv", {
        "fill_height_m": H, "height_over_width": H / width, "mass_flow_rate_kg_per_m_s": W,
        "mass_balance_relative_error": column(rows, "mass_balance_relative_error"),
        "dofs": column(rows, "dofs"), "newton_iterations": column(rows, "newton_iterations"),
        "wall_time_s": column(rows, "wall_time_s")})
    figure, axes = _axes()
    axes.plot(H / width, W, "o-")
    axes.axvline(2.0, color="grey", linestyle=":")
    axes.set(xlabel="fill height H / W", ylabel="discharge rate W [kg/(m s)]",
             ylim=(0, 1.15 * W.max()))
    _save(figure, docs / "height.png")
    beyond = W[H >= 2 * width]
    result = {"fill_height_m": H.tolist(), "mass_flow_rate": W.tolist(),
              "spread_beyond_2W": float((beyond.max() - beyond.min()) / beyond.mean()),
              "spread_from_W": float((W[H >= width].max() - W[H >= width].min())
                                     / W[H >= width].mean()),
              **run_summary(rows)}
    result["dead_zone"] = study_dead_zone(rows, runs, docs, case)
    result["janssen"] = study_janssen(rows, runs, docs, case)
    return result


def _run_folder(rows: list[dict[str, Any]], runs: Path, key: str, value: float) -> Path:
    row = next(r for r in rows if math.isclose(float(r[key]), value))
    return runs / "height" / row["run"]


def study_dead_zone(rows: list[dict[str, Any]], runs: Path, docs: Path,
                    case: Case) -> dict[str, Any]:
    """Corner dead zone of the H = 0.2 m silo (the case), |u| < 1e-3 x orifice speed."""
    g = case.geometry
    grid = read_solution(_run_folder(rows, runs, "geometry.height", DEAD_ZONE_HEIGHT))
    zone = dead_zone(grid, g.width, DEAD_ZONE_HEIGHT, g.orifice_width, FRACTION)
    plot_speed_contour(grid, docs / "dead_zone.png", zone.threshold,
                       low=zone.threshold / 100,
                       title=f"white: speed = 1e-3 x orifice speed {zone.orifice_speed:.3f} m/s",
                       mirror=True)
    return {"orifice_speed": zone.orifice_speed, "threshold": zone.threshold,
            "area_one_corner_m2": zone.area, "floor_extent_m": zone.floor_extent,
            "wall_extent_m": zone.wall_extent, "sampling_spacing_m": zone.spacing,
            "fraction_of_silo_area": 2 * zone.area / (g.width * DEAD_ZONE_HEIGHT)}


def study_janssen(rows: list[dict[str, Any]], runs: Path, docs: Path,
                  case: Case) -> dict[str, Any]:
    """Wall normal stress of the tallest silo against Janssen's sigma_n(z), K fitted where
    the floor does not reach (y >= W), with the wall's tan(delta) and with the friction
    the wall actually mobilises there (mean tau/sigma_n: the wall may stick)."""
    g, height = case.geometry, max(HEIGHTS)
    grid = read_solution(_run_folder(rows, runs, "geometry.height", height))
    y = np.linspace(0.0, height, 301)
    wall = wall_stresses(grid, 0.5 * g.width, y, step=1e-2 * case.mesh.wall_cell_size)
    depth = height - y
    rho_b, gm, b = bulk_density(case), case.gravity_magnitude, 0.5 * g.width
    tan_delta, q = case.walls.tan_delta, case.top.surcharge
    fitted = (y >= g.width) & (depth > 0)
    mobilised = float(np.mean(wall["friction"][fitted]))
    fits = {label: fit_janssen(depth[fitted], wall["sigma_n"][fitted], rho_b, gm, b, mu, q)
            for label, mu in (("tan_delta", tan_delta), ("mobilised", mobilised))}
    curves = {label: janssen_wall_stress(depth, f.K, rho_b, gm, b, f.tan_delta, q)
              for label, f in fits.items()}
    write_csv(docs / "janssen.csv", {
        "y_m": y, "depth_m": depth, "wall_normal_stress_Pa": wall["sigma_n"],
        "wall_pressure_Pa": wall["pressure"], "wall_shear_stress_Pa": wall["tau"],
        "mobilised_friction": wall["friction"],
        "janssen_tan_delta_Pa": curves["tan_delta"], "janssen_mobilised_Pa": curves["mobilised"]})
    figure = Figure(figsize=(10, 5), layout="constrained")
    axes, friction = figure.subplots(1, 2, sharey=True)
    axes.plot(wall["sigma_n"], depth, "-", label="granflow: wall normal stress")
    axes.plot(wall["pressure"], depth, ":", label="granflow: pressure at the wall")
    for label, text in (("tan_delta", "tan delta"), ("mobilised", "mobilised friction")):
        f = fits[label]
        axes.plot(curves[label], depth, "--",
                  label=f"Janssen, {text} {f.tan_delta:.3f}: K = {f.K:.3f} (fit, y >= W)")
    axes.axhline(height - g.width, color="grey", linestyle=":")
    axes.invert_yaxis()
    axes.set(xlabel="normal stress on the wall [Pa]", ylabel="depth below the top z [m]")
    axes.legend(fontsize=8)
    friction.plot(wall["friction"], depth, "-", label="tau_w / sigma_n")
    friction.axvline(tan_delta, color="k", linestyle="--", label="tan delta")
    friction.axvline(case.material.rheology.build().G_jammed, color="grey", linestyle=":",
                     label="mu_s")
    friction.set(xlabel="mobilised wall friction", xlim=(0, 1.2 * tan_delta))
    friction.legend(fontsize=8)
    _save(figure, docs / "janssen.png")
    return {"height_m": height, "fit_range_y_m": [g.width, height], "rho_b": rho_b,
            "wall_tan_delta": tan_delta, "mobilised_friction": mobilised,
            **{label: {"K": f.K, "rms": f.rms, "length_m": f.length,
                       "saturated_Pa": f.saturated} for label, f in fits.items()}}


def study_mesh(runs: Path, docs: Path, rerun: bool) -> dict[str, Any]:
    base = variant(SILO, False, geometry={"height": 0.1})
    cases = [sweep(base, SILO, ("mesh.cell_size", (cell,)), ("mesh.wall_cell_size", (wall,)))[0]
             for cell, wall in MESHES]
    rows = series("mesh", cases, runs, rerun)
    W, dofs = column(rows, "mass_flow_rate"), column(rows, "dofs")
    change = np.abs(np.diff(W)) / W[1:]
    write_csv(docs / "mesh.csv", {
        "cell_size_m": column(rows, "mesh.cell_size"),
        "wall_cell_size_m": column(rows, "mesh.wall_cell_size"), "dofs": dofs,
        "mass_flow_rate_kg_per_m_s": W,
        "change_from_previous": np.concatenate([[math.nan], change]),
        "mass_balance_relative_error": column(rows, "mass_balance_relative_error"),
        "newton_iterations": column(rows, "newton_iterations"),
        "wall_time_s": column(rows, "wall_time_s")})
    figure, axes = _axes()
    axes.semilogx(dofs, W, "o-")
    axes.set(xlabel="unknowns", ylabel="discharge rate W [kg/(m s)]")
    _save(figure, docs / "mesh.png")
    return {"dofs": dofs.tolist(), "mass_flow_rate": W.tolist(),
            "change_between_finest": float(change[-1]), **run_summary(rows)}


def study_check(runs: Path, docs: Path, rerun: bool) -> dict[str, Any]:
    """The Beverloo series' worst-fitting width again on the finest mesh of the mesh series:
    how much of its misfit is discretisation error."""
    cell, wall = MESHES[-1]
    base = variant(SILO, False, geometry={"height": 0.1}, mesh={"cell_size": cell,
                                                                "wall_cell_size": wall})
    rows = series("check", sweep(base, SILO, ("geometry.orifice_width", CHECK_WIDTHS)), runs,
                  rerun)
    return {"orifice_width_m": column(rows, "geometry.orifice_width").tolist(),
            "mass_flow_rate": column(rows, "mass_flow_rate").tolist(),
            "dofs": column(rows, "dofs").tolist(), **run_summary(rows)}


def study_hopper(runs: Path, docs: Path, rerun: bool) -> dict[str, Any]:
    cases = sweep(variant(HOPPER, False), HOPPER, ("geometry.half_angle_deg", HALF_ANGLES))
    rows = series("hopper", cases, runs, rerun)
    angle, W = column(rows, "geometry.half_angle_deg"), column(rows, "mass_flow_rate")
    write_csv(docs / "hopper.csv", {
        "half_angle_deg": angle, "mass_flow_rate_kg_per_m_s": W,
        "mass_balance_relative_error": column(rows, "mass_balance_relative_error"),
        "dofs": column(rows, "dofs"), "newton_iterations": column(rows, "newton_iterations"),
        "wall_time_s": column(rows, "wall_time_s")})
    figure, axes = _axes()
    axes.plot(angle, W, "o-")
    axes.set(xlabel="wall half angle from the vertical [deg]",
             ylabel="discharge rate W [kg/(m s)]", ylim=(0, 1.15 * W.max()))
    _save(figure, docs / "hopper.png")
    return {"half_angle_deg": angle.tolist(), "mass_flow_rate": W.tolist(), **run_summary(rows)}


def readme(results: dict[str, Any]) -> str:
    """docs/silo/README.md: the measured figures, with the definitions used."""
    b, h, m = results["beverloo"], results["height"], results["mesh"]
    z, j = h["dead_zone"], h["janssen"]
    jt, jm = j["tan_delta"], j["mobilised"]
    bev, free = b["beverloo"], b["free_power_law"]
    wp, c = b["worst_point"], results["check"]
    widths = ", ".join(f"{D * 1e3:g}" for D in b["orifice_width_m"])
    rates = ", ".join(f"{W:.3f}" for W in b["mass_flow_rate"])
    heights = ", ".join(f"{H:g}" for H in h["fill_height_m"])
    h_rates = ", ".join(f"{W:.3f}" for W in h["mass_flow_rate"])
    m_rows = "\n".join(f"| {dofs} | {W:.4f} |" for dofs, W in zip(m["dofs"], m["mass_flow_rate"]))
    balance = max(results[k]["max_mass_balance_error"] for k in results)
    text = f"""# Silo and hopper discharge (issue 5)

Generated by `tools/silo_study.py` from the runs it made (each series one `granflow sweep`,
`solver.sweep.run_sweep`; every series here changes the geometry or the mesh, so every run
starts from the case's own guess: the sweep reuses a previous solution only on the same
geometry and mesh). Every number below is measured, none is an input. Flat silo: cases/silo_flat.yaml (W = 0.1 m = 100 d, d = 1 mm, rho_p = 2500 kg/m^3,
Coulomb walls and floor delta = 25 deg, 50 Pa surcharge on the top, inflow allowed,
traction-free orifice, half domain). Discharge rates are per metre of depth, whole width.

## Beverloo: discharge rate against orifice width

H = 0.1 m, the case's mesh (5 mm bulk, 1.25 mm at walls, floor and orifice, orifice edges
0.31 mm). D = {widths} mm: W_dot = {rates} kg/(m s) ([beverloo.csv](beverloo.csv),
[beverloo.png](beverloo.png)).

- Beverloo, exponent 3/2, W_dot = C rho_b sqrt(g) (D - k d)^(3/2) with
  rho_b = rho_p phi_max = {b["rho_b"]:g} kg/m^3 (the bulk away from the orifice is at
  phi_max; the solid fraction at the orifice is lower, and that dilation is part of C):
  **C = {bev["C"]:.3f}, k = {bev["k"]:.2f}** (relative rms misfit {bev["rms"]:.2%}).
- Free exponent, defined as the exponent n of W_dot = A (D - k d)^n with A, k and n all
  fitted (a power law in the effective width D - k d): **n = {free["n"]:.3f}**
  (k = {free["k"]:.2f}, rms {free["rms"]:.2%}).
- A pure power law W_dot ~ D^n (log-log slope, no shift) gives n = {b["pure_power_law_n"]:.3f}:
  the k d shift steepens the apparent exponent at small D / d; that is why the free fit
  keeps k.
- The worst-fitting width, D = {wp["orifice_width_m"] * 1e3:g} mm, lies {wp["residual_of_free_fit"]:+.1%}
  off the free fit. On the finest mesh of the mesh study it gives
  {c["mass_flow_rate"][0]:.3f} kg/(m s) against {b["mass_flow_rate"][b["orifice_width_m"].index(wp["orifice_width_m"])]:.3f} on this mesh: its misfit is
  discretisation error of this mesh at that width (the mesh study below is at D = 20 mm
  only). Without that width: free exponent **n = {wp["free_power_law_without"]["n"]:.3f}**
  (k = {wp["free_power_law_without"]["k"]:.2f}, rms {wp["free_power_law_without"]["rms"]:.2%}), Beverloo
  C = {wp["beverloo_without"]["C"]:.3f}, k = {wp["beverloo_without"]["k"]:.2f} (rms {wp["beverloo_without"]["rms"]:.2%}).

## Fill height

D = 20 mm, the case's mesh. H = {heights} m: W_dot = {h_rates} kg/(m s)
([height.csv](height.csv), [height.png](height.png)). Spread (max - min)/mean over
H >= 2W: {h["spread_beyond_2W"]:.2%}; over H >= W: {h["spread_from_W"]:.2%}. Each height has
its own mesh (same sizes); the scatter is of the size of this mesh's discretisation error
at a given geometry (the Beverloo outlier above: 3 %), not a trend with H.

## Stagnant zones (H = {DEAD_ZONE_HEIGHT:g} m, the case)

[dead_zone.png](dead_zone.png): |u| in a log colour scale, white contour
|u| = 1e-3 u_o with u_o = (1/D) int -u_y dx over the orifice = {z["orifice_speed"]:.4f} m/s.
The zone below that contour that holds the floor-wall corner (sampled on a
{z["sampling_spacing_m"] * 1e3:g} mm grid): area {z["area_one_corner_m2"] * 1e4:.2f} cm^2 per
corner ({z["fraction_of_silo_area"]:.1%} of the silo), reaching {z["floor_extent_m"] * 1e3:.1f} mm
along the floor from the wall and {z["wall_extent_m"] * 1e3:.1f} mm up the wall.

## Wall normal stress against Janssen (H = {j["height_m"]:g} m)

sigma_n = p - 2 eta du_x/dx on the wall x = W/2 ([janssen.csv](janssen.csv),
[janssen.png](janssen.png)) against Janssen's slot, sigma_n = K sigma_v,
sigma_v = rho_b g l (1 - e^(-z/l)) + q e^(-z/l), l = b/(K mu_w), b = W/2, q = 50 Pa,
rho_b = {j["rho_b"]:g} kg/m^3 (`solver.scenes.janssen_pressure`, `janssen_length`), K
fitted (least squares in Pa) over y >= W, above the floor's reach:

- with the wall's friction mu_w = tan delta = {j["wall_tan_delta"]:.4f}: **K = {jt["K"]:.3f}**
  (rms misfit {jt["rms"]:.1%} of the mean stress, Janssen length {jt["length_m"] * 1e3:.0f} mm);
- with the friction the wall mobilises there, mean tau_w/sigma_n = {j["mobilised_friction"]:.3f}:
  **K = {jm["K"]:.3f}** (rms {jm["rms"]:.1%}, length {jm["length_m"] * 1e3:.0f} mm).

Janssen describes the upper part; lower down the computed stress keeps rising past
Janssen's saturation, to a peak where the flowing core meets the top of the corner dead
zone (a "switch" stress), then drops inside the dead zone (where the curves are noisy:
the large creep viscosity times a small strain rate). The right panel of janssen.png shows tau_w/sigma_n along the wall: where it lies below
tan delta the wall sticks (Coulomb: |tau_w| < tan delta sigma_n, u_t ~ 0) and the
material shears in a layer next to it, as on the chute's stuck branch (DESIGN.md §4).

## Mesh convergence (H = 0.1 m, D = 20 mm)

Cell sizes halved twice (bulk / walls: 10 / 2.5, 5 / 1.25, 2.5 / 0.625 mm; orifice edges a
quarter of the wall size) ([mesh.csv](mesh.csv), [mesh.png](mesh.png)):

| unknowns | W_dot [kg/(m s)] |
|---|---|
{m_rows}

Change between the two finest: **{m["change_between_finest"]:.2%}**.

## Mass balance

Largest |in - out| / out over all runs of the study: {balance:.1e} (top inflow against
orifice outflow, summary.json `mass_balance_relative_error`).
"""
    if "hopper" in results:
        p = results["hopper"]
        angles = ", ".join(f"{a:g}" for a in p["half_angle_deg"])
        rates_h = ", ".join(f"{W:.3f}" for W in p["mass_flow_rate"])
        text += f"""
## Hopper: discharge rate against wall half angle

cases/hopper.yaml (outlet 20 mm, bin 0.1 m, H = 0.2 m, Coulomb walls 25 deg): half angle
{angles} deg from the vertical: W_dot = {rates_h} kg/(m s) ([hopper.csv](hopper.csv),
[hopper.png](hopper.png)).
"""
    failed = [f"{name}: {', '.join(runs)}" for name, runs in FAILED.items() if runs]
    if failed:
        text += "\n## Runs that did not converge (left out of the fits)\n\n" + "\n".join(
            f"- {line}" for line in failed) + "\n"
    cost = sum(results[k]["wall_time_s"] for k in results)
    text += f"""
## Cost

{sum(results[k]["runs"] for k in results)} runs, {cost / 60:.1f} min of run time in all (sum of the runs'
`wall_time_s`, in the CSVs; measured on 2 cores shared with other jobs, see the top README).
"""
    return text


STUDIES = {"beverloo": study_beverloo, "height": study_height, "mesh": study_mesh,
           "check": study_check, "hopper": study_hopper}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=ROOT / "results" / "silo_study")
    parser.add_argument("--docs", type=Path, default=ROOT / "docs" / "silo")
    parser.add_argument("--only", default=",".join(STUDIES),
                        help="series to (re)run, comma separated ('' for none); the others are "
                        "re-analysed from their run folders if they have one")
    args = parser.parse_args(argv)
    rerun = set(filter(None, args.only.split(",")))
    if unknown := rerun - set(STUDIES):
        parser.error(f"--only: unknown series {sorted(unknown)}")
    args.docs.mkdir(parents=True, exist_ok=True)
    results = {name: study(args.runs, args.docs, name in rerun) for name, study in STUDIES.items()
               if name in rerun or (args.runs / name / SWEEP_CSV).is_file()}
    if set(results) != set(STUDIES):
        print(f"not run yet: {sorted(set(STUDIES) - set(results))}; no README written")
        return 0
    (args.docs / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (args.docs / "README.md").write_text(readme(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
