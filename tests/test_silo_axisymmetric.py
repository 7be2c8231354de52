"""Round flat-bottomed silo (cases/silo_axisymmetric.yaml) in (r, z): convergence, mass
balance in kg/s for the whole circle, and the discharge's exponent against Beverloo's 3D
law W = C rho_b sqrt(g) (D - k d)^(5/2) (DESIGN.md §3).

Three round orifices D = 10, 15, 20 d on a coarse mesh (1 cm bulk cells, 1.25 mm along
wall and floor, finer at the orifice's edges), fill height H = 0.1 m. The free
exponent n of W = A (D - k d)^n (A, k, n fitted, exact through 3 points) is the test: a
planar slot gives 1.5 here (tests/test_silo.py), a round orifice must give 2.5. Measured
(the schema's regularisation, the case's outlet floor at the default kappa = 1): W =
0.02743, 0.07998, 0.17167 kg/s, n = 2.69 (k = -0.25); with n = 5/2, C = 0.707, k = 0.74.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from mpi4py import MPI

from solver.case import Case, load_case
from solver.scenes import build_scene, outlet_edge_floors, outlet_pressure_floor
from solver.simulate import run_case
from studies.silo_fits import beverloo_fit, shifted_power_law_fit

from granflow_cli import ROOT, granflow, save_case

CASE = ROOT / "cases" / "silo_axisymmetric.yaml"
DIAMETERS = (0.010, 0.015, 0.020)


def round_silo(orifice_diameter: float) -> Case:
    data = load_case(CASE).model_dump(mode="json")
    data["name"] = f"round_silo_D{orifice_diameter * 1e3:.0f}mm"
    data["geometry"].update(orifice_width=orifice_diameter, height=0.1)
    data["mesh"].update(cell_size=1.0e-2, wall_cell_size=1.25e-3)
    data["solver"]["error_estimate"] = False
    # the whole eps walk: the rate is not monotone in eps (D = 10 d: 0.0302, 0.0256, 0.0248,
    # 0.0259, 0.0265 kg/s at eps_hat = 1e-1 ... 1e-3), and at D = 15 d the accuracy stop
    # (solver.accuracy) took the turning point for convergence: 0.0746 kg/s at eps_hat =
    # 1e-2, 5 % below the 0.0785 of the whole walk (measured)
    data["solver"]["accuracy"] = None
    data["output"] = {"vtk": False, "pictures": False, "profiles": []}
    return Case.model_validate(data)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[float, tuple[Case, dict]]:
    results = {}
    for diameter in DIAMETERS:
        case = round_silo(diameter)
        results[diameter] = (case, run_case(case, tmp_path_factory.mktemp(case.name)))
    return results


def test_converges_in_one_attempt(runs):
    for case, summary in runs.values():
        assert summary["status"] == "converged" and summary["attempts"] == 1, case.name
        assert summary["mass_flow_rate_unit"] == "kg/s"


def test_mass_balance(runs):
    """What enters through the top leaves through the orifice (whole circle, to 1e-8)."""
    for _, summary in runs.values():
        assert summary["mass_flow_rate"] > 0
        assert summary["mass_flow_in"] == pytest.approx(summary["mass_flow_rate"], rel=1e-8)
        assert summary["mass_balance_relative_error"] <= 1e-8


def test_beverloo_exponent(runs):
    """The free exponent of W = A (D - k d)^n is within 0.3 of Beverloo's 5/2."""
    case = next(iter(runs.values()))[0]
    rho_b = case.material.grain_density * case.material.rheology.phi_max
    g, d = case.gravity_magnitude, case.material.grain_diameter
    D = np.array(DIAMETERS)
    W = np.array([runs[diameter][1]["mass_flow_rate"] for diameter in DIAMETERS])
    free = shifted_power_law_fit(D, W, d)
    fixed = beverloo_fit(D, W, rho_b, g, d, exponent=2.5)
    print(f"round silo: D = {D} m, W = {W} kg/s: free n = {free.n:.4f} (k = {free.k:.3f}); "
          f"with n = 5/2: C = {fixed.C:.4f}, k = {fixed.k:.3f}, rms {fixed.rms:.2e}")
    assert free.rms <= 1e-6
    assert abs(free.n - 2.5) <= 0.3


def test_shear_rate_cell_term_at_a_creeping_zone_edge(tmp_path):
    """The case's round silo on its own mesh filled to H = 1.5 W, with the shear rate's
    cell term (``solver.regularization.shear_rate_resolution``, 0.125 by default): its eps
    walk passes the edge of the stagnant zone, where the shear rate crosses zero inside
    cells, in one attempt, mass in = out. Without the term this walk failed at eps_hat 1e-3
    with its largest residuals at that edge (measured with the edge floor alone,
    docs/decisions/shear-rate-resolution.md)."""
    data = load_case(CASE).model_dump(mode="json")
    assert data["solver"]["regularization"]["shear_rate_resolution"] > 0
    data["geometry"]["height"] = 1.5 * data["geometry"]["width"]
    data["solver"]["error_estimate"] = False
    data["output"] = {"vtk": False, "pictures": False, "profiles": []}
    summary = run_case(Case.model_validate(data), tmp_path)
    assert summary["status"] == "converged" and summary["attempts"] == 1
    assert summary["mass_balance_relative_error"] <= 1e-8


def test_edge_floor_at_a_wide_orifice(tmp_path):
    """The floor raised at the orifice's edge (``solver.regularization.edge_floor``, 5 by
    default) sits at the edge (r, z) = (D/2, 0), where the orifice meets the floor, not
    where it meets the axis; with it D = 30 d on the coarse mesh converges in one attempt
    over the whole eps walk, mass in = out. With ``edge_floor: 0`` this walk failed at
    eps_hat 0.0866 without the cell term (line
    search failures; measured, docs/decisions/orifice.md, "The orifice's edge floor")."""
    case = round_silo(0.030)
    scene = build_scene(case, MPI.COMM_WORLD)
    (layer,) = outlet_edge_floors(case, scene, outlet_pressure_floor(case, scene))
    assert layer.boundary == "orifice" and "floor" in layer.corners_with
    assert np.allclose(scene.domain.corners(layer.boundary, layer.corners_with), [[0.015, 0.0]],
                       rtol=0, atol=1e-12)
    assert layer.thickness == pytest.approx(case.material.grain_diameter)
    summary = run_case(case, tmp_path)
    assert summary["status"] == "converged" and summary["attempts"] == 1
    assert summary["mass_balance_relative_error"] <= 1e-8


def test_two_ranks_equal_one(runs, tmp_path):
    """`mpirun -n 2 granflow run` on the D = 20 d round silo gives the serial rate to 1e-8:
    the edge floor's corners are gathered on every rank (``DomainMesh.corners``), so each
    rank raises the floor at the same edge."""
    case, serial = runs[0.020]
    case_file = save_case(case, tmp_path / "round.yaml")
    result = granflow("run", str(case_file), "--out", str(tmp_path / "run"), ranks=2, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    parallel = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert parallel["ranks"] == 2 and parallel["status"] == "converged"
    assert parallel["mass_flow_rate"] == pytest.approx(serial["mass_flow_rate"], rel=1e-8)
