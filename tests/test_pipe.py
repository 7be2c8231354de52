"""The 2D solver in (r, z) on the fully developed vertical pipe against the pipe's exact
1D solution (DESIGN.md §3 axisymmetric, §4; cases/pipe_fully_developed.yaml).

The errors are computed here, from the profile CSVs a run writes and the 1D reference
of ``solver.pipe_reference`` (checked against its own closed forms in
tests/test_pipe_reference.py), in the L2 norm of the cross-section (weighted by r). The
study over W = 20 ... 100 d and delta = 22 ... 28 deg is studies/pipe_2d.py
(docs/axisymmetric/pipe_2d.csv).
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from meshes import silo as silo_mesh
from postprocess.flux import profile_flux
from solver.case import Case, CaseError, load_case, validate_case
from solver.conditions import Axis
from solver.coordinates import circle_factor
from solver.output import read_profile
from solver.pipe_reference import exact_pipe, pipe_threshold_mass_flow_rate
from solver.scenes import build_scene
from solver.simulate import run_case

from granflow_cli import ROOT, granflow, save_case

CASE = ROOT / "cases" / "pipe_fully_developed.yaml"
SCENARIOS = {  # name: (width, wall angle, flow rate / threshold)
    "W50d_25deg_slip": (0.05, 25.0, 2.0),
    "W50d_25deg_stuck": (0.05, 25.0, 0.5),
}


def pipe_case(width: float, angle: float, flow_factor: float, name: str) -> Case:
    """The pipe case at another diameter, wall angle and flow rate (a multiple of the
    threshold flow rate, kg/s, at which the Coulomb wall starts to slip)."""
    data = load_case(CASE).model_dump(mode="json")
    threshold = pipe_threshold_mass_flow_rate(load_case(CASE).material.rheology.build(), 1e-3,
                                              2500.0, 9.81, 0.5 * width,
                                              math.tan(math.radians(angle)))
    data.update(name=name)
    data["geometry"]["width"] = width
    data["walls"]["friction_angle_deg"] = angle
    data["flow"]["mass_flow_rate"] = flow_factor * threshold
    data["output"] = {"vtk": False, "profiles": [
        {"name": "mid", "start": [0.0, 0.01], "end": [0.5 * width, 0.01], "points": 401}]}
    return Case.model_validate(data)


def reference_of(case: Case):
    return exact_pipe(case.material.rheology.build(), grain_diameter=1e-3, grain_density=2500.0,
                      gravity=9.81, radius=0.5 * case.geometry.width,
                      tan_delta=case.walls.tan_delta, mass_flow_rate=case.flow.mass_flow_rate)


def cross_section_l2(f: np.ndarray, r: np.ndarray) -> float:
    """sqrt(int f^2 r dr): the L2 norm over the pipe's cross-section (up to 2 pi)."""
    return float(np.sqrt(np.trapezoid(f * f * r, r)))


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, tuple[Case, dict, Path]]:
    results = {}
    for name, (width, angle, factor) in SCENARIOS.items():
        case = pipe_case(width, angle, factor, name)
        out = tmp_path_factory.mktemp(name)
        results[name] = (case, run_case(case, out), out)
    return results


@pytest.mark.parametrize("name", SCENARIOS)
def test_pipe_matches_1d(runs, name):
    """Velocity L2 over the section <= 1e-4 (slip) / 1e-3 (stuck) of the exact pipe,
    pressure and the ends' normal stress to 1e-4, no radial velocity; from the 1D guess
    at the final eps in one attempt and a few Newton iterations."""
    case, summary, out = runs[name]
    ref = reference_of(case)
    stuck = ref.branch == "stuck"
    assert ref.branch == ("stuck" if "stuck" in name else "slip")
    profile = read_profile(out / "profile_mid.csv")
    r, speed = profile["x"], -profile["u_y"]
    exact = ref.velocity(r)
    error = cross_section_l2(speed - exact, r) / cross_section_l2(exact, r)
    print(f"{name}: velocity L2 error {error:.3e} ({summary['newton_iterations']} iterations)")
    assert error <= (1e-3 if stuck else 1e-4)
    assert np.max(np.abs(profile["pressure"] - ref.pressure)) <= 1e-4 * ref.pressure
    assert summary["end_normal_stress"] == pytest.approx(ref.pressure, rel=1e-4)
    assert np.max(np.abs(profile["u_x"])) <= 1e-6 * exact.max()
    if stuck:
        assert speed[-1] <= 1e-3 * exact.max()
    else:
        assert speed[-1] == pytest.approx(ref.slip_velocity, rel=1e-3)
    assert summary["attempts"] == 1 and summary["newton_iterations"] <= 8


@pytest.mark.parametrize("name", SCENARIOS)
def test_mass_flow_rate_is_the_whole_circle(runs, name):
    """summary mass_flow_rate is the imposed Mdot in kg/s (2 pi int rho u.n r), in = out;
    postprocess.flux integrates the same over the mid section's profile (401 points)."""
    case, summary, out = runs[name]
    assert summary["mass_flow_rate_unit"] == "kg/s"
    section = profile_flux(read_profile(out / "profile_mid.csv"), 2500.0, axisymmetric=True)
    assert section == pytest.approx(case.flow.mass_flow_rate, rel=1e-4)
    assert summary["mass_flow_rate"] == pytest.approx(case.flow.mass_flow_rate, rel=1e-8)
    assert summary["mass_flow_in"] == pytest.approx(summary["mass_flow_rate"], rel=1e-8)
    assert summary["wall_normal_velocity_rms"] <= 1e-6 * reference_of(case).velocity(0.0)


