"""Silo and hopper discharge study (issue 5): runs the series, writes docs/silo/.

    OMP_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python studies/silo_study.py [--runs DIR] [--docs DIR]
        [--only beverloo,height,mesh,hopper,beverloo_fine]

Every series is a ``granflow sweep`` (``solver.sweep.run_sweep``: each run starts from the
previous solution) of cases/silo_flat.yaml or cases/hopper.yaml with some keys changed;
run folders go under ``--runs`` (default results/silo_study), the CSVs, PNGs and
README.md with the fitted numbers under ``--docs`` (default docs/silo). ``--only`` reruns
some series and re-analyses the others from their run folders (their sweep.csv).

Series (flat silo W = 0.1 m = 100 d, Coulomb walls and floor delta = 25 deg, surcharge
50 Pa on the top, half domain):

* ``beverloo``: orifice width D = 6 ... 25 d at H = 0.1 m: Beverloo's C and k, the free
  exponent n of W_dot = A (D - k d)^n, the pure log-log slope;
* ``beverloo_fine``: the same fits for D = 8 ... 25 d on the finest mesh of ``mesh``;
* ``height``: fill height H = 0.05 ... 0.3 m at D = 20 d: rate against H; the H = 0.2 m
  run (the case itself) gives the dead-zone figure, the tallest run the wall normal
  stress against Janssen;
* ``mesh``: the H = 0.1 m, D = 20 d silo on three meshes (cell sizes / sqrt(2) each time);
* ``hopper``: cases/hopper.yaml over wall half angles.
"""

from __future__ import annotations

import solver.environment  # noqa: F401  (MPI before dolfinx)

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from mpi4py import MPI

from postprocess.plots import plot_speed_contour
from postprocess.profiles import read_solution
from solver.case import Case, load_case
from solver.output import write_atomic
from solver.sweep import SWEEP_CSV, Setting, csv_text, run_sweep, sweep_cases
from studies.silo_fits import (
    beverloo_fit,
    dead_zone,
    fit_janssen,
    janssen_wall_stress,
    pure_power_law_exponent,
    shifted_power_law_fit,
    wall_stresses,
)

ROOT = Path(__file__).resolve().parents[1]
SILO, HOPPER = ROOT / "cases" / "silo_flat.yaml", ROOT / "cases" / "hopper.yaml"
ORIFICE_WIDTHS = (0.006, 0.008, 0.010, 0.012, 0.015, 0.020, 0.025)
HEIGHTS = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3)
# (cell, wall cell) [m], refined by sqrt(2): at wall cells of 2.5 mm (4 along the half
# orifice) Newton finds no traction-free orifice at the default pressure floor (rejected,
# mean orifice pressure 0.61 rho_b g l)
MESHES = ((5.0e-3, 1.25e-3), (3.5355e-3, 8.8388e-4), (2.5e-3, 6.25e-4))
# the Beverloo series again on the finest mesh of the mesh series; smallest width last, so
# that a study cut short (sweep.csv is rewritten after every run) still has D = 10 ... 25 d
FINE_ORIFICE_WIDTHS = (0.010, 0.012, 0.015, 0.018, 0.020, 0.025, 0.008)
# widths that failed are run again with a more patient Newton (same final eps, so the same
# problem; another path to it)
PATIENT = (
    ("solver.newton.max_iterations", (50,)),
    ("solver.continuation.min_step_decades", (1.0 / 128,)),
)
HALF_ANGLES = (15.0, 22.5, 30.0, 45.0, 60.0, 75.0)
DEAD_ZONE_HEIGHT = 0.2
FRACTION = 1e-3  # dead zone: |u| < FRACTION x mean orifice speed
FAILED: dict[str, list[str]] = {}  # series -> runs that did not converge (left out)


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
    """Run a sweep (each case from the previous solution), or read its sweep.csv (written
    after every run too, so that a study stopped part way keeps the runs it finished)."""
    folder = runs / name
    if rerun:
        start = time.perf_counter()
        done: list[dict[str, Any]] = []

        def on_run(index: int, row: dict[str, Any]) -> None:
            done.append(row)
            if MPI.COMM_WORLD.rank == 0:
                write_atomic(folder / SWEEP_CSV, csv_text(done))
            print(
                f"  {name} {row['run']}: {row['status']}, "
                f"{row.get('mass_flow_rate', math.nan):.6g} kg/(m s), "
                f"{row['newton_iterations']} its, {row['wall_time_s']:.1f} s",
                flush=True,
            )

        run_sweep(cases, folder, MPI.COMM_WORLD, on_run=on_run)
        print(f"{name}: {time.perf_counter() - start:.0f} s", flush=True)
    if not (folder / SWEEP_CSV).is_file():  # a retry that was not needed
        return []
    with (folder / SWEEP_CSV).open() as stream:
        rows = list(csv.DictReader(stream))
    FAILED[name] = [
        f"{row['run']} ({row.get('reason', '')}; {float(row['wall_time_s']):.0f} s)"
        for row in rows
        if row["status"] != "converged"
    ]
    return [row for row in rows if row["status"] == "converged"]


