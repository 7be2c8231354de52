"""The 2D solver on the fully developed chute against the exact 1D solution (DESIGN.md §4).

The errors are computed here, from the profile CSVs a run writes and the 1D reference
of ``solver.reference`` (itself checked against the paper's closed form), not taken
from the run's own summary.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from postprocess.profiles import read_solution, sample_line
from solver.case import Case, load_case
from solver.output import read_profile
from solver.reference import exact_chute, threshold_mass_flow_rate
from solver.simulate import run_case

from granflow_cli import ROOT, granflow, save_case

DEFAULT = ROOT / "cases" / "chute_fully_developed.yaml"


def chute_case(width: float, angle: float, flow_factor: float, name: str) -> Case:
    """The default case at another width, wall angle and flow rate (a multiple of the
    threshold flow rate where the Coulomb wall starts to slip)."""
    base = load_case(DEFAULT)
    b = 0.5 * width
    rheology = base.material.rheology.build()
    threshold = threshold_mass_flow_rate(
        rheology, 1e-3, 2500.0, 9.81, b, math.tan(math.radians(angle))
    )
    data = base.model_dump(mode="json")
    data["name"] = name
    data["geometry"]["width"] = width
    data["walls"]["friction_angle_deg"] = angle
    data["flow"]["mass_flow_rate"] = flow_factor * threshold
    data["output"]["pictures"] = False  # fields.png: tests/test_pictures.py
    data["output"]["profiles"] = [
        {"name": "mid", "start": [0.0, 0.01], "end": [b, 0.01], "points": 401},
        {"name": "low", "start": [0.0, 0.004], "end": [b, 0.004], "points": 401},
    ]
    return Case.model_validate(data)


def reference_of(case: Case):
    return exact_chute(
        case.material.rheology.build(),
        grain_diameter=1e-3,
        grain_density=2500.0,
        gravity=9.81,
        half_width=0.5 * case.geometry.width,
        tan_delta=case.walls.tan_delta,
        mass_flow_rate=case.flow.mass_flow_rate,
    )


def l2(f: np.ndarray, x: np.ndarray) -> float:
    return float(np.sqrt(np.trapezoid(f * f, x)))


SCENARIOS = {  # name: (width, wall angle, flow rate / threshold)
    "W50d_25deg_slip": (0.05, 25.0, 2.0),
    "W30d_28deg_slip": (0.03, 28.0, 1.5),
    "W30d_25deg_slip": (0.03, 25.0, 2.5),
    "W50d_25deg_stuck": (0.05, 25.0, 0.5),
    "W30d_28deg_stuck": (0.03, 28.0, 0.6),
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, tuple[Case, dict, Path]]:
    results = {}
    for name, (width, angle, factor) in SCENARIOS.items():
        case = chute_case(width, angle, factor, name)
        out = tmp_path_factory.mktemp(name)
        results[name] = (case, run_case(case, out), out)
    return results


@pytest.mark.parametrize("name", SCENARIOS)
def test_fully_developed_matches_1d(runs, name):
    case, summary, out = runs[name]
    ref = reference_of(case)
    stuck = ref.branch == "stuck"
    assert ref.branch == ("stuck" if "stuck" in name else "slip")
    profile = read_profile(out / "profile_mid.csv")
    x, speed = profile["x"], -profile["u_y"]
    exact = ref.velocity(x)
    assert l2(speed - exact, x) / l2(exact, x) <= (1e-3 if stuck else 1e-4)
    # pressure pointwise, the section mean and the ends' normal stress to 1e-4 (pointwise
    # measured <= 4.5e-6 with the default pressure stabilisation gamma_p = 10; without it
    # the P1 pressure oscillates next to the yield line: 1.5e-5 ... 2.7e-3 measured)
    section_mean = np.trapezoid(profile["pressure"], x) / (x[-1] - x[0])
    assert section_mean == pytest.approx(ref.pressure, rel=1e-4)
    assert summary["end_normal_stress"] == pytest.approx(ref.pressure, rel=1e-4)
    assert np.max(np.abs(profile["pressure"] - ref.pressure)) <= 1e-4 * ref.pressure
    assert np.max(np.abs(profile["u_x"])) <= 1e-6 * exact.max()
    if stuck:
        assert speed[-1] <= 1e-3 * exact.max()
    else:
        assert speed[-1] == pytest.approx(ref.slip_velocity, rel=1e-3)


@pytest.mark.parametrize("name", ["W50d_25deg_slip", "W30d_28deg_stuck"])
def test_invariant_along_chute(runs, name):
    _, _, out = runs[name]
    mid, low = read_profile(out / "profile_mid.csv"), read_profile(out / "profile_low.csv")
    scale = np.max(np.abs(mid["u_y"]))
    np.testing.assert_allclose(low["u_y"], mid["u_y"], atol=1e-5 * scale)
    np.testing.assert_allclose(low["pressure"], mid["pressure"], rtol=1e-4)


@pytest.mark.parametrize("name", SCENARIOS)
def test_mass_balance_and_no_penetration(runs, name):
    case, summary, _ = runs[name]
    assert summary["mass_flow_rate"] == pytest.approx(case.flow.mass_flow_rate, rel=1e-8)
    assert summary["mass_flow_in"] == pytest.approx(summary["mass_flow_rate"], rel=1e-8)
    velocity_scale = reference_of(case).velocity(0.0)
    assert summary["wall_normal_velocity_rms"] <= 1e-6 * velocity_scale


def test_vtk_carries_every_field_with_solver_values(runs):
    """solution.pvd read back by pyvista equals what the solver sampled into the CSV."""
    case, _, out = runs["W50d_25deg_slip"]
    assert not (out / "fields.png").exists()  # output.pictures: false
    b = 0.5 * case.geometry.width
    from_vtk = sample_line(out, (0.0, 0.01), (b, 0.01), 401)
    from_solver = read_profile(out / "profile_mid.csv")
    speed = np.max(np.hypot(from_solver["u_x"], from_solver["u_y"]))
    # derived fields (I, phi, eta, ...) jump across the mesh line on the yield line: a
    # point on it (or within VTK's probe tolerance of it) takes either side's value, so
    # compare everywhere else
    yield_line = b - reference_of(case).band_width
    off_line = np.abs(from_solver["x"] - yield_line) > 1e-2 * case.mesh.wall_cell_size
    from_vtk = {k: v[off_line] for k, v in from_vtk.items()}
    from_solver = {k: v[off_line] for k, v in from_solver.items()}
    for name in (
        "u_x",
        "u_y",
        "pressure",
        "solid_fraction",
        "inertial_number",
        "shear_rate",
        "viscosity",
        "friction",
    ):
        scale = speed if name.startswith("u_") else np.max(np.abs(from_solver[name]))
        # (VTK's probe interpolates the P2 cells itself: equal to ~1e-6 on mesh lines)
        np.testing.assert_allclose(
            from_vtk[name], from_solver[name], atol=1e-5 * scale, err_msg=name
        )
        assert np.median(np.abs(from_vtk[name] - from_solver[name])) <= 1e-9 * scale


@pytest.mark.skipif(shutil.which("pvpython") is None, reason="ParaView's pvpython not installed")
def test_paraview_opens_solution(runs):
    """ParaView's own reader finds every point array with the solver's value ranges."""
    case, _, out = runs["W50d_25deg_slip"]
    script = (
        "from paraview.simple import OpenDataFile\n"
        "import json, sys\n"
        f"r = OpenDataFile({str(out / 'solution.pvd')!r})\n"
        "r.UpdatePipeline()\n"
        "info = r.GetDataInformation().DataInformation\n"
        "pd = r.PointData\n"
        "print(json.dumps({k: list(pd[k].GetRange(-1 if pd[k].GetNumberOfComponents() > 1 "
        "else 0)) for k in pd.keys()}))\n"
    )
    result = subprocess.run(
        ["pvpython", "--force-offscreen-rendering", "-c", script],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    ranges = json.loads(result.stdout.strip().splitlines()[-1])
    grid = read_solution(out)  # pyvista's reading of the same files
    for name in (
        "velocity",
        "pressure",
        "solid_fraction",
        "inertial_number",
        "shear_rate",
        "viscosity",
        "friction",
    ):
        assert name in ranges, ranges.keys()
        values = np.asarray(grid.point_data[name])
        values = np.linalg.norm(values, axis=1) if values.ndim > 1 else values
        np.testing.assert_allclose(
            ranges[name],
            [values.min(), values.max()],
            rtol=1e-6,
            atol=1e-12 * np.abs(values).max(),
            err_msg=name,
        )
    assert ranges["pressure"][0] == pytest.approx(reference_of(case).pressure, rel=5e-3)


def test_two_ranks_equal_one(runs, tmp_path):
    """`mpirun -n 2 granflow run` gives the serial results to 1e-8 relative."""
    case, summary, out = runs["W50d_25deg_slip"]
    case_file = save_case(case, tmp_path / "case.yaml")
    result = granflow("run", str(case_file), "--out", str(tmp_path / "par"), ranks=2, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    parallel = json.loads((tmp_path / "par" / "summary.json").read_text())
    assert parallel["ranks"] == 2 and parallel["dofs"] == summary["dofs"]
    assert parallel["mass_flow_rate"] == pytest.approx(summary["mass_flow_rate"], rel=1e-8)
    serial_profile = read_profile(out / "profile_mid.csv")
    parallel_profile = read_profile(tmp_path / "par" / "profile_mid.csv")
    for name in ("u_x", "u_y", "pressure"):
        scale = np.max(np.abs(serial_profile["u_y" if name == "u_x" else name]))
        np.testing.assert_allclose(
            parallel_profile[name], serial_profile[name], atol=1e-8 * scale, err_msg=name
        )
    # phi = F^-1(I(grad u, p)) is discontinuous across cells; at P2 nodes on the yield
    # line its output value depends on which cell a rank evaluates it in (measured 8e-6)
    np.testing.assert_allclose(
        parallel_profile["solid_fraction"], serial_profile["solid_fraction"], rtol=1e-4
    )
    assert sorted(p.name for p in (tmp_path / "par").glob("solution*")) == [
        "solution.pvd",
        "solution000000.pvtu",
        "solution_p0_000000.vtu",
        "solution_p1_000000.vtu",
    ]
