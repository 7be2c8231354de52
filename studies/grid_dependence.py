"""Grid dependence: shear-band width against the wall cell size h at eps_hat = 1e-6.

Not part of the test run. The fully developed chute (W = 50 d, delta = 25 deg) on the
slip branch (2x the threshold flow rate) and deep in the stuck branch (0.1x, low I),
on structured meshes whose cells do NOT follow the 1D yield line
(``mesh.align_to_yield_line: false``), wall cells h = d ... d/8 (bulk cells 4 h). Per
run: the velocity and solid-fraction band widths of postprocess.bands, the velocity L2
error against the exact 1D solution, and the share of the sheared part of the profile
where the mu(I) law is ill-posed (solver.wellposedness, I < 0.0194 or I > 0.852),
from the run's own inertial_number and from the 1D solution.

    python studies/grid_dependence.py    # writes docs/benchmarks/grid_dependence.{csv,png}
"""

from __future__ import annotations

import csv
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
OUT = ROOT / "docs" / "benchmarks"
WALL_CELLS = (1e-3, 5e-4, 2.5e-4, 1.25e-4)
BRANCHES = {"slip_2x": 2.0, "stuck_0.1x": 0.1}


def main() -> None:
    import solver.environment  # noqa: F401

    from test_stress import Stress, reference_of, stress_case

    from postprocess.bands import reference_bands, solid_fraction_band, velocity_band
    from solver.output import read_profile
    from solver.simulate import run_case
    from solver.wellposedness import ill_posed_fraction

    rows = []
    work = Path(os.environ.get("TMPDIR", "/tmp")) / "granflow_grid_dependence"
    for branch, flow in BRANCHES.items():
        for h in WALL_CELLS:
            name = f"{branch}_h{h:g}"
            case = stress_case(name, Stress(flow=flow, cell=4 * h, wall_cell=h))
            data = case.model_dump(mode="json")
            data["mesh"]["align_to_yield_line"] = False
            data["output"]["vtk"] = False
            case = type(case).model_validate(data)
            summary = run_case(case, work / name)
            profile = read_profile(work / name / "profile_mid.csv")
            ref = reference_of(case)
            bands = reference_bands(ref)
            rheology = case.material.rheology.build()
            x = profile["x"]
            exact = ref.velocity(x)
            l2 = lambda f: float(np.sqrt(np.trapezoid(f * f, x)))  # noqa: E731
            rows.append({
                "branch": branch, "wall_cell_size_m": h, "h_over_d": h / 1e-3,
                "dofs": summary["dofs"],
                "velocity_band_m": velocity_band(profile).end,
                "velocity_band_1d_m": bands.velocity,
                "solid_fraction_band_m": solid_fraction_band(
                    profile, rheology.phi_max, rheology.phi_min).end,
                "solid_fraction_band_1d_m": bands.solid_fraction,
                "velocity_l2_error": l2(-profile["u_y"] - exact) / l2(exact),
                "ill_posed_fraction": ill_posed_fraction(rheology, profile["inertial_number"]),
                "ill_posed_fraction_1d": ill_posed_fraction(rheology, ref.inertial_number(x)),
                "wall_inertial_number": float(profile["inertial_number"][-1]),
            })
            print(rows[-1], flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    with (OUT / "grid_dependence.csv").open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    plot(rows, OUT / "grid_dependence.png")


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_b, ax_e) = plt.subplots(1, 2, figsize=(10, 4))
    for branch in BRANCHES:
        mine = [r for r in rows if r["branch"] == branch]
        h = [r["h_over_d"] for r in mine]
        line, = ax_b.semilogx(h, [r["velocity_band_m"] / 1e-3 for r in mine], "o-",
                              label=f"{branch}: velocity band")
        ax_b.axhline(mine[0]["velocity_band_1d_m"] / 1e-3, color=line.get_color(), ls=":")
        line, = ax_b.semilogx(h, [r["solid_fraction_band_m"] / 1e-3 for r in mine], "s--",
                              label=f"{branch}: solid-fraction band")
        ax_b.axhline(mine[0]["solid_fraction_band_1d_m"] / 1e-3, color=line.get_color(), ls=":")
        ax_e.loglog(h, [r["velocity_l2_error"] for r in mine], "o-", label=branch)
    ax_b.set_xlabel("wall cell size h / d"), ax_b.set_ylabel("band width / d")
    ax_b.legend(fontsize=7), ax_b.set_title("dotted: exact 1D")
    ax_e.set_xlabel("wall cell size h / d"), ax_e.set_ylabel("velocity L2 error vs 1D")
    ax_e.legend(fontsize=8)
    fig.suptitle("fully developed chute, W = 50 d, δ = 25°, ε̂ = 1e-6, "
                 "mesh not aligned to the yield line")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
