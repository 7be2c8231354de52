"""Flat-bottomed silo discharging through a free slot (cases/silo_flat.yaml): convergence
in one attempt over widths and wall types, mass balance, the free outlet, the error
estimate and the discharge rate against Beverloo's law (DESIGN.md §3).

Three orifice widths D = 10, 20, 40 d on the case's mesh (5 mm bulk cells, 1.25 mm along
walls and floor, finer at the orifice's edges; 7.4-11.5k unknowns), Coulomb and no-slip walls, the
silo of the case with the fill height halved to H = 0.1 m (the discharge does not depend on
it, docs/silo). The k d correction of Beverloo's law is of the size of the orifice cells
here: it carries discretisation error (the orifice edges are singular points) as much as
physics, and the tolerances below are loose accordingly.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from solver.case import Case, load_case
from solver.output import read_profile
from solver.scenes import build_scene, outlet_edge_floors, outlet_pressure_floor
from solver.simulate import run_case
from studies.silo_fits import beverloo_fit, pure_power_law_exponent, shifted_power_law_fit

from granflow_cli import ROOT, granflow, save_case

CASE = ROOT / "cases" / "silo_flat.yaml"
WIDTHS = (0.010, 0.020, 0.040)
WALLS = {"coulomb": {"friction_angle_deg": 25.0}, "no_slip": {"no_slip": True}}


def silo_case(orifice_width: float, walls: str = "coulomb", **sections) -> Case:
    """The test silo at ``orifice_width`` with ``walls`` (a key of WALLS) on walls and floor,
    no error estimate unless asked; ``sections`` update case sections."""
    data = load_case(CASE).model_dump(mode="json")
    data["name"] = f"silo_D{orifice_width * 1e3:.0f}mm_{walls}"
    data["geometry"].update(orifice_width=orifice_width, height=0.1)
    data["walls"] = data["floor"] = dict(WALLS[walls])
    data["solver"]["error_estimate"] = False
    data["output"] = {"vtk": False, "pictures": False, "profiles": [
        {"name": "orifice", "start": [0.0, 0.0], "end": [0.5 * orifice_width, 0.0],
         "points": 51}]}
    for key, values in sections.items():
        data[key].update(values)
    return Case.model_validate(data)


@pytest.fixture(scope="module")
def matrix(tmp_path_factory) -> dict[tuple[float, str], tuple[Case, dict, Path]]:
    """Every width with Coulomb and with no-slip walls and floor."""
    results = {}
    for walls in WALLS:
        for width in WIDTHS:
            case = silo_case(width, walls)
            out = tmp_path_factory.mktemp(case.name)
            results[width, walls] = (case, run_case(case, out), out)
    return results


@pytest.fixture(scope="module")
def runs(matrix) -> dict[float, tuple[Case, dict, Path]]:
    """The Coulomb series."""
    return {width: run for (width, walls), run in matrix.items() if walls == "coulomb"}


def test_every_width_and_wall_converges_in_one_attempt(matrix):
    """3 widths x 2 wall types: each converges from the case's own guess, in one attempt,
    at an eps where the rate's remaining change is below solver.accuracy."""
    for case, summary, _ in matrix.values():
        assert summary["status"] == "converged", case.name
        assert summary["attempts"] == 1, case.name
        regularization = summary["regularization"]
        assert regularization["remaining_error_estimate"] <= \
            case.solver.accuracy * summary["mass_flow_rate"]
        assert summary["newton"]["final_eps_hat"] <= 1e-2 / 3    # at least one eps step


def test_mass_balance(matrix):
    """What enters through the top leaves through the orifice (whole width, to 1e-8)."""
    for _, summary, _ in matrix.values():
        assert summary["mass_flow_rate"] > 0
        assert summary["mass_flow_in"] == pytest.approx(summary["mass_flow_rate"], rel=1e-8)
        assert summary["mass_balance_relative_error"] <= 1e-8


def test_the_walls_hardly_matter_far_from_the_orifice(matrix):
    """W = 100 d >> D: the discharge does not feel whether the side walls and the floor hold
    the grains (no-slip) or let them slide (Coulomb, 25 deg), as Beverloo's law has it
    (within 0.3 % measured at D = 20 d)."""
    for width in WIDTHS:
        noslip = matrix[width, "no_slip"][1]["mass_flow_rate"]
        coulomb = matrix[width, "coulomb"][1]["mass_flow_rate"]
        print(f"D = {width * 1e3:g} mm: no-slip {noslip:.5g}, Coulomb {coulomb:.5g} kg/(m s)")
        assert noslip == pytest.approx(coulomb, rel=0.03)


