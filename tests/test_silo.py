"""Flat-bottomed silo discharging through a traction-free slot (cases/silo_flat.yaml):
convergence, mass balance and the discharge rate against Beverloo's law (DESIGN.md §3).

Three orifice widths D = 10, 15, 20 d on a coarse mesh (1 cm bulk cells, 1.25 mm along
walls, floor and orifice; 6.6-7.5k unknowns, ~15 s each), the silo of the case with the
fill height halved to H = 0.1 m (the discharge does not depend on it: 15.88 kg/(m s) at
D = 20 d here against 15.86 at H = 0.2 m on the case's mesh).

Measured on this mesh, D = 10, 15, 20 mm: W = 5.17, 9.99, 15.88 kg/(m s). Beverloo's
W = C rho_b sqrt(g) (D - k d)^1.5 with rho_b = rho_p phi_max fits them with C = 1.288,
k = 1.00 (least squares in relative residuals, studies.silo_fits.beverloo_fit; relative rms
0.25 %). The free exponent, n of W = A (D - k d)^n with A, k, n all free (exact through
3 points), is 1.588 (k = 0.26); a pure power law W ~ D^n, which folds the k d shift into
n, has slope 1.62. The k d correction is of the size of the orifice cells here: it carries discretisation error
(the orifice edges are singular points, Coulomb floor against a free boundary) as much
as physics, and the tolerances below are loose accordingly.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from studies.silo_fits import beverloo_fit, pure_power_law_exponent, shifted_power_law_fit
from solver.case import Case, load_case
from solver.output import read_profile
from solver.simulate import SolveFailed, run_case

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "cases" / "silo_flat.yaml"
WIDTHS = (0.010, 0.015, 0.020)


def silo_case(orifice_width: float) -> Case:
    data = load_case(CASE).model_dump(mode="json")
    data["name"] = f"silo_D{orifice_width * 1e3:.0f}mm"
    data["geometry"].update(orifice_width=orifice_width, height=0.1)
    data["mesh"].update(cell_size=1.0e-2, wall_cell_size=1.25e-3)
    data["output"] = {"vtk": False, "profiles": [
        {"name": "orifice", "start": [0.0, 0.0], "end": [0.5 * orifice_width, 0.0],
         "points": 51}]}
    return Case.model_validate(data)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[float, tuple[Case, dict, Path]]:
    results = {}
    for width in WIDTHS:
        case = silo_case(width)
        out = tmp_path_factory.mktemp(case.name)
        results[width] = (case, run_case(case, out), out)
    return results


def test_converges(runs):
    for case, summary, _ in runs.values():
        assert summary["status"] == "converged", case.name
        assert summary["newton"]["final_eps_hat"] == pytest.approx(1e-6)


def test_mass_balance(runs):
    """What enters through the top leaves through the orifice (whole width, to 1e-8)."""
    for _, summary, _ in runs.values():
        assert summary["mass_flow_rate"] > 0
        assert summary["mass_flow_in"] == pytest.approx(summary["mass_flow_rate"], rel=1e-8)
        assert summary["mass_balance_relative_error"] <= 1e-8


def test_beverloo(runs):
    """W = C rho_b sqrt(g) (D - k d)^1.5 fits (C = 1.288, k = 1.00 measured), and the free
    exponent n of W = A (D - k d)^n (A, k, n fitted) is within 0.2 of 1.5 (1.588 measured;
    the pure log-log slope, 1.62, is printed only: the k d shift steepens it)."""
    case = next(iter(runs.values()))[0]
    rho_b = case.material.grain_density * case.material.rheology.phi_max
    g, d = case.gravity_magnitude, case.material.grain_diameter
    D = np.array(sorted(runs))
    W = np.array([runs[w][1]["mass_flow_rate"] for w in sorted(runs)])
    fit = beverloo_fit(D, W, rho_b, g, d)
    free = shifted_power_law_fit(D, W, d)
    print(f"Beverloo: D = {D} m, W = {W} kg/(m s): C = {fit.C:.4f}, k = {fit.k:.3f}; free "
          f"n = {free.n:.4f} (k = {free.k:.3f}); log-log slope {pure_power_law_exponent(D, W):.4f}")
    assert fit.rms <= 0.02
    assert 0.8 <= fit.C <= 1.8
    assert -1.0 <= fit.k <= 3.0
    assert free.rms <= 1e-6          # three widths, three parameters: an exact fit
    assert abs(free.n - 1.5) <= 0.2


def test_orifice_is_traction_free(runs):
    """Away from its edges (the last cell, a singular point) the orifice carries a
    pressure below the case's pressure floor p_floor = rho_p g d (-7.8 .. -4.7 Pa measured
    against ~1 kPa in the silo): sqrt(p) is evaluated at the floored p there, and the
    grains leave downwards everywhere."""
    case, _, out = runs[0.020]
    p_floor = (case.solver.regularization.pressure_floor * case.material.grain_density
               * case.gravity_magnitude * case.material.grain_diameter)
    profile = read_profile(out / "profile_orifice.csv")
    inner = profile["x"] <= 0.35 * case.geometry.orifice_width
    assert np.max(np.abs(profile["pressure"][inner])) <= p_floor
    assert np.all(profile["u_y"] < 0)


def test_orifice_carries_no_pressure(runs):
    """summary.json's median pressure on the traction-free orifice is small against the
    pressure scale rho_b g l (l = D/2 on the half domain): -5.0, -2.8, -0.4 Pa measured
    (-0.034 ... -0.005 rho_b g l; the floor holds the grains where p < 0)."""
    for case, summary, _ in runs.values():
        rho_b = case.material.grain_density * case.material.rheology.phi_max
        scale = rho_b * case.gravity_magnitude * 0.5 * case.geometry.orifice_width
        median = summary["free_opening_pressure"]["orifice"]
        print(f"{case.name}: median orifice pressure {median:.3g} Pa = {median / scale:.3g} rho_b g l")
        assert median <= 0.02 * scale


def test_state_with_pressure_on_the_orifice_is_rejected(tmp_path):
    """At a pressure floor of 0.1 rho_p g d, started at eps_hat = 0.1, Newton converges to a
    state whose orifice carries ~1 rho_b g l (median 167 Pa measured), which sigma.n = 0
    does not allow: the run fails (exit 3 from the CLI) with that reason and writes no
    results."""
    data = silo_case(0.020).model_dump(mode="json")
    data["solver"]["regularization"]["pressure_floor"] = 0.1
    data["solver"]["continuation"]["start"] = 0.1
    case = Case.model_validate(data)
    with pytest.raises(SolveFailed) as failure:
        run_case(case, tmp_path / "run")
    summary = failure.value.summary
    print(summary["reason"])
    assert "traction-free orifice carries pressure" in summary["reason"]
    assert summary["status"] == "failed"
    assert summary["free_opening_pressure"]["orifice"] > 50.0
    assert not (tmp_path / "run" / "profile_orifice.csv").exists()


def test_pressure_carrying_state_is_left_by_a_new_walk(runs, tmp_path):
    """On the case's mesh at D = 15 d (H = 0.1 m) the walk from eps_hat = 1e-2 ends in a
    state whose orifice carries pressure (median 25 Pa, 9.615 kg/(m s) measured); the run
    walks again from the case's own guess from 10^0.5 x the start and ends traction free:
    its rate agrees with the coarse mesh's D = 15 d (9.964 against 9.988 measured), where
    the rejected state was 3.7 % lower than the latter."""
    data = silo_case(0.015).model_dump(mode="json")
    data["mesh"] = load_case(CASE).model_dump(mode="json")["mesh"]
    case = Case.model_validate(data)
    summary = run_case(case, tmp_path / "run")
    print(summary["mass_flow_rate"], summary["free_opening_pressure"])
    assert summary["newton"]["stages"][0]["eps_hat"] == pytest.approx(1e-2)
    assert any(stage["eps_hat"] == pytest.approx(10 ** -1.5)
               for stage in summary["newton"]["stages"])
    coarse = runs[0.015][1]["mass_flow_rate"]
    assert summary["mass_flow_rate"] == pytest.approx(coarse, rel=0.01)


def test_sweep_on_two_ranks(runs, tmp_path):
    """`mpirun -n 2 granflow sweep --set top.surcharge=50,100` on the D = 20 d silo: one CSV
    row per run; the first (from the case's own guess) gives the serial run's rate, the
    second starts from the first's solution (44 Newton iterations against 183 cold,
    measured); the discharge does not feel the doubled surcharge (Beverloo: the rate does
    not depend on the load above the orifice; 15.8835 -> 15.8811 kg/(m s) measured).
    ~55 s at load average 4 (two runs on two ranks)."""
    case = runs[0.020][0]
    case_file = tmp_path / "silo.yaml"
    case_file.write_text(json.dumps(case.model_dump(mode="json")))
    mpirun = Path(sys.executable).parent / "mpirun"
    result = subprocess.run([str(mpirun), "-n", "2", sys.executable, "-m", "solver.cli", "sweep",
                             str(case_file), "--set", "top.surcharge=50,100",
                             "--out", str(tmp_path / "sweep")],
                            capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert result.returncode == 0, result.stderr[-3000:]
    with (tmp_path / "sweep" / "sweep.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    print([(r["top.surcharge"], r["mass_flow_rate"], r["newton_iterations"],
            r.get("warm_start.converged")) for r in rows])
    assert [float(r["top.surcharge"]) for r in rows] == [50.0, 100.0]
    assert all(r["status"] == "converged" and r["ranks"] == "2" for r in rows)
    assert all(float(r["mass_balance_relative_error"]) <= 1e-8 for r in rows)
    serial = runs[0.020][1]
    assert float(rows[0]["mass_flow_rate"]) == pytest.approx(serial["mass_flow_rate"], rel=1e-8)
    assert rows[1]["warm_start.converged"] == "True"
    assert int(rows[1]["newton_iterations"]) < int(rows[0]["newton_iterations"])
    assert float(rows[1]["mass_flow_rate"]) == pytest.approx(serial["mass_flow_rate"], rel=2e-3)


def test_case_files_converge_and_the_hopper_discharges_faster(tmp_path):
    """cases/silo_flat.yaml and cases/hopper.yaml, as they are (no VTK): both converge from
    their defaults, conserve mass, keep their orifice traction free, and the hopper (walls
    converging at 30 deg onto the same 20 mm outlet, same bin and fill) discharges faster
    than the flat silo (18.40 against 15.86 kg/(m s) measured; ~40 s each)."""
    rates = {}
    for name in ("silo_flat", "hopper"):
        data = load_case(ROOT / "cases" / f"{name}.yaml").model_dump(mode="json")
        data["output"] = {"vtk": False, "profiles": []}
        case = Case.model_validate(data)
        summary = run_case(case, tmp_path / name)
        assert summary["status"] == "converged", name
        assert summary["mass_balance_relative_error"] <= 1e-8
        (median,) = summary["free_opening_pressure"].values()
        g = case.geometry
        opening = g.orifice_width if g.kind == "silo" else g.outlet_width
        rho_b = case.material.grain_density * case.material.rheology.phi_max
        assert median <= 0.02 * rho_b * case.gravity_magnitude * 0.5 * opening
        rates[name] = summary["mass_flow_rate"]
    print(rates)
    assert rates["hopper"] > 1.05 * rates["silo_flat"]
