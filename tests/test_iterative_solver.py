"""solver.linear_solver: iterative (FGMRES + Schur fieldsplit) gives MUMPS's answer.

Two fully developed chutes, each solved with LU by MUMPS and with the iterative preset:

* small: W = 20 d, coarse mesh, final eps 1e-5 (829 dofs);
* default: cases/chute_fully_developed.yaml as it is (9539 dofs, final eps_hat 1e-6), on
  which the earlier preset (selfp Schur approximation, no preconditioning matrix) failed
  at the first Newton step.

Both must agree with each other to the Newton tolerance and with the exact 1D solution,
with as many Newton iterations, and the Krylov iterations of every Newton step must stay
below a bound well under ksp_max_it (measured: small 23-24, default 39-41 on 1 rank,
31-34 on 2): a preconditioner that regresses fails here, not only on large meshes.
summary.json reports the KSP iterations of every Newton step (1 with LU).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_stress import Stress, reference_of, stress_case

from solver.case import Case, load_case
from solver.output import read_profile
from solver.simulate import run_case

from granflow_cli import ROOT

SMALL = Stress(width_d=20, eps=1e-5)
KRYLOV_BOUND = {"small": 30, "default": 60}   # per Newton step (ksp_max_it is 400)


def default_case(solver: str) -> Case:
    data = load_case(ROOT / "cases" / "chute_fully_developed.yaml").model_dump(mode="json")
    data["solver"]["linear_solver"] = solver
    data["output"]["vtk"] = False
    return Case.model_validate(data)


def small_case(solver: str) -> Case:
    return stress_case(f"small_{solver}", Stress(**{**SMALL.__dict__,
                                                    "extra": {"linear_solver": solver}}))


CASES = {"small": small_case, "default": default_case}


@pytest.fixture(scope="module", params=sorted(CASES))
def pair(request, tmp_path_factory):
    runs = {}
    for solver in ("mumps", "iterative"):
        case = CASES[request.param](solver)
        out = tmp_path_factory.mktemp(f"{request.param}_{solver}")
        runs[solver] = (case, run_case(case, out), read_profile(out / "profile_mid.csv"))
    return request.param, runs


def test_iterative_equals_mumps(pair):
    _, runs = pair
    _, direct, p_direct = runs["mumps"]
    case, iterative, p_iter = runs["iterative"]
    speed = np.max(np.abs(p_direct["u_y"]))
    np.testing.assert_allclose(p_iter["u_y"], p_direct["u_y"], atol=1e-7 * speed)
    np.testing.assert_allclose(p_iter["pressure"], p_direct["pressure"], rtol=1e-7)
    assert iterative["mass_flow_rate"] == pytest.approx(case.flow.mass_flow_rate, rel=1e-8)
    assert iterative["newton_iterations"] <= direct["newton_iterations"] + 1
    exact = reference_of(case).velocity(p_iter["x"])
    assert np.max(np.abs(-p_iter["u_y"] - exact)) <= 1e-3 * exact.max()


def test_krylov_iterations_bounded_and_reported(pair):
    name, runs = pair
    direct, iterative = runs["mumps"][1]["newton"], runs["iterative"][1]["newton"]
    for stage in direct["stages"]:
        assert stage["linear_iterations"] == [1] * stage["iterations"]
    for stage in iterative["stages"]:
        assert stage["converged"]
        assert len(stage["linear_iterations"]) == stage["iterations"]
        assert all(1 < k <= KRYLOV_BOUND[name] for k in stage["linear_iterations"])
    assert iterative["linear_iterations_total"] == sum(
        sum(s["linear_iterations"]) for s in iterative["stages"])
