"""Baselines of the benchmark (studies.baselines) reach Newton's solution on a coarse chute.

Newton's run (``run_case``) and the exact 1D solution (``solver.reference``) are the
references: each baseline, started from the same initial state at the same final
regularisation, must converge to Newton's discrete solution (its velocity on the mid
section within 1e-5 of Newton's relative to the 1D speed, the steady residual down by
1e2), so that its error against the 1D solution equals Newton's to 1 %.
"""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

from solver.fields import sample
from solver.guess import initial_guess
from solver.output import read_profile
from solver.runs import chute_reference
from solver.scenes import build_scene
from solver.simulate import build_forms, run_case
from solver.snes import NewtonOptions
from studies import baselines
from studies.work_precision import configure

COARSE = {"cell_size": 2e-3, "wall_refinement": 1, "element": "taylor_hood",
          "shear_rate_eps": 1e-3}


@pytest.fixture(scope="module")
def newton(tmp_path_factory):
    case = configure(COARSE, "baselines_test")
    out = tmp_path_factory.mktemp("newton")
    run_case(case, out)
    return case, read_profile(out / "profile_mid.csv")


def l2(f: np.ndarray, x: np.ndarray) -> float:
    return float(np.sqrt(np.trapezoid(f * f, x)))


@pytest.mark.parametrize("method", ["picard", "pseudo_time"])
def test_baseline_converges_to_newton(newton, method):
    case, profile = newton
    comm = MPI.COMM_WORLD
    ref = chute_reference(case)
    x = profile["x"]
    points = np.column_stack([x, profile["y"]])
    speed = ref.velocity(x)
    scene = build_scene(case, comm, ref)
    forms = build_forms(case, scene)
    initial_guess(case, scene, forms, ref)
    forms.set_regularization(case.solver.regularization.shear_rate_eps,
                             case.solver.regularization.slip_eps)

    def stop():
        u = sample([forms.velocity], points, comm)[0][:, 1]
        distance = l2(u - profile["u_y"], x) / l2(speed, x)
        return distance < 1e-5, distance

    run = baselines.picard if method == "picard" else baselines.pseudo_time
    result = run(forms, stop, NewtonOptions.from_solver(case.solver), time_cap_s=20.0)
    assert result.reached, result.message
    norms = [h.residual_norm for h in result.history]
    assert norms[-1] < 1e-2 * norms[0]
    u = sample([forms.velocity], points, comm)[0][:, 1]
    error, newton_error = l2(-u - speed, x), l2(-profile["u_y"] - speed, x)
    assert error == pytest.approx(newton_error, rel=1e-2)
    if method == "picard":      # lagged coefficients: linear convergence, not Newton's
        assert result.iterations > 8


def test_eps_walk_lowers_eps_log_linearly_to_the_end():
    """EpsWalk: eps steps down (both in proportion) only after the residual dropped by
    ``drop`` at the current eps, and ends exactly at ``end``."""
    walk = baselines.EpsWalk((1e-2, 1e-2), (1e-6, 1e-5), step_decades=1.5, drop=1e-3)
    assert walk.point() == pytest.approx((1e-2, 1e-2))
    assert not walk.advance(1.0) and not walk.advance(2e-3)       # 1e3 drop not yet
    assert walk.advance(1e-3) and not walk.final
    assert walk.point() == pytest.approx((10 ** -3.5, 10 ** -3.125))   # 1.5 of 4 decades
    assert not walk.advance(5.0) and walk.advance(1e-3) and walk.advance(10.0) is False
    assert walk.advance(1e-2) and walk.final
    assert walk.point() == pytest.approx((1e-6, 1e-5))
    assert not walk.advance(1e-12)                                # nothing after the end
