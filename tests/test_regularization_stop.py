"""The eps walk's stop (solver.quantities.RegularizationError) on rate sequences with a
known limit: it must not stop while the rate still moves by more than the accuracy."""

import numpy as np
import pytest

from solver.quantities import RegularizationError

EPS = 0.1 * 10.0 ** (-0.5 * np.arange(12))        # the walk's half-decade steps from 0.1


def stop(rates, accuracy=1e-3):
    """(index of the stage the walk stops at, the estimate there) or (None, None)."""
    error = RegularizationError(accuracy)
    for i, (e, q) in enumerate(zip(EPS, rates)):
        if error.add(float(e), float(q)):
            return i, error.remaining()
    return None, None


@pytest.mark.parametrize("a", [0.5, 0.8, 1.0, 1.5])
def test_power_law_approach_stops_with_an_honest_estimate(a):
    """Q = Q0 + C eps^a: it stops, and the estimate covers the true remaining change."""
    q0, c = 16.0, 5.0
    rates = q0 + c * EPS**a
    i, estimate = stop(rates)
    assert i is not None
    assert abs(rates[i] - q0) <= estimate * (1 + 1e-9)   # exact for a pure power law
    assert abs(rates[i] - q0) <= 1e-3 * q0 * 1.01


def test_fast_first_drop_is_not_taken_for_convergence():
    """The test silo's walk after the opening (D = 20 mm, measured): 17.770, 16.506, 16.461
    at eps_hat 0.1, 0.032, 0.01, then 16.49 at smaller eps. The first drop is not
    asymptotic; a fit through it said 'converged' at 0.01."""
    i, _ = stop([17.770, 16.506, 16.461, 16.480, 16.490, 16.494, 16.4955, 16.496])
    assert i is None or i >= 4


def test_an_extremum_in_eps_does_not_stop_the_walk():
    """A rate with a minimum in eps: no stop at the turn, where the changes are small."""
    rates = [10.0, 9.0, 8.6, 8.59, 8.62, 8.9, 9.3, 9.5, 9.55, 9.555, 9.5555, 9.5556]
    i, _ = stop(rates)
    assert i is None or i >= 9