def test_beverloo(runs):
    """W = C rho_b sqrt(g) (D - k d)^1.5 fits (C = 1.365, k = 1.22 measured), and the free
    exponent n of W = A (D - k d)^n (A, k, n fitted) is within 0.2 of 1.5 (1.545 measured;
    the pure log-log slope, 1.61, is printed only: the k d shift steepens it). The widths
    span a factor 4: over a factor 2 (D = 10, 15, 20 d) the three-parameter fit is
    ill-conditioned (n = 1.73 from those rates on this mesh; 1.60 from the robustness
    matrix's D = 5 ... 40 d on it, docs/silo/matrix_combo/)."""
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


def test_free_outlet_carries_no_pressure(matrix):
    """The orifice is a free outlet: p = 0 on it (imposed), its median nodal pressure in
    summary.json is exactly 0, sampled along it 0 to round-off, and the grains leave
    downwards everywhere on it (but at the edge, where a no-slip floor holds them)."""
    for case, summary, out in matrix.values():
        assert summary["free_opening_pressure"] == {"orifice": 0.0}
        profile = read_profile(out / "profile_orifice.csv")
        rho_b = case.material.grain_density * case.material.rheology.phi_max
        scale = rho_b * case.gravity_magnitude * case.geometry.height
        assert np.max(np.abs(profile["pressure"])) <= 1e-12 * scale
        assert np.all(profile["u_y"][:-1] < 0)


def test_edge_floor_only_where_the_orifice_meets_the_floor():
    """The edge floor's layer (``solver.regularization.edge_floor``) sits where a silo's
    orifice meets the floor, (D/2, 0) on the half domain; a hopper, whose outlet meets its
    converging walls, gets none (docs/decisions/orifice.md, "The edge floor at the floor
    only")."""
    silo = silo_case(0.020)
    scene = build_scene(silo, MPI.COMM_WORLD)
    (layer,) = outlet_edge_floors(silo, scene, outlet_pressure_floor(silo, scene))
    assert layer.boundary == "orifice" and layer.corners_with == ("floor",)
    assert np.allclose(scene.domain.corners("orifice", ("floor",)), [[0.010, 0.0]],
                       rtol=0, atol=1e-12)
    hopper = load_case(ROOT / "cases" / "hopper.yaml")
    scene = build_scene(hopper, MPI.COMM_WORLD)
    assert outlet_edge_floors(hopper, scene, outlet_pressure_floor(hopper, scene)) == ()


def test_the_hoppers_rate_does_not_depend_on_the_opening_path(tmp_path):
    """cases/hopper.yaml as shipped (its accuracy stop ends both at eps_hat 1e-3) opened two
    ways, by the step control alone (the default) and by halving steps
    (``opening_last_step_floors: 4``), ends at the same discharge rate. With the inertial
    number capped at 1.5 (sessions 1-17) it did not (18.688 and 18.829 kg/(m s), the fields
    differing within 1 mm of the outlet's edge); docs/decisions/inertial-number-cap.md.
    Session 17 ran both at a final eps_hat of 1e-3 with no accuracy stop; with the cap at 3
    that schedule (eps_u walked two decades per decade of eps) fails at eps_hat 1.6e-3 by
    both paths, a regression named there, so the test runs the case's own schedule."""
    rates = []
    for floors in (None, 4.0):
        data = load_case(ROOT / "cases" / "hopper.yaml").model_dump(mode="json")
        data["solver"].update(error_estimate=False)
        if floors is not None:
            data["solver"]["load_continuation"]["opening_last_step_floors"] = floors
        data["output"] = {"vtk": False, "pictures": False, "profiles": []}
        summary = run_case(Case.model_validate(data), tmp_path / f"floors_{floors}")
        assert summary["status"] == "converged" and summary["attempts"] == 1
        rates.append(summary["mass_flow_rate"])
    assert rates[1] == pytest.approx(rates[0], rel=1e-6)


