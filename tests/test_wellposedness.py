"""Barker-Gray criterion: numeric and UFL nu against analytic ones, limits, Jop thresholds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from solver.rheology import Rheology
from solver.wellposedness import (
    barker_gray,
    barker_gray_ufl,
    friction_exponent,
    ill_posed_fraction,
    well_posed_intervals,
)

from conftest import JOP, jop

MU_S, MU_2, I0 = JOP["mu_s"], JOP["mu_2"], JOP["I0"]


def jop_mu(I):
    return MU_S + (MU_2 - MU_S) * I / (I0 + I)


def jop_nu(I):
    """I mu'/mu of the Jop et al. law, differentiated by hand."""
    return I * (MU_2 - MU_S) * I0 / (I0 + I) ** 2 / jop_mu(I)


def jop_C(I):
    nu, mu = jop_nu(I), jop_mu(I)
    return 4 * nu**2 - 4 * nu + mu**2 * (1 - nu / 2) ** 2


def test_numeric_nu_matches_the_analytic_derivative():
    I = np.logspace(-8, 3, 500)
    np.testing.assert_allclose(friction_exponent(jop(), I), jop_nu(I), rtol=0, atol=1e-10)
    np.testing.assert_allclose(barker_gray(jop(), I), jop_C(I), rtol=0, atol=1e-10)
    assert friction_exponent(jop(), 0.0) == 0.0


def test_power_law_has_constant_nu():
    """mu = mu_s I^k has nu = k exactly, so C = 4k^2 - 4k + mu^2 (1 - k/2)^2."""
    k = 0.3
    power = Rheology(mu_s=0.4, mu_2=1.0, I0=1.0, phi_max=0.6, phi_min=0.5,
                     F_source="phit", G_source="mu_s * phit**0.3",
                     F_inverse_source="phi_max - (phi_max - phi_min) * I")
    I = np.logspace(-4, 0.5, 50)
    np.testing.assert_allclose(friction_exponent(power, I), k, atol=1e-11)
    mu = 0.4 * I**k
    np.testing.assert_allclose(barker_gray(power, I), 4 * k**2 - 4 * k + mu**2 * (1 - k / 2) ** 2,
                               atol=1e-11)


def test_rate_independent_limits_are_ill_posed():
    """nu -> 0+ at small and large I: C -> mu_s^2 and mu_2^2 (> 0), approached from below."""
    rheology = jop()
    small, large = np.array([1e-9, 1e-6]), np.array([1e6, 1e9])
    assert np.all(friction_exponent(rheology, small) > 0)
    assert np.all(friction_exponent(rheology, large) > 0)
    C_small, C_large = barker_gray(rheology, small), barker_gray(rheology, large)
    assert np.all((0 < C_small) & (C_small < MU_S**2))
    assert np.all((0 < C_large) & (C_large < MU_2**2))
    assert C_small[0] == pytest.approx(MU_S**2, rel=1e-6)
    assert C_large[-1] == pytest.approx(MU_2**2, rel=1e-6)


def test_jop_parameters_are_well_posed_in_one_intermediate_range():
    """Ill-posed at small I (below ~2e-2) and large I (above ~0.85), Barker et al. (2015)."""
    intervals = well_posed_intervals(jop())
    assert len(intervals) == 1
    low, high = intervals[0]
    assert low == pytest.approx(brentq(jop_C, 1e-6, I0, xtol=1e-16), rel=1e-9)
    assert high == pytest.approx(brentq(jop_C, I0, 100.0, xtol=1e-16), rel=1e-9)
    assert 1e-3 < low < 1e-1 and 0.5 < high < 2.0
    assert low == pytest.approx(0.019350, rel=1e-4) and high == pytest.approx(0.85227, rel=1e-4)
    assert jop_C(0.9 * low) > 0 > jop_C(1.1 * low) and jop_C(0.9 * high) < 0 < jop_C(1.1 * high)


def test_ufl_expression_matches_numpy():
    """ufl.diff on a ufl.variable gives the same C (evaluated by UFL itself, no compilation)."""
    import basix.ufl
    import ufl

    domain = ufl.Mesh(basix.ufl.element("Lagrange", "triangle", 1, shape=(2,)))
    x = ufl.SpatialCoordinate(domain)
    C = barker_gray_ufl(jop(), x[0] ** 2)
    for I in (1e-4, 0.02, 0.3, 1.5):
        assert C((math.sqrt(I), 0.0)) == pytest.approx(jop_C(I), abs=1e-12)


def test_ill_posed_fraction_counts_the_sheared_region_only():
    I = np.array([0.0, 1e-3, 0.1, 0.5, 2.0])       # jammed, ill, well, well, ill
    weights = np.array([5.0, 1.0, 2.0, 3.0, 4.0])
    assert ill_posed_fraction(jop(), I, weights) == pytest.approx(5.0 / 10.0)
    assert ill_posed_fraction(jop(), I) == pytest.approx(2.0 / 4.0)
    assert math.isnan(ill_posed_fraction(jop(), np.zeros(3)))