def write_csv(path: Path, columns: dict[str, Any]) -> None:
    names = list(columns)
    with path.open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(names)
        for row in zip(*(np.atleast_1d(columns[n]) for n in names), strict=True):
            writer.writerow(
                [f"{v:.10g}" if isinstance(v, (float, np.floating)) else v for v in row]
            )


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
    return {
        "runs": len(rows),
        "newton_iterations": int(column(rows, "newton_iterations").sum()),
        "wall_time_s": float(column(rows, "wall_time_s").sum()),
        "dofs": [int(float(r["dofs"])) for r in rows],
        "warm_start_converged": [r.get("warm_start.converged", "") for r in rows],
        "max_mass_balance_error": float(column(rows, "mass_balance_relative_error").max()),
    }


def beverloo_series(
    name: str,
    widths: tuple[float, ...],
    mesh: dict[str, float],
    runs: Path,
    docs: Path,
    rerun: bool,
) -> dict[str, Any]:
    """Rate against orifice width at H = 0.1 m on one mesh (``mesh``: keys of the case's
    mesh section changed, {} for the case's own): Beverloo's C and k, the free exponent n of
    W_dot = A (D - k d)^n, the pure log-log slope; ``docs/<name>.csv``. Widths that fail
    are run again with PATIENT settings (run folder ``<name>_retry``)."""
    base = variant(SILO, False, geometry={"height": 0.1}, mesh=mesh)
    rows = series(name, sweep(base, SILO, ("geometry.orifice_width", widths)), runs, rerun)
    done = {float(row["geometry.orifice_width"]) for row in rows}
    if retry := tuple(w for w in widths if w not in done):
        rows += series(
            f"{name}_retry",
            sweep(base, SILO, ("geometry.orifice_width", retry), *PATIENT),
            runs,
            rerun,
        )
    rows.sort(key=lambda row: float(row["geometry.orifice_width"]))
    D, W = column(rows, "geometry.orifice_width"), column(rows, "mass_flow_rate")
    rho_b, g, d = bulk_density(base), base.gravity_magnitude, base.material.grain_diameter
    bev = beverloo_fit(D, W, rho_b, g, d)
    free = shifted_power_law_fit(D, W, d)
    phi_out = column(rows, "outflow_solid_fraction")
    volume = shifted_power_law_fit(D, W * base.material.rheology.phi_max / phi_out, d)  # at phi_max
    write_csv(
        docs / f"{name}.csv",
        {
            "orifice_width_m": D,
            "mass_flow_rate_kg_per_m_s": W,
            "mass_flow_in_kg_per_m_s": column(rows, "mass_flow_in"),
            "mass_balance_relative_error": column(rows, "mass_balance_relative_error"),
            "beverloo_fit_kg_per_m_s": bev.C * rho_b * math.sqrt(g) * (D - bev.k * d) ** 1.5,
            "free_power_law_fit_kg_per_m_s": free.A * (D - free.k * d) ** free.n,
            "outflow_solid_fraction": phi_out,
            "dofs": column(rows, "dofs"),
            "newton_iterations": column(rows, "newton_iterations"),
            "wall_time_s": column(rows, "wall_time_s"),
        },
    )
    return {
        "cell_size_m": base.mesh.cell_size,
        "wall_cell_size_m": base.mesh.wall_cell_size,
        "orifice_width_m": D.tolist(),
        "mass_flow_rate": W.tolist(),
        "rho_b": rho_b,
        "g": g,
        "d": d,
        "beverloo": {"C": bev.C, "k": bev.k, "rms": bev.rms},
        "free_power_law": {"A": free.A, "k": free.k, "n": free.n, "rms": free.rms},
        "pure_power_law_n": pure_power_law_exponent(D, W),
        "phi_max": base.material.rheology.phi_max,
        "outflow_solid_fraction": phi_out.tolist(),
        "volume_flux_free_power_law": {
            "A": volume.A,
            "k": volume.k,
            "n": volume.n,
            "rms": volume.rms,
        },
        **run_summary(rows),
    }


