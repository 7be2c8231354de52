"""The primal-dual linearisation (solver.dual, solver.newton.linearization: primal_dual)
converges to the primal solution: it changes Newton's path, not the answer."""

from __future__ import annotations

import pytest

from solver.case import Case, load_case
from solver.output import read_profile
from solver.simulate import run_case

from test_chute import DEFAULT


def _chute(linearization: str, tmp_path) -> tuple[dict, dict]:
    data = load_case(DEFAULT).model_dump(mode="json")
    data["output"].update(vtk=False)
    data["solver"]["newton"]["linearization"] = linearization
    data["solver"]["continuation"]["start"] = 1e-3        # walk three decades
    data["solver"]["newton"]["direct_max_iterations"] = 1  # no shortcut at the final eps
    out = tmp_path / linearization
    summary = run_case(Case.model_validate(data), out)
    return summary, read_profile(out / "profile_mid.csv")


def test_primal_dual_reaches_the_primal_solution(tmp_path):
    """The default chute walked from eps_hat = 1e-3 with each linearisation: the same
    velocity profile to 1e-8 of its maximum, and the same 1D accuracy."""
    primal, p_profile = _chute("primal", tmp_path)
    dual, d_profile = _chute("primal_dual", tmp_path)
    assert primal["status"] == dual["status"] == "converged"
    scale = abs(p_profile["u_y"]).max()
    assert abs(d_profile["u_y"] - p_profile["u_y"]).max() <= 1e-8 * scale
    assert dual["chute_vs_1d"]["velocity_l2_relative_error"] == pytest.approx(
        primal["chute_vs_1d"]["velocity_l2_relative_error"], rel=1e-3)
