"""Stress suite: the fully developed chute across the parameter ranges of issue 4 item 6.

Wall angles from below mu_s to just below the no-solution limit mu_2, flow rates from
deep in the stuck branch to strongly inertial, widths 10 d to 200 d, final eps 1e-4 and
1e-6, very coarse to fine meshes, unstructured meshes, phi_max - phi_min from 1e-3 to
0.3, half and full domains. Coarse meshes and short chutes keep the whole suite to about
two minutes.

Every case in ``STRESS`` either converges, and then passes the physics checks it is
listed with, against numbers the solver did not produce:

* ``1d``: velocity profile (L2), slip velocity and pressure against the exact 1D
  solution (``solver.reference``), computed here from ``profile_mid.csv``;
* mass balance: flow out = the imposed flow rate = flow in;
* ``symmetric`` (full domain): u_y(x) = u_y(-x);

or fails with exit 3 (``SolveFailed``): a summary with status "failed", a reason and a
physical diagnosis, no result files. Every case runs under ``solver.time_limit_s`` and
the continuation/Newton bounds (no hang), and no output holds NaN or Inf (summary,
profiles, solution.pvd). The outcome of each case is fixed in the table: a change is a
finding, not noise. A few cases go through the CLI to check the exit codes.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from postprocess.profiles import read_solution
from solver.case import Case, load_case, physical_checks
from solver.output import read_profile
from solver.reference import ChuteReference, exact_chute, threshold_mass_flow_rate
from solver.simulate import SolveFailed, run_case

from granflow_cli import ROOT, granflow

D = 1.0e-3                 # grain diameter of the default case [m]
LENGTH = 0.01              # chute length [m]: the solution is invariant along it
TIME_LIMIT_S = 60.0        # solver.time_limit_s of every case


@dataclass(frozen=True)
class Stress:
    """One stress case: the default chute with these changes, and what it must give."""

    width_d: float = 50.0              # W / d
    angle: float = 25.0                # wall friction angle [deg]
    flow: float = 2.0                  # Mdot / threshold Mdot (kg/(m s) if the wall cannot stick)
    eps: float = 1e-6                  # final shear_rate_eps (slip_eps = max(eps, 1e-5))
    cell: float = 2e-3                 # mesh.cell_size [m]
    wall_cell: float = 5e-4            # mesh.wall_cell_size [m]
    phi_range: float = 0.1             # phi_max - phi_min (phi_max = 0.6)
    symmetry: bool = True
    structured: bool = True
    converges: bool = True
    # largest accepted errors vs the 1D solution: velocity L2, slip velocity, pressure
    tolerance: tuple[float, float, float] = (1e-4, 1e-3, 1e-4)
    extra: dict[str, Any] = field(default_factory=dict)    # further solver keys


STRESS: dict[str, Stress] = {
    # wall angle (mu_s = 20.9 deg, mu_2 = 32.76 deg)
    "base_W50d_25deg": Stress(),
    "plug_20deg_below_mu_s": Stress(angle=20.0, flow=20.0),
    "narrow_band_22deg": Stress(angle=22.0, tolerance=(2e-4, 2e-3, 1e-4)),
    "steep_28deg": Stress(angle=28.0),
    "wall_I_0.82_30deg": Stress(angle=30.0, tolerance=(2e-4, 2e-3, 2e-4)),
    # I at the wall 1.43, past the Barker-Gray limit 0.85: converges, but coarsely resolved
    "wall_I_1.4_31deg": Stress(angle=31.0, tolerance=(2e-3, 5e-2, 1e-3)),
    # I at the wall 3.6 (phi_wall 0.24): no convergence; exit 3 with the diagnosis
    "wall_I_3.6_32deg": Stress(angle=32.0, converges=False),
    # flow rate, from deep in the stuck branch to strongly inertial
    "stuck_0.02x": Stress(flow=0.02, tolerance=(1e-2, 1e-3, 2e-3)),
    "stuck_0.1x": Stress(flow=0.1, tolerance=(2e-4, 1e-3, 1e-4)),
    "inertial_30x": Stress(flow=30.0),
    # width
    "W10d_28deg": Stress(width_d=10, angle=28.0, cell=1e-3, wall_cell=2.5e-4,
                         tolerance=(2e-4, 2e-3, 1e-4)),
    "W200d": Stress(width_d=200, cell=5e-3, wall_cell=1e-3),
    "W200d_stuck_0.3x": Stress(width_d=200, flow=0.3, cell=5e-3, wall_cell=1e-3),
    # regularization: the error at eps = 1e-4 is the regularization's, O(eps)
    "eps_1e-4": Stress(eps=1e-4, tolerance=(1e-3, 3e-3, 1e-4)),
    # mesh
    "very_coarse_5_cells": Stress(cell=5e-3, wall_cell=2.5e-3, tolerance=(1e-2, 5e-2, 5e-3)),
    "fine_wall_0.1d": Stress(cell=1e-3, wall_cell=1e-4),
    "unstructured": Stress(structured=False, tolerance=(1e-3, 1e-2, 1e-3)),
    # dilatancy range
    "phi_range_1e-3": Stress(phi_range=1e-3, tolerance=(1e-4, 1e-3, 2e-4)),
    "phi_range_1e-3_stuck": Stress(phi_range=1e-3, flow=0.3, tolerance=(2e-4, 1e-3, 2e-4)),
    "phi_range_0.3_28deg": Stress(phi_range=0.3, angle=28.0),
    # full domain: symmetry of the solution is a check
    "full_domain": Stress(symmetry=False),
}
CLI_CASES = ("base_W50d_25deg", "wall_I_3.6_32deg")   # run through `granflow run`


def stress_case(name: str, s: Stress) -> Case:
    """The default chute case with the stress case's changes."""
    data = load_case(ROOT / "cases" / "chute_fully_developed.yaml").model_dump(mode="json")
    b = 0.5 * s.width_d * D
    data["name"] = name
    data["geometry"].update(width=2 * b, length=LENGTH, symmetry=s.symmetry)
    data["walls"]["friction_angle_deg"] = s.angle
    data["material"]["rheology"]["phi_min"] = 0.6 - s.phi_range
    data["mesh"].update(cell_size=s.cell, wall_cell_size=s.wall_cell, structured=s.structured)
    rheology = Case.model_validate(data).material.rheology.build()
    tan_delta = math.tan(math.radians(s.angle))
    threshold = (threshold_mass_flow_rate(rheology, D, 2500.0, 9.81, b, tan_delta)
                 if tan_delta > rheology.G_jammed else 1.0)
    data["flow"]["mass_flow_rate"] = s.flow * threshold
    data["solver"] = {"time_limit_s": TIME_LIMIT_S, **s.extra,
                      "regularization": {"shear_rate_eps": s.eps, "slip_eps": max(s.eps, 1e-5)}}
    data["output"] = {"vtk": True, "pictures": False, "profiles": [
        {"name": "mid", "start": [0.0 if s.symmetry else -b, LENGTH / 2],
         "end": [b, LENGTH / 2], "points": 401}]}
    return Case.model_validate(data)