def study_beverloo(runs: Path, docs: Path, rerun: bool) -> dict[str, Any]:
    """The case's mesh, D = 6 ... 25 d."""
    return beverloo_series("beverloo", ORIFICE_WIDTHS, {}, runs, docs, rerun)


def study_beverloo_fine(runs: Path, docs: Path, rerun: bool) -> dict[str, Any]:
    """The finest mesh of the mesh series, D = 8 ... 25 d."""
    cell, wall = MESHES[-1]
    return beverloo_series(
        "beverloo_fine",
        FINE_ORIFICE_WIDTHS,
        {"cell_size": cell, "wall_cell_size": wall},
        runs,
        docs,
        rerun,
    )


def compare_beverloo(coarse: dict[str, Any], fine: dict[str, Any]) -> dict[str, Any]:
    """The case mesh's rates against the finest mesh's at the widths both have, and the case
    mesh's fits over those widths only (the same range as the fine series)."""
    D, W = np.array(coarse["orifice_width_m"]), np.array(coarse["mass_flow_rate"])
    common = np.isin(np.round(D, 9), np.round(fine["orifice_width_m"], 9))
    W_fine = np.array(
        [
            W_f
            for D_f, W_f in zip(fine["orifice_width_m"], fine["mass_flow_rate"])
            if np.isclose(D_f, D[common]).any()
        ]
    )
    bev = beverloo_fit(D[common], W[common], coarse["rho_b"], coarse["g"], coarse["d"])
    free = shifted_power_law_fit(D[common], W[common], coarse["d"])
    return {
        "orifice_width_m": D[common].tolist(),
        "case_mesh_over_fine_minus_1": (W[common] / W_fine - 1).tolist(),
        "case_mesh_same_widths": {
            "beverloo": {"C": bev.C, "k": bev.k, "rms": bev.rms},
            "free_power_law": {"A": free.A, "k": free.k, "n": free.n, "rms": free.rms},
            "pure_power_law_n": pure_power_law_exponent(D[common], W[common]),
        },
    }


def plot_beverloo(series_: dict[str, dict[str, Any]], path: Path) -> None:
    """Rate against width with the Beverloo fits (left), against D - k d with the free
    power-law fits in log-log axes (right), one colour per mesh."""
    figure = Figure(figsize=(10, 4.2), layout="constrained")
    left, right = figure.subplots(1, 2)
    for (label, r), colour, marker in zip(series_.items(), ("C0", "C1"), ("o", "s")):
        D, W = np.array(r["orifice_width_m"]), np.array(r["mass_flow_rate"])
        d, bev, free = r["d"], r["beverloo"], r["free_power_law"]
        fine = np.linspace(D.min() * 0.9, D.max() * 1.05, 200)
        scale = r["rho_b"] * math.sqrt(r["g"])
        left.plot(D / d, W, marker, color=colour, mfc="none", label=label)
        left.plot(
            fine / d,
            bev["C"] * scale * (fine - bev["k"] * d) ** 1.5,
            "-",
            color=colour,
            label=f"Beverloo: C = {bev['C']:.3f}, k = {bev['k']:.2f}",
        )
        shifted = D - free["k"] * d
        right.loglog(shifted / d, W, marker, color=colour, mfc="none", label=label)
        right.loglog(
            shifted / d,
            free["A"] * shifted ** free["n"],
            "-",
            color=colour,
            label=f"A (D - k d)^n: n = {free['n']:.3f}, k = {free['k']:.2f}",
        )
    left.set(xlabel="orifice width D / d", ylabel="discharge rate W [kg/(m s)]")
    left.legend(fontsize=8)
    right.set(xlabel="(D - k d) / d, k of each free fit", ylabel="W [kg/(m s)]")
    right.legend(fontsize=8)
    _save(figure, path)


