"""Equal-order P1/P1 (solver.element: p1p1) on the fully developed chute against the exact
1D solution: second-order velocity convergence, uniform pressure (no checkerboard)."""

from __future__ import annotations

import numpy as np

from solver.output import read_profile
from solver.runs import chute_reference
from solver.simulate import run_case
from studies.work_precision import configure


def test_p1p1_converges_to_1d(tmp_path):
    errors = []
    for h in (2e-3, 1e-3):
        case = configure({"cell_size": h, "wall_refinement": 1, "element": "p1p1",
                          "shear_rate_eps": 1e-5}, f"p1p1_{h:g}")
        summary = run_case(case, tmp_path / f"{h:g}")
        assert summary["dofs"] < 0.4 * 9539 * (1e-3 / h) ** 2   # far fewer than P2/P1's
        ref = chute_reference(case)
        profile = read_profile(tmp_path / f"{h:g}" / "profile_mid.csv")
        x, speed = profile["x"], ref.velocity(profile["x"])
        errors.append(np.sqrt(np.trapezoid((-profile["u_y"] - speed) ** 2, x)
                              / np.trapezoid(speed ** 2, x)))
        pressure = np.max(np.abs(profile["pressure"] - ref.pressure)) / ref.pressure
        assert pressure < 5e-3 if h > 1e-3 else pressure < 1e-3
    assert errors[1] < 3e-3
    assert errors[0] / errors[1] > 3.0          # ~ h^2 (measured 6.8 with the yield line aligned)
