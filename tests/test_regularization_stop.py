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


def test_short_steps_at_an_extremum_do_not_stop_the_walk():
    """The round silo's 2x mesh with the primal-dual linearisation (session 19, measured):
    its walk failed below 1.3e-3 and shortened its steps; the last three stages, 1.78e-3,
    1.54e-3, 1.43e-3, changed the rate by 1.1e-4 and -1e-6 (an extremum), which read as
    converged (6.9e-4 of the rate) until the changes are counted over half a decade."""
    error = RegularizationError(1e-3)
    history = [(0.1, 0.196595), (0.0316, 0.161628), (0.01, 0.156457), (0.00316, 0.162122),
               (0.00178, 0.163094), (0.00154, 0.163207), (0.00143, 0.163206)]
    stops = [error.add(e, q) for e, q in history]
    assert not any(stops)
    assert error.remaining() > 1e-3 * 0.163206


def test_half_decade_steps_at_an_extremum_keep_the_larger_change():
    """Over the walk's own half-decade steps the extremum's estimate is the larger of the
    last two changes, as before the span was counted."""
    error = RegularizationError(1e-3)
    for e, q in zip(EPS[:3], (8.6, 8.59, 8.62)):
        error.add(float(e), q)
    assert error.remaining() == pytest.approx(0.03)


def test_one_small_change_at_an_extremum_does_not_stop_the_walk():
    """The round silo at D = 25 d (outlet floor 1.5, measured): 0.35648, 0.30009, 0.30005
    kg/s at eps_hat 0.1, 0.032, 0.01 read as converged (remaining 1.5e-4 of the rate);
    walked on, the rate turns there (0.30777 at 0.0032) and ends at 0.30883 (eps_hat
    7.5e-4), 2.9 % higher."""
    i, _ = stop([0.356479, 0.300090, 0.300046, 0.307768])
    assert i is None