def study_height(runs: Path, docs: Path, rerun: bool) -> dict[str, Any]:
    case = variant(SILO, True)
    rows = series("height", sweep(case, SILO, ("geometry.height", HEIGHTS)), runs, rerun)
    H, W = column(rows, "geometry.height"), column(rows, "mass_flow_rate")
    width = case.geometry.width
    write_csv(
        docs / "height.csv",
        {
            "fill_height_m": H,
            "height_over_width": H / width,
            "mass_flow_rate_kg_per_m_s": W,
            "mass_balance_relative_error": column(rows, "mass_balance_relative_error"),
            "dofs": column(rows, "dofs"),
            "newton_iterations": column(rows, "newton_iterations"),
            "wall_time_s": column(rows, "wall_time_s"),
        },
    )
    figure, axes = _axes()
    axes.plot(H / width, W, "o-")
    axes.axvline(2.0, color="grey", linestyle=":")
    axes.set(
        xlabel="fill height H / W", ylabel="discharge rate W [kg/(m s)]", ylim=(0, 1.15 * W.max())
    )
    _save(figure, docs / "height.png")
    beyond = W[H >= 2 * width]
    result = {
        "fill_height_m": H.tolist(),
        "mass_flow_rate": W.tolist(),
        "spread_beyond_2W": float((beyond.max() - beyond.min()) / beyond.mean()),
        "spread_from_W": float((W[H >= width].max() - W[H >= width].min()) / W[H >= width].mean()),
        **run_summary(rows),
    }
    result["dead_zone"] = study_dead_zone(rows, runs, docs, case)
    result["janssen"] = study_janssen(rows, runs, docs, case)
    return result


def _run_folder(rows: list[dict[str, Any]], runs: Path, key: str, value: float) -> Path:
    row = next(r for r in rows if math.isclose(float(r[key]), value))
    return runs / "height" / row["run"]


def study_dead_zone(
    rows: list[dict[str, Any]], runs: Path, docs: Path, case: Case
) -> dict[str, Any]:
    """Corner dead zone of the H = 0.2 m silo (the case), |u| < 1e-3 x orifice speed."""
    g = case.geometry
    grid = read_solution(_run_folder(rows, runs, "geometry.height", DEAD_ZONE_HEIGHT))
    zone = dead_zone(grid, g.width, DEAD_ZONE_HEIGHT, g.orifice_width, FRACTION)
    plot_speed_contour(
        grid,
        docs / "dead_zone.png",
        zone.threshold,
        low=zone.threshold / 100,
        title=f"white: speed = 1e-3 x orifice speed {zone.orifice_speed:.3f} m/s",
        mirror=True,
    )
    return {
        "orifice_speed": zone.orifice_speed,
        "threshold": zone.threshold,
        "area_one_corner_m2": zone.area,
        "floor_extent_m": zone.floor_extent,
        "wall_extent_m": zone.wall_extent,
        "sampling_spacing_m": zone.spacing,
        "fraction_of_silo_area": 2 * zone.area / (g.width * DEAD_ZONE_HEIGHT),
    }