def test_free_top_without_surcharge(tmp_path):
    """A free top (surcharge 0) over a wide orifice (D = 40 d, Coulomb walls) with
    ``top.pressure_imposed``: p = 0 imposed like the orifice's, so it cannot turn negative
    near the walls, where Newton stagnated during the opening with the weak top fed at
    the state's own density (docs/decisions/orifice.md, "The free top"); one attempt,
    mass in = out, p = 0 along the top. p is exactly 0 at every top node (measured in the
    VTK); a profile point on a top vertex can be evaluated in a cell below it that touches
    the top only there, which gave 4.5e-4 Pa (3e-7 rho_b g H) at x = 19 mm: hence the
    bound 1e-6 rho_b g H."""
    top_line = {"name": "top", "start": [0.0, 0.1], "end": [0.05, 0.1], "points": 51}
    case = silo_case(0.040, "coulomb", top={"surcharge": 0.0, "pressure_imposed": True},
                     output={"profiles": [top_line]})
    summary = run_case(case, tmp_path)
    assert summary["status"] == "converged" and summary["attempts"] == 1
    assert summary["mass_balance_relative_error"] <= 1e-8
    rho_b = case.material.grain_density * case.material.rheology.phi_max
    top = read_profile(tmp_path / "profile_top.csv")
    assert np.max(np.abs(top["pressure"])) <= 1e-6 * rho_b * case.gravity_magnitude * 0.1


def test_free_top_fed_at_rest(tmp_path):
    """The default free top (weak traction, ``top.inflow_density: at_rest``) over a wide
    orifice (D = 40 d, Coulomb walls, no surcharge): one attempt, and the inflow is the
    volume flux through the top times rho_p phi_max, the volume flux integrated here from
    the velocity profile along the top (trapezoid rule on 201 points), not from the forms
    (docs/decisions/orifice.md, "The free top's inflow density"). With the state's own
    density at the top (`interior`) this silo's opening stalls (at the orifice stress
    198 Pa, measured)."""
    top_line = {"name": "top", "start": [0.0, 0.1], "end": [0.05, 0.1], "points": 201}
    case = silo_case(0.040, "coulomb", top={"surcharge": 0.0},
                     output={"profiles": [top_line]})
    summary = run_case(case, tmp_path)
    assert summary["status"] == "converged" and summary["attempts"] == 1
    assert summary["mass_balance_relative_error"] <= 1e-8
    top = read_profile(tmp_path / "profile_top.csv")
    volume_flux = -2 * np.trapezoid(top["u_y"], top["x"])       # both halves
    rho_b = case.material.grain_density * case.material.rheology.phi_max
    assert summary["mass_flow_in"] == pytest.approx(rho_b * volume_flux, rel=2e-3)


def test_free_top_floor_at_a_no_slip_wall(tmp_path):
    """An unloaded free top meeting no-slip walls: the layer at the wall goes into tension,
    and the floor raised next to the top (``solver.regularization.top_floor``) keeps its
    viscosity from collapsing. D = 40 d converges in one attempt (with ``top_floor: 0`` this
    silo's opening stalls at the orifice stress 249 Pa, measured), mass in = out; and at
    D = 20 d, which converges either way, the raised floor moves the rate by less than
    1e-3 (2.0e-4 measured: it acts at the top, not at the orifice)."""
    wide = silo_case(0.040, "no_slip", top={"surcharge": 0.0})
    summary = run_case(wide, tmp_path / "wide")
    assert summary["status"] == "converged" and summary["attempts"] == 1
    assert summary["mass_balance_relative_error"] <= 1e-8
    rates = {}
    for top_floor in (1.0, 0.0):
        regularization = wide.solver.regularization.model_dump(mode="json")
        regularization["top_floor"] = top_floor
        case = silo_case(0.020, "no_slip", top={"surcharge": 0.0},
                         solver={"regularization": regularization})
        rates[top_floor] = run_case(case, tmp_path / f"top_floor_{top_floor}")["mass_flow_rate"]
    assert rates[1.0] == pytest.approx(rates[0.0], rel=1e-3)