def reference_of(case: Case) -> ChuteReference:
    m = case.material
    return exact_chute(m.rheology.build(), grain_diameter=m.grain_diameter,
                       grain_density=m.grain_density, gravity=case.gravity_magnitude,
                       half_width=0.5 * case.geometry.width, tan_delta=case.walls.tan_delta,
                       mass_flow_rate=case.flow.mass_flow_rate)


def strict_json(path: Path) -> dict[str, Any]:
    """summary.json, refusing NaN and Infinity."""
    def refuse(token: str) -> None:
        raise AssertionError(f"{path} holds {token}")
    return json.loads(path.read_text(), parse_constant=refuse)


@dataclass
class Outcome:
    case: Case
    out: Path
    exit_code: int
    seconds: float


def _run(name: str, s: Stress, out: Path) -> Outcome:
    case = stress_case(name, s)
    start = time.perf_counter()
    if name in CLI_CASES:
        case_file = out.parent / f"{name}.yaml"
        case_file.write_text(json.dumps(case.model_dump(mode="json")))
        result = granflow("run", str(case_file), "--out", str(out))
        assert "Traceback" not in result.stderr, result.stderr[-3000:]
        code = result.returncode
    else:
        try:
            run_case(case, out)
            code = 0
        except SolveFailed:
            code = 3
    return Outcome(case, out, code, time.perf_counter() - start)


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> dict[str, Outcome]:
    root = tmp_path_factory.mktemp("stress")
    return {name: _run(name, s, root / name) for name, s in STRESS.items()}


def test_table_spans_the_ranges():
    """The table covers what issue 4 item 6 asks for."""
    values = list(STRESS.values())
    angles = [s.angle for s in values]       # mu_s = 20.9 deg, mu_2 = 32.76 deg (no solution)
    assert min(angles) < 20.9 and 32.76 - 1 <= max(angles) < 32.76
    assert min(s.flow for s in values) <= 0.02 and max(s.flow for s in values) >= 30
    assert min(s.width_d for s in values) <= 10 and max(s.width_d for s in values) >= 200
    assert min(s.eps for s in values) <= 1e-6
    assert min(s.phi_range for s in values) <= 1e-3 and max(s.phi_range for s in values) >= 0.3
    assert any(not s.symmetry for s in values) and any(not s.structured for s in values)
    assert any(not s.converges for s in values)