def study_janssen(rows: list[dict[str, Any]], runs: Path, docs: Path, case: Case) -> dict[str, Any]:
    """Wall normal stress of the tallest converged silo against Janssen's sigma_n(z), K fitted where
    the floor does not reach (y >= W), with the wall's tan(delta) and with the friction
    the wall actually mobilises there (mean tau/sigma_n: the wall may stick)."""
    g, height = case.geometry, max(column(rows, "geometry.height"))
    grid = read_solution(_run_folder(rows, runs, "geometry.height", height))
    y = np.linspace(0.0, height, 301)
    wall = wall_stresses(grid, 0.5 * g.width, y, step=1e-2 * case.mesh.wall_cell_size)
    depth = height - y
    rho_b, gm, b = bulk_density(case), case.gravity_magnitude, 0.5 * g.width
    tan_delta, q = case.walls.tan_delta, case.top.surcharge
    fitted = (y >= g.width) & (depth > 0)
    mobilised = float(np.mean(wall["friction"][fitted]))
    fits = {
        label: fit_janssen(depth[fitted], wall["sigma_n"][fitted], rho_b, gm, b, mu, q)
        for label, mu in (("tan_delta", tan_delta), ("mobilised", mobilised))
    }
    curves = {
        label: janssen_wall_stress(depth, f.K, rho_b, gm, b, f.tan_delta, q)
        for label, f in fits.items()
    }
    write_csv(
        docs / "janssen.csv",
        {
            "y_m": y,
            "depth_m": depth,
            "wall_normal_stress_Pa": wall["sigma_n"],
            "wall_pressure_Pa": wall["pressure"],
            "wall_shear_stress_Pa": wall["tau"],
            "mobilised_friction": wall["friction"],
            "janssen_tan_delta_Pa": curves["tan_delta"],
            "janssen_mobilised_Pa": curves["mobilised"],
        },
    )
    figure = Figure(figsize=(10, 5), layout="constrained")
    axes, friction = figure.subplots(1, 2, sharey=True)
    axes.plot(wall["sigma_n"], depth, "-", label="granflow: wall normal stress")
    axes.plot(wall["pressure"], depth, ":", label="granflow: pressure at the wall")
    for label, text in (("tan_delta", "tan delta"), ("mobilised", "mobilised friction")):
        f = fits[label]
        axes.plot(
            curves[label],
            depth,
            "--",
            label=f"Janssen, {text} {f.tan_delta:.3f}: K = {f.K:.3f} (fit, y >= W)",
        )
    axes.axhline(height - g.width, color="grey", linestyle=":")
    axes.invert_yaxis()
    axes.set(xlabel="normal stress on the wall [Pa]", ylabel="depth below the top z [m]")
    axes.legend(fontsize=8)
    friction.plot(wall["friction"], depth, "-", label="tau_w / sigma_n")
    friction.axvline(tan_delta, color="k", linestyle="--", label="tan delta")
    friction.axvline(
        case.material.rheology.build().G_jammed, color="grey", linestyle=":", label="mu_s"
    )
    friction.set(xlabel="mobilised wall friction", xlim=(0, 1.2 * tan_delta))
    friction.legend(fontsize=8)
    _save(figure, docs / "janssen.png")
    return {
        "height_m": height,
        "fit_range_y_m": [g.width, height],
        "rho_b": rho_b,
        "wall_tan_delta": tan_delta,
        "mobilised_friction": mobilised,
        **{
            label: {"K": f.K, "rms": f.rms, "length_m": f.length, "saturated_Pa": f.saturated}
            for label, f in fits.items()
        },
    }


def study_mesh(runs: Path, docs: Path, rerun: bool) -> dict[str, Any]:
    base = variant(SILO, False, geometry={"height": 0.1})
    cases = [
        sweep(base, SILO, ("mesh.cell_size", (cell,)), ("mesh.wall_cell_size", (wall,)))[0]
        for cell, wall in MESHES
    ]
    rows = series("mesh", cases, runs, rerun)
    W, dofs = column(rows, "mass_flow_rate"), column(rows, "dofs")
    change = np.abs(np.diff(W)) / W[1:]
    write_csv(
        docs / "mesh.csv",
        {
            "cell_size_m": column(rows, "mesh.cell_size"),
            "wall_cell_size_m": column(rows, "mesh.wall_cell_size"),
            "dofs": dofs,
            "mass_flow_rate_kg_per_m_s": W,
            "change_from_previous": np.concatenate([[math.nan], change]),
            "mass_balance_relative_error": column(rows, "mass_balance_relative_error"),
            "newton_iterations": column(rows, "newton_iterations"),
            "wall_time_s": column(rows, "wall_time_s"),
        },
    )
    figure, axes = _axes()
    axes.semilogx(dofs, W, "o-")
    axes.set(xlabel="unknowns", ylabel="discharge rate W [kg/(m s)]")
    _save(figure, docs / "mesh.png")
    return {
        "dofs": dofs.tolist(),
        "mass_flow_rate": W.tolist(),
        "change_between_finest": float(change[-1]),
        **run_summary(rows),
    }