def test_outlet_floor_converges_and_its_bias_is_within_the_mesh_error(runs, tmp_path):
    """The floor at the outlet (solver.regularization.outlet_floor, kappa rho_b g h) is a
    discretisation choice that vanishes with h. Halving it from kappa = 0.25 to 0.125 moves
    the rate by at most 0.3 % (-0.12 % measured); the default kappa = 1, kept for the
    opening's robustness, sits above that limit by less than the mesh part of the error
    estimate (D = 20 d: 16.378, 16.243, 16.223 at kappa = 1, 0.25, 0.125; mesh part 2.49
    at 0.125, measured; docs/decisions/orifice.md)."""
    rates, estimates = {}, {}
    for kappa in (0.25, 0.125):
        regularization = runs[0.020][0].solver.regularization.model_dump(mode="json")
        regularization["outlet_floor"] = kappa
        case = silo_case(0.020, solver={"regularization": regularization,
                                        "error_estimate": kappa == 0.125})
        result = run_case(case, tmp_path / f"kappa_{kappa}")
        rates[kappa], estimates[kappa] = result["mass_flow_rate"], result.get("error_estimate")
    default = runs[0.020][1]["mass_flow_rate"]
    print(f"rate {default:.6g} (kappa 1), {rates[0.25]:.6g} (0.25), {rates[0.125]:.6g} "
          f"(0.125); mesh part of the estimate {estimates[0.125]['mesh']:.3g}")
    assert abs(rates[0.125] - rates[0.25]) <= 3e-3 * rates[0.125]
    assert abs(default - rates[0.125]) <= estimates[0.125]["mesh"]


@pytest.fixture(scope="module")
def estimated(tmp_path_factory) -> dict:
    """D = 20 d, Coulomb walls, with its error estimate."""
    case = silo_case(0.020, solver={"error_estimate": True})
    return run_case(case, tmp_path_factory.mktemp("estimated"))


def test_shear_rate_cell_term_bias_is_within_the_mesh_error(estimated, tmp_path):
    """The shear rate's cell term (solver.regularization.shear_rate_resolution: kappa_h,
    0.125 by default) is a discretisation choice that vanishes with h: the rate with it
    differs from the rate without it (kappa_h = 0) by less than a tenth of the mesh part
    of the error estimate (D = 20 d: 16.378 with, 16.433 without, mesh part 2.43,
    measured; docs/decisions/shear-rate-resolution.md)."""
    regularization = silo_case(0.020).solver.regularization.model_dump(mode="json")
    regularization["shear_rate_resolution"] = 0.0
    without = run_case(silo_case(0.020, solver={"regularization": regularization}), tmp_path)
    assert without["status"] == "converged" and without["attempts"] == 1
    print(f"rate {estimated['mass_flow_rate']:.6g} with the term, "
          f"{without['mass_flow_rate']:.6g} without it; mesh part of the estimate "
          f"{estimated['error_estimate']['mesh']:.3g}")
    assert abs(estimated["mass_flow_rate"] - without["mass_flow_rate"]) \
        <= 0.1 * estimated["error_estimate"]["mesh"]


def test_error_estimate_brackets_a_finer_run(estimated, tmp_path):
    """mass_flow_rate_error_estimate (the mesh pair h, 2h and the regularisation) covers
    the change to a run on a mesh sqrt(2) finer (D = 20 d)."""
    summary = estimated
    finer = silo_case(0.020, mesh={"cell_size": 5.0e-3 / 2**0.5,
                                   "wall_cell_size": 1.25e-3 / 2**0.5})
    fine_rate = run_case(finer, tmp_path / "finer")["mass_flow_rate"]
    estimate = summary["mass_flow_rate_error_estimate"]
    print(f"rate {summary['mass_flow_rate']:.6g} +- {estimate:.3g}; finer mesh {fine_rate:.6g}; "
          f"{summary['error_estimate']}")
    assert 0 < estimate < 0.5 * summary["mass_flow_rate"]
    assert abs(summary["mass_flow_rate"] - fine_rate) <= estimate


def test_sweep_on_two_ranks(runs, tmp_path):
    """`mpirun -n 2 granflow sweep --set top.surcharge=50,100` on the D = 20 d silo: one CSV
    row per run; the first (from the case's own guess) gives the serial run's rate, the
    second starts from the first's solution (19 Newton iterations against 72 cold,
    measured); the discharge does not feel the doubled surcharge (Beverloo: the rate does
    not depend on the load above the orifice; 16.3785 -> 16.3759 kg/(m s) measured).
    ~55 s at load average 4 (two runs on two ranks)."""
    case = runs[0.020][0]
    case_file = save_case(case, tmp_path / "silo.yaml")
    result = granflow("sweep", str(case_file), "--set", "top.surcharge=50,100",
                      "--out", str(tmp_path / "sweep"), ranks=2, timeout=900)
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
    than the flat silo (18.69 against 16.25 kg/(m s) measured; ~40 s each)."""
    rates = {}
    for name in ("silo_flat", "hopper"):
        data = load_case(ROOT / "cases" / f"{name}.yaml").model_dump(mode="json")
        data["output"] = {"vtk": False, "profiles": []}
        data["solver"]["error_estimate"] = False        # a second solve (tested above)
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
