"""The Newton stagnation test (solver.snes.stagnating) on residual histories measured in
session 8 (granflow's newton_log.csv of cases/silo_flat.yaml and of the flat silo at
D = 20 d on the finest mesh): it must end the crawls that used to spend all 25
iterations, and leave alone every solve that converged."""

from __future__ import annotations

import pytest

from solver.snes import stagnating

WINDOW, FAR = 5, 1.0e-4     # the window measured, and the schema's step_test_residual

# the opening's first step to t = 1 (failed after 25 iterations before the test)
CRAWL = [2.6e1, 2.6e1, 2.6e1, 2.3e1, 2.1e1, 2.1e1, 2.0e1, 2.0e1, 1.6e1, 1.6e1, 1.3e1]
# converged stages: a slow start (eps_hat 3e-3), a linear phase (5.6e-4), the opening at
# t = 0, and a damped start on the finest mesh (t = 0.25 -> 0.75, 18 iterations)
CONVERGED = [
    [4.1e1, 3.7e1, 3.3e1, 2.5e1, 1.6e1, 4.8, 4.8, 3.4, 1.8, 1.4, 5.2e-1, 5.5e-2, 1.2e-3, 2.2e-6],
    [2.9e1, 5.3, 2.8, 2.4, 1.6, 1.1, 7.6e-1, 4.2e-1, 2.5e-1, 8.6e-2, 1.3e-2, 2.8e-4, 2.7e-7],
    [8.0e1, 5.6e1, 2.6e1, 9.1, 6.1e-1, 4.0e-3, 1.5e-7, 3.5e-12],
    [9.7, 9.3, 9.2, 8.9, 8.9, 7.4, 4.1, 3.7, 2.7, 2.5, 1.9, 1.4, 1.1, 8.1e-1, 5.9e-1, 4.6e-1,
     1.3e-2, 2.6e-6, 2.8e-12],
]
# a round-off floor below step_test_residual (the update tests decide there, not this one)
FLOOR = [3.0e1, 1.0, 1.0e-2, 2.0e-5, 1.9e-5, 1.9e-5, 1.8e-5, 1.9e-5, 1.9e-5, 1.8e-5]


def first_stop(norms: list[float], window: int = WINDOW) -> int | None:
    """The iteration at which the test ends the solve, or None."""
    for k in range(1, len(norms) + 1):
        if stagnating(norms[:k], window, FAR):
            return k - 1
    return None


def test_the_crawl_ends_after_two_windows():
    """The first window is Newton's damped start; the second shows the crawl."""
    assert first_stop(CRAWL) == 2 * WINDOW


@pytest.mark.parametrize("norms", CONVERGED)
def test_converging_solves_are_left_alone(norms):
    assert first_stop(norms) is None


def test_a_round_off_floor_is_left_to_the_update_tests():
    assert first_stop(FLOOR) is None


def test_window_zero_turns_it_off():
    assert first_stop(CRAWL, window=0) is None
