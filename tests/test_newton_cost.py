"""Newton's cost on the fully developed chute (issue 4, item 4).

The chute starts from the regularised 1D solution at the final eps
(``solver.reference.regularised_chute``) and Newton is tried there directly; the
continuation in eps is the fallback. Measured on the default case (9539 unknowns): 5
Newton iterations (4 and one to confirm the update), 6 residual evaluations,
``cost_in_linear_solves`` 4.3-7.6 over 8 runs (timing noise), against 35 iterations over
9 eps stages, cost 30-49, by the continuation from the exact (eps = 0) 1D solution. Wall
times are noisy on a shared machine, so the tests bound the counts that make the cost:
Jacobian assemblies (each one LU factorisation and solve) and residual evaluations.
"""

from __future__ import annotations

import math

import pytest

import solver.guess
from solver.case import Case, load_case
from solver.output import read_profile
from solver.reference import regularised_chute
from solver.simulate import run_case

from test_chute import DEFAULT, chute_case, l2, reference_of


def _quiet(case: Case, **solver_options) -> Case:
    data = case.model_dump(mode="json")
    data["output"]["vtk"] = False
    for key, value in solver_options.items():
        data["solver"][key] = value
    return Case.model_validate(data)


def test_default_case_converges_directly(tmp_path):
    """One Newton solve at the final eps, at most 5 Jacobians (cost <= 8 linear solves
    with the residual evaluations and the first factorisation's analysis), and the
    accuracy against the exact 1D solution of the continuation's run (2.7e-6)."""
    case = _quiet(load_case(DEFAULT))
    summary = run_case(case, tmp_path)
    newton = summary["newton"]
    assert [s["eps_hat"] for s in newton["stages"]] == [case.solver.regularization.shear_rate_eps]
    assert newton["jacobian_assemblies"] <= 5 and newton["residual_evaluations"] <= 7
    assert math.isfinite(summary["cost_in_linear_solves"])
    profile = read_profile(tmp_path / "profile_mid.csv")
    x, exact = profile["x"], reference_of(case).velocity(profile["x"])
    assert l2(-profile["u_y"] - exact, x) / l2(exact, x) <= 1e-5


@pytest.mark.parametrize("factor", [1.5, 0.6])      # slip and stuck branches
def test_regularised_chute_is_the_fe_solution_at_finite_eps(tmp_path, factor):
    """At eps_hat = eps_u_hat = 1e-3 the 2D solution differs from the exact (eps = 0) 1D
    one by ~1e-3 (creep of the core, wall creep on the stuck branch) and from the
    regularised 1D solution by the discretisation error only."""
    base = chute_case(0.03, 28.0, factor, "finite_eps")
    case = _quiet(base, regularization={"shear_rate_eps": 1e-3, "slip_eps": 1e-3})
    summary = run_case(case, tmp_path)
    ref = reference_of(case)
    g, d = 9.81, 1e-3
    regularised = regularised_chute(ref, eps=1e-3 * math.sqrt(g / d), eps_u=1e-3 * math.sqrt(g * d),
                                    pressure_floor=1e-2 * 2500.0 * g * d,
                                    inertial_number_cap=1.5)
    profile = read_profile(tmp_path / "profile_mid.csv")
    x, speed = profile["x"], -profile["u_y"]
    to_exact = l2(speed - ref.velocity(x), x) / l2(speed, x)
    to_regularised = l2(speed - regularised.velocity(x), x) / l2(speed, x)
    # measured: 1.3e-3 and 5e-6 (slip), 2.5e-3 and 1.3e-5 (stuck)
    assert to_exact > 5e-4
    assert to_regularised < 3e-5 and to_regularised < 2e-2 * to_exact
    # the ends' normal stress is p; measured 2e-7 (slip) and 4e-6 (stuck) from the
    # regularised p, which is 4.5e-5 and 7.8e-4 from the exact one
    pressure_error = abs(summary["end_normal_stress"] - regularised.pressure)
    assert pressure_error < 2e-5 * regularised.pressure
    assert pressure_error < 0.1 * abs(ref.pressure - regularised.pressure)
    assert len(summary["newton"]["stages"]) == 1


def test_fallback_to_continuation(tmp_path, monkeypatch):
    """A guess flagged accurate that is not (the regularised chute at 1e4 times the final
    eps: a core creeping far too fast) fails at the final eps within its iteration budget,
    and the continuation from it still reaches the 1D solution."""
    def too_fast(ref, *, eps, **options):
        return regularised_chute(ref, eps=1e4 * eps, **options)

    monkeypatch.setattr(solver.guess, "regularised_chute", too_fast)
    data = _quiet(chute_case(0.03, 25.0, 2.5, "fallback")).model_dump(mode="json")
    data["mesh"].update(cell_size=2e-3, wall_cell_size=5e-4)
    case = Case.model_validate(data)
    summary = run_case(case, tmp_path)
    stages = summary["newton"]["stages"]
    final = case.solver.regularization.shear_rate_eps
    assert stages[0]["eps_hat"] == final and not stages[0]["converged"]
    assert stages[0]["iterations"] <= 10
    assert len(stages) > 2 and stages[-1]["converged"] and stages[-1]["eps_hat"] == final
    profile = read_profile(tmp_path / "profile_mid.csv")
    x, exact = profile["x"], reference_of(case).velocity(profile["x"])
    assert l2(-profile["u_y"] - exact, x) / l2(exact, x) <= 1e-4
