"""The developing chute (cases/chute_developing.yaml): Janssen saturation of the wall
pressure with depth and the approach to the fully developed 1D profile (DESIGN.md §3).

One run of the case on a coarser mesh (wall cells 0.5 mm instead of 0.25 mm, about 15k
unknowns, ~15 s): W = 20 d, L = 0.2 m (~10 Janssen lengths), Coulomb walls at 25 deg,
surcharge 50 Pa on the top, Mdot = 10 kg/(m s) through the flow-rate-controlled outlet.
Everything is measured here from the profile CSVs and the 1D reference.

What the model gives (and the tolerances below allow for):

* the wall pressure follows Janssen's p_sat (1 - e^(-z/l)) + s e^(-z/l) closely (rms of
  the fit ~0.1 Pa), but it saturates at p_sat = 309.6 Pa, 1.7 % below the 1D pressure
  315.0 Pa, with l = 16.8 mm = 0.78 b/tan(delta). The jammed core is rigid at the final
  regularisation and keeps the stress state it was loaded with at the top: its vertical
  stress stays below the lateral one (-sigma_yy = 267 Pa against -sigma_xx = 309 Pa at
  mid-chute), i.e. an effective Janssen K = 1/0.78 = 1.28, and the part of the weight the
  walls do not carry rests on the outlet. This is an end effect: the deficit of the mean
  wall pressure at depths L/2 .. 0.9 L is 5.0 %, 1.75 % and 0.83 % for L = 0.1, 0.2 and
  0.4 m (it halves when L doubles), so the saturation tends to the 1D pressure with the
  length; it also vanishes where the core creeps (eps_hat = 1e-2: -0.1 %, l = 20 mm).
* at mid-chute the velocity is the 1D profile to 6e-4 (relative L2); the fully developed
  chute itself matches the 1D solution to ~3e-6, so this is the imprint of that stress
  state (the wall slips 0.3 % faster), not discretisation error.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import curve_fit

from solver.case import Case, load_case
from solver.output import read_profile
from solver.runs import chute_reference
from solver.simulate import run_case

from granflow_cli import ROOT

CASE = ROOT / "cases" / "chute_developing.yaml"


def developing_case(length: float | None = None) -> Case:
    data = load_case(CASE).model_dump(mode="json")
    data["mesh"].update(cell_size=2.0e-3, wall_cell_size=5.0e-4)
    if length is not None:
        data["geometry"]["length"] = length
    length, b = data["geometry"]["length"], 0.5 * data["geometry"]["width"]
    data["output"] = {"vtk": False, "profiles": [
        {"name": "wall", "start": [b, 0.0], "end": [b, length], "points": 401},
        {"name": "mid", "start": [0.0, 0.5 * length], "end": [b, 0.5 * length], "points": 201},
    ]}
    return Case.model_validate(data)


def janssen(z, p_sat, length, surcharge):
    decay = np.exp(-z / length)
    return p_sat * (1 - decay) + surcharge * decay


def solve(case: Case, out: Path):
    summary = run_case(case, out)
    wall = read_profile(out / "profile_wall.csv")
    order = np.argsort(case.geometry.length - wall["y"])
    depth = (case.geometry.length - wall["y"])[order]
    return case, summary, out, depth, wall["pressure"][order]


def deep_deficit(case: Case, depth: np.ndarray, pressure: np.ndarray) -> float:
    """1 - (mean wall pressure at depths L/2 .. 0.9 L) / (1D pressure)."""
    deep = (depth >= 0.5 * case.geometry.length) & (depth <= 0.9 * case.geometry.length)
    return 1 - float(np.mean(pressure[deep])) / chute_reference(case).pressure


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return solve(developing_case(), tmp_path_factory.mktemp("developing"))


def test_converges(run):
    _, summary, _, _, _ = run
    assert summary["status"] == "converged"
    assert summary["newton"]["final_eps_hat"] == pytest.approx(1e-6)


def test_mass_balance(run):
    case, summary, _, _, _ = run
    assert summary["mass_flow_rate"] == pytest.approx(case.flow.mass_flow_rate, rel=1e-8)
    assert summary["mass_flow_in"] == pytest.approx(summary["mass_flow_rate"], rel=1e-8)
    assert summary["mass_balance_relative_error"] <= 1e-8


def test_wall_pressure_saturates_near_1d_pressure(run):
    """Deep in the chute (z from L/2 to 0.9 L) the wall pressure is flat (saturated) and
    1.7 % below the 1D pressure (see the module docstring); 2.5 % allowed."""
    case, _, _, depth, pressure = run
    p_1d = chute_reference(case).pressure
    deep = (depth >= 0.5 * case.geometry.length) & (depth <= 0.9 * case.geometry.length)
    assert np.ptp(pressure[deep]) <= 0.005 * p_1d
    assert np.max(np.abs(pressure[deep] / p_1d - 1)) <= 0.025
    assert pressure[0] == pytest.approx(case.top.surcharge, rel=0.05)
    assert np.all(np.diff(pressure) > -1e-3 * p_1d)          # grows with depth


def test_janssen_fit(run):
    """Janssen's law fitted (p_sat and l free): a close fit, p_sat within 2.5 % of the
    1D pressure, l = 0.78 b/tan(delta) measured (0.6 .. 1.1 allowed)."""
    case, _, _, depth, pressure = run
    p_1d = chute_reference(case).pressure
    b, tan_delta, s = 0.5 * case.geometry.width, case.walls.tan_delta, case.top.surcharge
    fit = depth <= 0.9 * case.geometry.length
    (p_sat, length), _ = curve_fit(lambda z, p, l: janssen(z, p, l, s), depth[fit],
                                   pressure[fit], p0=(p_1d, b / tan_delta))
    rms = math.sqrt(np.mean((janssen(depth[fit], p_sat, length, s) - pressure[fit]) ** 2))
    assert rms <= 0.005 * p_1d
    assert p_sat == pytest.approx(p_1d, rel=0.025)
    assert 0.6 <= length / (b / tan_delta) <= 1.1


def test_mid_chute_profile_matches_1d(run):
    """Mid-chute velocity against the 1D solution: 6e-4 measured, 1.5e-3 allowed; solid
    fraction to 1e-3 (7e-5 measured)."""
    case, _, out, _, _ = run
    ref = chute_reference(case)
    mid = read_profile(out / "profile_mid.csv")
    x, speed = mid["x"], -mid["u_y"]
    exact = ref.velocity(x)

    def l2(f):
        return math.sqrt(np.trapezoid(f * f, x))

    assert l2(speed - exact) / l2(exact) <= 1.5e-3
    phi = ref.solid_fraction(x)
    assert l2(mid["solid_fraction"] - phi) / l2(phi) <= 1e-3
    assert np.max(np.abs(mid["u_x"])) <= 1e-3 * exact.max()


def test_saturated_pressure_tends_to_1d_with_length(run, tmp_path):
    """The deficit of the saturated wall pressure is an end effect (the outlet carries
    the weight the rigid core's stress state does not put on the walls): doubling the
    chute to L = 0.4 m halves it (measured 1.75 % -> 0.83 %; 5.0 % at L = 0.1 m), so the
    saturation tends to the 1D pressure as L grows."""
    case, _, _, depth, pressure = run
    deficit = deep_deficit(case, depth, pressure)
    long_case, summary, _, long_depth, long_pressure = solve(
        developing_case(2 * case.geometry.length), tmp_path)
    assert summary["mass_balance_relative_error"] <= 1e-8
    long_deficit = deep_deficit(long_case, long_depth, long_pressure)
    assert 0 < long_deficit <= 0.6 * deficit
    assert long_deficit <= 0.012