def study_hopper(runs: Path, docs: Path, rerun: bool) -> dict[str, Any]:
    cases = sweep(variant(HOPPER, False), HOPPER, ("geometry.half_angle_deg", HALF_ANGLES))
    rows = series("hopper", cases, runs, rerun)
    angle, W = column(rows, "geometry.half_angle_deg"), column(rows, "mass_flow_rate")
    write_csv(
        docs / "hopper.csv",
        {
            "half_angle_deg": angle,
            "mass_flow_rate_kg_per_m_s": W,
            "mass_balance_relative_error": column(rows, "mass_balance_relative_error"),
            "dofs": column(rows, "dofs"),
            "newton_iterations": column(rows, "newton_iterations"),
            "wall_time_s": column(rows, "wall_time_s"),
        },
    )
    figure, axes = _axes()
    axes.plot(angle, W, "o-")
    axes.set(
        xlabel="wall half angle from the vertical [deg]",
        ylabel="discharge rate W [kg/(m s)]",
        ylim=(0, 1.15 * W.max()),
    )
    _save(figure, docs / "hopper.png")
    return {"half_angle_deg": angle.tolist(), "mass_flow_rate": W.tolist(), **run_summary(rows)}


def phi_range(series_: dict[str, Any]) -> str:
    phi = series_["outflow_solid_fraction"]
    return f"{phi[0]:.3f} ... {phi[-1]:.3f}"


