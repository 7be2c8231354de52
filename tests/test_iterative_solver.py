"""solver.linear_solver: iterative (FGMRES + Schur fieldsplit) gives MUMPS's answer.

A small fully developed chute (W = 20 d, coarse mesh, final eps 1e-5) solved with LU by
MUMPS and with the iterative preset; both must agree with each other to the Newton
tolerance and with the exact 1D solution, and summary.json reports the KSP iterations of
every Newton step (1 with LU).
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.output import read_profile
from solver.simulate import run_case
from test_stress import Stress, reference_of, stress_case

SMALL = Stress(width_d=20, eps=1e-5)


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    runs = {}
    for solver in ("mumps", "iterative"):
        case = stress_case(f"small_{solver}", Stress(**{**SMALL.__dict__,
                                                        "extra": {"linear_solver": solver}}))
        out = tmp_path_factory.mktemp(solver)
        runs[solver] = (case, run_case(case, out), read_profile(out / "profile_mid.csv"))
    return runs


def test_iterative_equals_mumps(pair):
    _, direct, p_direct = pair["mumps"]
    case, iterative, p_iter = pair["iterative"]
    speed = np.max(np.abs(p_direct["u_y"]))
    np.testing.assert_allclose(p_iter["u_y"], p_direct["u_y"], atol=1e-7 * speed)
    np.testing.assert_allclose(p_iter["pressure"], p_direct["pressure"], rtol=1e-7)
    assert iterative["mass_flow_rate"] == pytest.approx(case.flow.mass_flow_rate, rel=1e-8)
    exact = reference_of(case).velocity(p_iter["x"])
    assert np.max(np.abs(-p_iter["u_y"] - exact)) <= 1e-3 * exact.max()


def test_krylov_iterations_reported(pair):
    direct, iterative = pair["mumps"][1]["newton"], pair["iterative"][1]["newton"]
    for stage in direct["stages"]:
        assert stage["linear_iterations"] == [1] * stage["iterations"]
    for stage in iterative["stages"]:
        assert len(stage["linear_iterations"]) == stage["iterations"]
        assert all(1 < k <= 400 for k in stage["linear_iterations"])   # ksp_max_it of the preset
    assert iterative["linear_iterations_total"] == sum(
        sum(s["linear_iterations"]) for s in iterative["stages"])