@pytest.mark.parametrize("name", STRESS)
def test_outcome_bounded_and_finite(outcomes, name):
    """Exit 0 or 3 as listed, within the time bound, and no NaN/Inf in any output."""
    o, s = outcomes[name], STRESS[name]
    assert o.exit_code == (0 if s.converges else 3)
    summary = strict_json(o.out / "summary.json")
    assert o.seconds < TIME_LIMIT_S + 60     # walk bounded by time_limit_s; + set-up, output
    assert summary["wall_time_s"] <= o.seconds
    stages = summary["newton"]["stages"]
    max_stages = o.case.solver.continuation.max_stages
    assert len(stages) <= max_stages
    assert all(st["iterations"] <= o.case.solver.newton.max_iterations for st in stages)
    if not s.converges:
        return
    profile = read_profile(o.out / "profile_mid.csv")
    assert len(profile["x"]) == 401
    for column, values in profile.items():
        assert np.all(np.isfinite(values)), column
    grid = read_solution(o.out)
    for field_name in grid.point_data.keys():
        assert np.all(np.isfinite(np.asarray(grid.point_data[field_name]))), field_name


@pytest.mark.parametrize("name", [n for n, s in STRESS.items() if s.converges])
def test_converged_matches_1d(outcomes, name):
    """Velocity, slip velocity and pressure of profile_mid.csv vs the exact 1D solution."""
    o, s = outcomes[name], STRESS[name]
    ref = reference_of(o.case)
    profile = read_profile(o.out / "profile_mid.csv")
    x, speed = profile["x"], -profile["u_y"]
    exact = ref.velocity(np.abs(x))
    u_tol, slip_tol, p_tol = s.tolerance
    l2 = lambda f: float(np.sqrt(np.trapezoid(f * f, x)))  # noqa: E731
    assert l2(speed - exact) / l2(exact) <= u_tol
    if ref.branch == "slip":
        assert speed[-1] == pytest.approx(ref.slip_velocity, rel=slip_tol)
    else:
        assert abs(speed[-1]) <= slip_tol * exact.max()
    section_mean = np.trapezoid(profile["pressure"], x) / (x[-1] - x[0])
    assert section_mean == pytest.approx(ref.pressure, rel=p_tol)
    assert np.max(np.abs(profile["u_x"])) <= 1e-4 * exact.max()


@pytest.mark.parametrize("name", [n for n, s in STRESS.items() if s.converges])
def test_converged_mass_balance(outcomes, name):
    o = outcomes[name]
    summary = strict_json(o.out / "summary.json")
    imposed = o.case.flow.mass_flow_rate
    assert summary["mass_flow_rate"] == pytest.approx(imposed, rel=1e-8)
    assert summary["mass_flow_in"] == pytest.approx(imposed, rel=1e-8)


@pytest.mark.parametrize("name", [n for n, s in STRESS.items() if s.converges and not s.symmetry])
def test_full_domain_symmetric(outcomes, name):
    """Full width: u_y(-x) = u_y(x) on a line through both walls (x = 0 in the middle)."""
    profile = read_profile(outcomes[name].out / "profile_mid.csv")
    u = profile["u_y"]
    np.testing.assert_allclose(profile["x"], -profile["x"][::-1], atol=1e-12)
    np.testing.assert_allclose(u, u[::-1], atol=1e-6 * np.max(np.abs(u)))


@pytest.mark.parametrize("name", [n for n, s in STRESS.items() if not s.converges])
def test_failure_is_diagnosed(outcomes, name):
    """A failed case says why and where, with the physics of the 1D solution, and writes
    no results."""
    o = outcomes[name]
    summary = strict_json(o.out / "summary.json")
    assert summary["status"] == "failed" and summary["reason"]
    assert summary["stage_reached"]["snes_reason"]
    diagnosis = summary["diagnosis"]
    ref = reference_of(o.case)
    wall_I = float(ref.inertial_number(ref.half_width)[0])
    assert diagnosis["wall_inertial_number_1d"] == pytest.approx(wall_I, rel=1e-9)
    posed = any(lo < wall_I < hi for lo, hi in diagnosis["well_posed_intervals"])
    assert ("inside" if posed else "outside") in diagnosis["text"]
    assert not list(o.out.glob("solution*")) and not list(o.out.glob("profile_*.csv"))


def test_plug_warns(outcomes):
    """Below mu_s the case warns (a sliding plug), and the solution is one: u uniform."""
    o = outcomes["plug_20deg_below_mu_s"]
    assert any("plug" in w for w in physical_checks(o.case)[1])
    speed = -read_profile(o.out / "profile_mid.csv")["u_y"]
    assert np.ptp(speed) <= 1e-4 * speed.mean()


def test_no_solution_limit_is_invalid_input(tmp_path):
    """tan(delta) >= mu_2 has no Coulomb-slip solution: exit 2 before any solve."""
    case = stress_case("no_solution", Stress(angle=32.0))
    data = case.model_dump(mode="json")
    data["walls"]["friction_angle_deg"] = 33.0
    path = tmp_path / "no_solution.yaml"
    path.write_text(json.dumps(data))
    result = granflow("run", str(path), "--out", str(tmp_path / "out"))
    assert result.returncode == 2 and "no Coulomb-slip solution" in result.stderr
    assert not (tmp_path / "out" / "summary.json").exists()