def test_reference_command_on_the_pipe(tmp_path):
    """`granflow reference` on the pipe case writes the exact pipe's summary and profile."""
    result = granflow("reference", str(CASE), "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    case = load_case(CASE)
    ref = reference_of(case)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["solver"] == "reference-1d" and summary["mass_flow_rate_unit"] == "kg/s"
    assert summary["branch"] == "slip" and summary["pressure"] == pytest.approx(ref.pressure)
    profile = read_profile(tmp_path / "profile_mid.csv")
    np.testing.assert_allclose(-profile["u_y"], ref.velocity(profile["x"]), rtol=1e-12)


def test_two_ranks_equal_one(runs, tmp_path):
    """`mpirun -n 2 granflow run` on the pipe gives the serial results to 1e-8 relative."""
    case, summary, out = runs["W50d_25deg_slip"]
    case_file = save_case(case, tmp_path / "case.yaml")
    result = granflow("run", str(case_file), "--out", str(tmp_path / "par"), ranks=2, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    parallel = json.loads((tmp_path / "par" / "summary.json").read_text())
    assert parallel["ranks"] == 2 and parallel["dofs"] == summary["dofs"]
    assert parallel["mass_flow_rate"] == pytest.approx(summary["mass_flow_rate"], rel=1e-8)
    serial, par = read_profile(out / "profile_mid.csv"), read_profile(tmp_path / "par" /
                                                                        "profile_mid.csv")
    for name in ("u_x", "u_y", "pressure"):
        scale = np.max(np.abs(serial["u_y" if name == "u_x" else name]))
        np.testing.assert_allclose(par[name], serial[name], atol=1e-8 * scale, err_msg=name)


@pytest.mark.parametrize("path", [ROOT / "cases" / "chute_fully_developed.yaml", CASE],
                         ids=["planar_chute", "pipe"])
def test_primal_dual_linearization(path, tmp_path):
    """solver.newton.linearization: primal_dual (solver/dual.py; its stress direction 3x3
    in (r, z)) converges to the primal solution, planar and axisymmetric alike."""
    data = load_case(path).model_dump(mode="json")
    data["output"] = {"vtk": False, "profiles": data["output"]["profiles"]}
    primal = run_case(Case.model_validate(data), tmp_path / "primal")
    data["solver"]["newton"]["linearization"] = "primal_dual"
    dual = run_case(Case.model_validate(data), tmp_path / "dual")
    assert dual["attempts"] == 1 and dual["newton_iterations"] <= primal["newton_iterations"]
    a, b = (read_profile(tmp_path / run / "profile_mid.csv") for run in ("primal", "dual"))
    np.testing.assert_allclose(b["u_y"], a["u_y"], atol=1e-7 * np.max(np.abs(a["u_y"])))


def test_axisymmetric_msh_scene(tmp_path):
    """A .msh of the (r, z) half plane (here the silo builder's, its x = 0 group mapped to
    `axis`) gets u_r = 0 on the axis and the whole circle's flux factor 2 pi d; a mesh
    reaching x < 0 is rejected naming the file and key."""
    from mpi4py import MPI

    msh = tmp_path / "silo.msh"
    silo_mesh(MPI.COMM_WORLD, 0.1, 0.1, 0.02, 1e-2, 2.5e-3, True, msh_path=msh)
    data = {"name": "round", "walls": {"friction_angle_deg": 25.0},
            "geometry": {"kind": "msh", "file": str(msh), "axisymmetric": True,
                         "boundaries": {"wall": ["wall"], "floor": ["floor"], "top": ["top"],
                                        "orifice": ["orifice"], "axis": ["symmetry"]}}}
    scene = build_scene(validate_case(data, "round.yaml"), MPI.COMM_WORLD)
    assert isinstance(scene.boundary_conditions["axis"], Axis) and scene.axisymmetric
    assert scene.width_factor == pytest.approx(circle_factor(1e-3))
    full = tmp_path / "full.msh"
    silo_mesh(MPI.COMM_WORLD, 0.1, 0.1, 0.02, 1e-2, 2.5e-3, False, msh_path=full)
    data["geometry"].update(file=str(full), boundaries={"wall": ["wall"]})
    with pytest.raises(CaseError, match="round.yaml: geometry.file: an axisymmetric mesh"):
        validate_case(data, "round.yaml")


@pytest.mark.skipif(shutil.which("pvpython") is None, reason="ParaView's pvpython not installed")
def test_paraview_revolves_the_half_plane(tmp_path):
    """The README's ParaView recipe (studies/paraview_revolve.py: Extract Surface, Transform
    Rotate (90, 0, 0), Rotational Extrusion) turns the pipe's (r, z) solution.pvd into the
    pipe itself: a cylinder of diameter W and length L about ParaView's z axis."""
    case = load_case(CASE)
    run_case(case, tmp_path / "run")
    script = ROOT / "studies" / "paraview_revolve.py"
    result = subprocess.run(["pvpython", "--force-offscreen-rendering", str(script),
                             str(tmp_path / "run" / "solution.pvd")],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    line = next(t for t in result.stdout.splitlines() if t.startswith("bounds"))
    bounds = json.loads(line.removeprefix("bounds "))
    R, L = 0.5 * case.geometry.width, case.geometry.length
    np.testing.assert_allclose(bounds, [-R, R, -R, R, 0.0, L], atol=1e-7)
