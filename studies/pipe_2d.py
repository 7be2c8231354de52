"""The fully developed pipe in (r, z) against its exact 1D reference (issue 14, must show):
docs/axisymmetric/pipe_2d.csv, pipe_2d.png and pipe_ranks.csv, quoted in the README.

Every run is cases/pipe_fully_developed.yaml at W = 20, 50, 100 d and delta = 22, 25,
28 deg, at 2x (slip branch) and 0.5x (stuck branch) the threshold flow rate, the case's
regularisation and mesh (tests/test_pipe.py's ``pipe_case``), except that the wall cells
are at most a quarter of the 1D shear band: W = 20 d at 22 deg on the stuck branch has a
0.39 mm band, 1.6 of the case's 0.25 mm cells, where the 1D guess fails, the full walk
takes a second attempt (70 Newton iterations) and the error is 5.0e-3 (measured); with
0.1 mm cells 5 iterations and 9.3e-4, the regularisation's own error. Errors from the run's
profile CSV at mid length against ``exact_pipe``: velocity L2 over the cross-section
(weighted by r) and along the radius, largest pressure error, the slip velocity's; also
the regularised 1D pipe (``regularised_pipe``) at the same eps against the exact one,
which is the part of the error the mesh cannot remove. pipe_ranks.csv: the default case
on 1 and 2 ranks (mpirun), largest differences of the profiles.

Usage (about 4 minutes, one rank at a time):

    OMP_NUM_THREADS=1 python studies/pipe_2d.py [--out docs/axisymmetric]
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from solver.case import Case  # noqa: E402
from solver.output import read_profile  # noqa: E402
from solver.pipe_reference import regularised_pipe  # noqa: E402
from solver.regularization import Scales  # noqa: E402
from solver.simulate import run_case  # noqa: E402

from test_pipe import CASE, cross_section_l2, pipe_case, reference_of  # noqa: E402

WIDTHS_D = (20.0, 50.0, 100.0)
ANGLES = (22.0, 25.0, 28.0)
FACTORS = {"slip": 2.0, "stuck": 0.5}


def regularisation_error(case, ref, r: np.ndarray) -> float:
    """The regularised 1D pipe at the case's final eps against the exact one (r-L2)."""
    s = Scales(1e-3, 2500.0, 9.81)
    reg = case.solver.regularization
    pipe = regularised_pipe(ref, eps=reg.shear_rate_eps * s.shear_rate,
                            eps_u=reg.slip_eps * s.velocity,
                            pressure_floor=reg.pressure_floor * s.stress,
                            inertial_number_cap=reg.inertial_number_cap)
    exact = ref.velocity(r)
    return cross_section_l2(pipe.velocity(r) - exact, r) / cross_section_l2(exact, r)


def one_run(width_d: float, angle: float, branch: str, folder: Path) -> dict[str, Any]:
    name = f"W{width_d:g}d_{angle:g}deg_{branch}"
    case = pipe_case(width_d * 1e-3, angle, FACTORS[branch], name)
    ref = reference_of(case)
    data = case.model_dump(mode="json")
    data["mesh"]["wall_cell_size"] = min(case.mesh.wall_cell_size, ref.band_width / 4)
    case = Case.model_validate(data)
    summary = run_case(case, folder / name)
    profile = read_profile(folder / name / "profile_mid.csv")
    r, speed = profile["x"], -profile["u_y"]
    exact = ref.velocity(r)
    return {"width_d": width_d, "angle_deg": angle, "branch": ref.branch,
            "mass_flow_rate_kg_s": case.flow.mass_flow_rate,
            "band_width_1d": ref.band_width, "wall_cell_size": case.mesh.wall_cell_size,
            "velocity_l2_section": cross_section_l2(speed - exact, r)
            / cross_section_l2(exact, r),
            "velocity_l2_radius": float(np.sqrt(np.trapezoid((speed - exact) ** 2, r)
                                                / np.trapezoid(exact ** 2, r))),
            "pressure_max_rel": float(np.max(np.abs(profile["pressure"] - ref.pressure))
                                      / ref.pressure),
            "slip_velocity": float(speed[-1]), "slip_velocity_1d": ref.slip_velocity,
            "regularised_1d_l2_section": regularisation_error(case, ref, r),
            "newton_iterations": summary["newton_iterations"], "attempts": summary["attempts"],
            "dofs": summary["dofs"], "wall_time_s": summary["wall_time_s"]}


def ranks(folder: Path) -> list[dict[str, Any]]:
    """The default pipe case on 1 and 2 ranks: largest relative profile differences."""
    runs = {}
    for n in (1, 2):
        out = folder / f"ranks{n}"
        command = [sys.executable, "-m", "solver.cli", "run", str(CASE), "--out", str(out)]
        if n > 1:
            command = [str(Path(sys.executable).parent / "mpirun"), "-n", str(n)] + command
        subprocess.run(command, check=True, capture_output=True, cwd=ROOT, timeout=900)
        runs[n] = (json.loads((out / "summary.json").read_text()),
                   read_profile(out / "profile_mid.csv"))
    (s1, p1), (s2, p2) = runs[1], runs[2]
    scale = np.max(np.abs(p1["u_y"]))
    return [{"quantity": key, "max_difference_relative": float(
                np.max(np.abs(p2[key] - p1[key])) / (scale if key.startswith("u_") else
                                                     np.max(np.abs(p1[key]))))}
            for key in ("u_x", "u_y", "pressure")] + [
        {"quantity": "mass_flow_rate", "max_difference_relative":
         abs(s2["mass_flow_rate"] - s1["mass_flow_rate"]) / s1["mass_flow_rate"]},
        {"quantity": "newton_iterations (1 rank, 2 ranks)",
         "max_difference_relative": f"{s1['newton_iterations']}, {s2['newton_iterations']}"}]


def plot(table: list[dict[str, Any]], path: Path) -> None:
    figure = Figure(figsize=(11, 4), layout="constrained")
    for ax, branch, bound in zip(figure.subplots(1, 2), ("slip", "stuck"), (1e-4, 1e-3),
                                 strict=True):
        for angle in ANGLES:
            rows = [t for t in table if t["branch"] == branch and t["angle_deg"] == angle]
            w = [t["width_d"] for t in rows]
            line, = ax.loglog(w, [t["velocity_l2_section"] for t in rows], "o-",
                              label=f"2D, delta = {angle:g} deg")
            ax.loglog(w, [t["regularised_1d_l2_section"] for t in rows], "x:",
                      color=line.get_color(), label=f"regularised 1D, {angle:g} deg")
        ax.axhline(bound, color="k", lw=0.8, ls="--", label=f"bound {bound:g}")
        ax.set_xlabel("W / d")
        ax.set_ylabel("velocity L2 error (cross-section)")
        ax.set_title(f"pipe vs exact 1D, {branch} branch")
        ax.legend(fontsize=7)
    figure.savefig(path, dpi=110)


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "axisymmetric")
    out = parser.parse_args().out
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        table = [one_run(w, a, b, folder) for w in WIDTHS_D for a in ANGLES for b in FACTORS]
        write_csv(out / "pipe_2d.csv", table)
        plot(table, out / "pipe_2d.png")
        write_csv(out / "pipe_ranks.csv", ranks(folder))
    for row in table:
        print({k: (f"{v:.3g}" if isinstance(v, float) else v) for k, v in row.items()})


if __name__ == "__main__":
    main()