def readme(results: dict[str, Any]) -> str:
    """docs/silo/README.md: the measured figures, with the definitions used."""
    b, h, m = results["beverloo"], results["height"], results["mesh"]
    z, j = h["dead_zone"], h["janssen"]
    jt, jm = j["tan_delta"], j["mobilised"]
    f, cmp = results["beverloo_fine"], compare_beverloo(b, results["beverloo_fine"])
    same = cmp["case_mesh_same_widths"]
    fine_rate = dict(zip(f["orifice_width_m"], f["mass_flow_rate"]))
    diff = dict(zip(cmp["orifice_width_m"], cmp["case_mesh_over_fine_minus_1"]))
    bev_rows = "\n".join(
        f"| {D * 1e3:g} | {W:.3f} | "
        + (f"{fine_rate[D]:.3f} | {diff[D]:+.2%} |" if D in diff else "- | - |")
        for D, W in zip(b["orifice_width_m"], b["mass_flow_rate"])
    )
    worst_D = max(diff, key=lambda D: abs(diff[D]))
    worst_diff = abs(diff[worst_D])

    def fit_row(label: str, r: dict[str, Any], widths: list[float]) -> str:
        bev, free = r["beverloo"], r["free_power_law"]
        return (
            f"| {label} | {', '.join(f'{D * 1e3:g}' for D in widths)} | "
            f"{bev['C']:.3f} | {bev['k']:.2f} | {bev['rms']:.2%} | **{free['n']:.3f}** | "
            f"{free['k']:.2f} | {free['rms']:.2%} | {r['pure_power_law_n']:.3f} |"
        )

    fit_rows = "\n".join(
        [
            fit_row("case mesh", b, b["orifice_width_m"]),
            fit_row("case mesh, fine series' widths", same, cmp["orifice_width_m"]),
            fit_row("finest mesh", f, f["orifice_width_m"]),
        ]
    )
    verdict = "inside" if abs(f["free_power_law"]["n"] - 1.5) <= 0.1 else "outside"
    failed_fine = FAILED.get("beverloo_fine", []) + FAILED.get("beverloo_fine_retry", [])
    fine_failed = (
        "Finest-mesh runs that did not converge (left out): "
        + "; ".join(failed_fine)
        + ". Widths in beverloo_fine_retry ran with "
        + ", ".join(f"{key} = {values[0]:g}" for key, values in PATIENT)
        + " (the same final regularization)."
        if failed_fine
        else ""
    )
    heights = ", ".join(f"{H:g}" for H in h["fill_height_m"])
    h_rates = ", ".join(f"{W:.3f}" for W in h["mass_flow_rate"])
    m_rows = "\n".join(f"| {dofs} | {W:.4f} |" for dofs, W in zip(m["dofs"], m["mass_flow_rate"]))
    balance = max(results[k]["max_mass_balance_error"] for k in results)
    text = f"""# Silo and hopper discharge (issue 5)

Generated by `studies/silo_study.py` from the runs it made (each series one `granflow sweep`,
`solver.sweep.run_sweep`; every series here changes the geometry or the mesh, so every run
starts from the case's own guess: the sweep reuses a previous solution only on the same
geometry and mesh). Every number below is measured, none is an input. Flat silo: cases/silo_flat.yaml (W = 0.1 m = 100 d, d = 1 mm, rho_p = 2500 kg/m^3,
Coulomb walls and floor delta = 25 deg, 50 Pa surcharge on the top, inflow allowed,
traction-free orifice, half domain). Discharge rates are per metre of depth, whole width.
All runs at the silo's default pressure floor, 1 rho_p g d; a run that converges to a
state whose orifice carries pressure (not traction free) is rejected and listed at the end.
How the rate depends on the floor: [pressure_floor/README.md](pressure_floor/README.md).

## Beverloo: discharge rate against orifice width

H = 0.1 m, on two meshes: the case's (5 mm bulk, 1.25 mm at walls, floor and orifice,
orifice edges 0.31 mm; [beverloo.csv](beverloo.csv)) and the finest of the mesh study
below (2.5 / 0.625 / 0.16 mm; [beverloo_fine.csv](beverloo_fine.csv)); both in
[beverloo.png](beverloo.png). W_dot [kg/(m s)]:

| D [mm] | case mesh | finest mesh | case / finest - 1 |
|---|---|---|---|
{bev_rows}

Fits, each by `studies.silo_fits` (least squares in relative / log residuals):

- Beverloo, exponent 3/2: W_dot = C rho_b sqrt(g) (D - k d)^(3/2) with
  rho_b = rho_p phi_max = {b["rho_b"]:g} kg/m^3 (the bulk away from the orifice is at
  phi_max; the solid fraction at the orifice is lower, and that dilation is part of C);
- free exponent: n of W_dot = A (D - k d)^n with A, k and n all fitted (a power law in
  the effective width D - k d);
- pure log-log slope of W_dot ~ D^n (no shift): it folds the k d shift into n and comes
  out steeper at small D / d; that is why the free fit keeps k.

| series | widths [mm] | C | k (Beverloo) | rms | **free n** | k (free) | rms | log-log slope |
|---|---|---|---|---|---|---|---|---|
{fit_rows}

On the widths both meshes have, the case mesh's rate lies {min(abs(v) for v in diff.values()):.1%} to
{worst_diff:.1%} off the finest mesh's (largest at D = {worst_D * 1e3:g} mm; the mesh study below, at D = 20 mm
only, had suggested {m["change_between_finest"]:.1%}). Over the same widths the
free exponent is {same["free_power_law"]["n"]:.3f} on the case mesh against
{f["free_power_law"]["n"]:.3f} on the finest ({len(cmp["orifice_width_m"])} widths for the 3 parameters
A, k, n: the case mesh's error at D = {worst_D * 1e3:g} mm alone moves that fit's n and k far),
and the case mesh's full series (D = 6 ... 25 mm) gives {b["free_power_law"]["n"]:.3f}. The finest mesh is the better resolved of the two and the
one to quote; its own error is not measured (no finer mesh was run): **C = {f["beverloo"]["C"]:.3f}, k = {f["beverloo"]["k"]:.2f},
free exponent n = {f["free_power_law"]["n"]:.3f}** (k = {f["free_power_law"]["k"]:.2f}), {verdict} 1.5 +- 0.1.
There the free power law fits to rms {f["free_power_law"]["rms"]:.2%}, Beverloo's exponent 3/2 to
{f["beverloo"]["rms"]:.2%}; the widths span only D = {f["orifice_width_m"][0] * 1e3:g} ... {f["orifice_width_m"][-1] * 1e3:g} mm, where k and n trade off.
{fine_failed}

The discharge is dilated: its mean solid fraction (summary.json `outflow_solid_fraction`,
mass over rho_p times volume flux through the orifice) is {phi_range(f)} on the finest
mesh from the smallest to the largest width ({phi_range(b)} on the case mesh; phi_max =
{b["phi_max"]:g}). The volume flux, W_dot phi_max / phi_out (the rate the same velocities
would carry at phi_max), has free exponent **n = {f["volume_flux_free_power_law"]["n"]:.3f}** on the
finest mesh (k = {f["volume_flux_free_power_law"]["k"]:.2f}, rms {f["volume_flux_free_power_law"]["rms"]:.2%}) and
{b["volume_flux_free_power_law"]["n"]:.3f} on the case mesh: the dilation, stronger at small orifices (the
orifice's inertial number grows as D falls), adds {f["free_power_law"]["n"] - f["volume_flux_free_power_law"]["n"]:.3f} to the
exponent of the mass rate. Beverloo's law is written for the mass rate with the bulk
density; in this model the mass rate's exponent is the one above.

## Fill height

D = 20 mm, the case's mesh. H = {heights} m: W_dot = {h_rates} kg/(m s)
([height.csv](height.csv), [height.png](height.png)). Spread (max - min)/mean over
H >= 2W: {h["spread_beyond_2W"]:.2%}; over H >= W: {h["spread_from_W"]:.2%}. Each height has
its own mesh (same sizes); the scatter is of the size of this mesh's discretisation error
at a given geometry (up to {worst_diff:.0%} in the Beverloo table above), not a trend with H.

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

Cell sizes divided by sqrt(2) twice (bulk / walls: 5 / 1.25, 3.54 / 0.884, 2.5 / 0.625 mm;
orifice edges a quarter of the wall size; on a mesh coarser still, 10 / 2.5 mm, Newton finds
no traction-free orifice at the default pressure floor) ([mesh.csv](mesh.csv), [mesh.png](mesh.png)):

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
        text += (
            (
                "\n## Runs that did not converge or were rejected\n\nA width that failed in a "
                "Beverloo series ran again in its `_retry` series; the fits hold the widths "
                "where either converged.\n\n"
            )
            + "\n".join(f"- {line}" for line in failed)
            + "\n"
        )
    cost = sum(results[k]["wall_time_s"] for k in results)
    text += f"""
## Cost

{sum(results[k]["runs"] for k in results)} runs, {cost / 60:.1f} min of run time in all (sum of the runs'
`wall_time_s`, in the CSVs; measured on 2 cores shared with other jobs, see the top README).
"""
    return text


STUDIES = {
    "beverloo": study_beverloo,
    "height": study_height,
    "mesh": study_mesh,
    "hopper": study_hopper,
    "beverloo_fine": study_beverloo_fine,
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=ROOT / "results" / "silo_study")
    parser.add_argument("--docs", type=Path, default=ROOT / "docs" / "silo")
    parser.add_argument(
        "--only",
        default=",".join(STUDIES),
        help="series to (re)run, comma separated ('' for none); the others are "
        "re-analysed from their run folders if they have one",
    )
    args = parser.parse_args(argv)
    rerun = set(filter(None, args.only.split(",")))
    if unknown := rerun - set(STUDIES):
        parser.error(f"--only: unknown series {sorted(unknown)}")
    args.docs.mkdir(parents=True, exist_ok=True)
    results = {
        name: study(args.runs, args.docs, name in rerun)
        for name, study in STUDIES.items()
        if name in rerun or (args.runs / name / SWEEP_CSV).is_file()
    }
    if set(results) != set(STUDIES):
        print(f"not run yet: {sorted(set(STUDIES) - set(results))}; no README written")
        return 0
    plot_beverloo(
        {"case mesh": results["beverloo"], "finest mesh": results["beverloo_fine"]},
        args.docs / "beverloo.png",
    )
    text = readme(results)
    results["beverloo_comparison"] = compare_beverloo(results["beverloo"], results["beverloo_fine"])
    (args.docs / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (args.docs / "README.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
