"""The 1D chute references against the paper's closed form and against themselves."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss

from solver.reference import (
    exact_chute,
    quasistatic_chute,
    regularised_chute,
    threshold_mass_flow_rate,
)

from conftest import jop

CHUTE = {"grain_diameter": 1e-3, "grain_density": 2500.0, "gravity": 9.81, "half_width": 0.025}
TAN25 = math.tan(math.radians(25.0))


def mass_flow_by_quadrature(ref, nodes: int = 120, profile=None) -> float:
    """2 rho_p int_0^b phi u dy by Gauss-Legendre on the plug and on the band separately
    (of ``profile``, a regularised chute, if given)."""
    x, w = leggauss(nodes)
    total = 0.0
    profile = profile or ref
    for a, b in ((0.0, ref.yield_distance), (ref.yield_distance, ref.half_width)):
        y = 0.5 * (b - a) * x + 0.5 * (a + b)
        total += 0.5 * (b - a) * np.sum(w * profile.solid_fraction(y) * profile.velocity(y))
    return 2 * ref.grain_density * total


def test_closed_form_band_width():
    """Quasistatic band width b (1 - mu_s/tan(delta)); phit vanishes exactly there."""
    rheology = jop()
    for degrees in (22.0, 25.0, 30.0):
        tan_delta = math.tan(math.radians(degrees))
        qs = quasistatic_chute(rheology, 0.025, tan_delta)
        expected = 0.025 * (1 - rheology.mu_s / tan_delta)
        assert qs.band_width == pytest.approx(expected, rel=1e-14)
        edge = 0.025 - expected
        assert qs.phit(edge * (1 - 1e-9)) == 0 and qs.phit(edge * (1 + 1e-6)) > 0


def test_closed_form_is_the_generic_quasistatic_solution():
    """phiprof/velprof equal G^-1((y/b) tan delta) integrated numerically (independent path)."""
    rheology = jop()
    qs = quasistatic_chute(rheology, 0.025, TAN25)
    y = np.linspace(0, 0.025, 2001)
    phit = (rheology.phi_max - rheology.G_inverse(y / 0.025 * TAN25)) / (
        rheology.phi_max - rheology.phi_min
    )
    np.testing.assert_allclose(qs.phit(y), phit, atol=1e-12)
    F = phit  # F = phit for the preset
    tail = np.concatenate([np.cumsum(((F[1:] + F[:-1]) / 2 * np.diff(y))[::-1])[::-1], [0.0]])
    np.testing.assert_allclose(qs.scaled_velocity(y), tail / tail[0], atol=1e-6)


@pytest.mark.parametrize("degrees", [23.0, 25.0, 29.0])
def test_exact_tends_to_closed_form(degrees):
    """As phi_max - phi_min -> 0, phi ~ phi_ave and the exact solution -> the closed form."""
    tan_delta = math.tan(math.radians(degrees))
    y = np.linspace(0, 0.025, 401)
    errors = []
    for spread in (1e-1, 1e-2, 1e-3):
        rheology = jop(phi_max=0.6, phi_min=0.6 - spread)
        ref = exact_chute(rheology, tan_delta=tan_delta, mass_flow_rate=100.0, **CHUTE)
        assert ref.branch == "slip"
        qs = quasistatic_chute(rheology, 0.025, tan_delta)
        phit = (rheology.phi_max - ref.solid_fraction(y)) / spread
        errors.append(
            max(
                np.max(np.abs(ref.scaled_velocity(y) - qs.scaled_velocity(y))),
                np.max(np.abs(phit - qs.phit(y))),
            )
        )
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 5e-4
    assert errors[0] / errors[2] > 50  # first order in phi_max - phi_min


def test_exact_satisfies_its_equations():
    """G(phi(y)) = tan(delta) int_0^y phi / int_0^b phi (gtrue) and p from (presb)."""
    rheology = jop(phi_min=0.3)  # strongly varying phi
    ref = exact_chute(rheology, tan_delta=TAN25, mass_flow_rate=20.0, **CHUTE)
    y = np.linspace(0, 0.025, 20001)
    phi = ref.solid_fraction(y)
    cumulative = np.concatenate([[0.0], np.cumsum((phi[1:] + phi[:-1]) / 2 * np.diff(y))])
    friction = ref.friction(y)
    np.testing.assert_allclose(friction, TAN25 * cumulative / cumulative[-1], atol=1e-7)
    sheared = y > ref.yield_distance
    np.testing.assert_allclose(rheology.G(phi[sheared]), friction[sheared], atol=1e-12)
    assert np.all(phi[~sheared] == rheology.phi_max)
    assert ref.pressure == pytest.approx(2500 * 9.81 * cumulative[-1] / TAN25, rel=1e-8)
    # EoS: |du/dy| = sqrt(p/rho_p) F(phi)/d
    u = ref.velocity(y)
    smooth = (np.abs(y - ref.yield_distance) > 3e-6) & (y < y[-2])
    np.testing.assert_allclose(
        -np.gradient(u, y)[smooth], ref.shear_rate(y)[smooth], rtol=1e-5, atol=1e-6
    )


def test_slip_branch_profiles_do_not_depend_on_flow_rate():
    rheology = jop()
    y = np.linspace(0, 0.025, 301)
    refs = [
        exact_chute(rheology, tan_delta=TAN25, mass_flow_rate=m, **CHUTE)
        for m in (12.0, 20.0, 60.0)
    ]
    assert all(r.branch == "slip" for r in refs)
    for r in refs[1:]:
        np.testing.assert_allclose(r.scaled_velocity(y), refs[0].scaled_velocity(y), atol=1e-13)
        np.testing.assert_allclose(r.solid_fraction(y), refs[0].solid_fraction(y), atol=1e-14)
    assert refs[0].slip_velocity < refs[1].slip_velocity < refs[2].slip_velocity


@pytest.mark.parametrize(
    "mdot,tan_delta,wall",
    [
        (20.0, TAN25, "coulomb"),
        (60.0, 0.55, "coulomb"),
        (4.0, TAN25, "coulomb"),
        (20.0, None, "no-slip"),
    ],
)
def test_mass_flow_recomputed_from_profile(mdot, tan_delta, wall):
    ref = exact_chute(jop(), tan_delta=tan_delta, mass_flow_rate=mdot, **CHUTE)
    assert mass_flow_by_quadrature(ref) == pytest.approx(mdot, rel=1e-10)


def test_branches_meet_continuously_at_threshold():
    rheology = jop()
    threshold = threshold_mass_flow_rate(rheology, tan_delta=TAN25, **CHUTE)
    above = exact_chute(rheology, tan_delta=TAN25, mass_flow_rate=threshold * (1 + 1e-8), **CHUTE)
    below = exact_chute(rheology, tan_delta=TAN25, mass_flow_rate=threshold * (1 - 1e-8), **CHUTE)
    assert (above.branch, below.branch) == ("slip", "stuck")
    assert above.slip_velocity == pytest.approx(0.0, abs=1e-8 * above.velocity(0.0))
    assert below.wall_friction == pytest.approx(TAN25, rel=1e-7)
    assert below.pressure == pytest.approx(above.pressure, rel=1e-7)
    y = np.linspace(0, 0.025, 101)
    np.testing.assert_allclose(below.velocity(y), above.velocity(y), rtol=1e-6, atol=1e-8)


def test_stuck_branch_wall_friction_below_coulomb_and_band_narrows():
    rheology = jop()
    threshold = threshold_mass_flow_rate(rheology, tan_delta=TAN25, **CHUTE)
    refs = [
        exact_chute(rheology, tan_delta=TAN25, mass_flow_rate=f * threshold, **CHUTE)
        for f in (0.2, 0.5, 0.9)
    ]
    assert all(r.branch == "stuck" and r.slip_velocity == 0 for r in refs)
    frictions = [r.wall_friction for r in refs]
    bands = [r.band_width for r in refs]
    assert rheology.mu_s < frictions[0] < frictions[1] < frictions[2] < TAN25
    assert bands[0] < bands[1] < bands[2]
    assert abs(refs[0].velocity(0.025)) < 1e-14


def test_sliding_plug_below_mu_s():
    """tan(delta) <= mu_s: no sheared zone, the material slides at the mean velocity."""
    rheology = jop()
    ref = exact_chute(rheology, tan_delta=0.9 * rheology.mu_s, mass_flow_rate=20.0, **CHUTE)
    assert ref.band_width == 0.0
    np.testing.assert_allclose(
        ref.velocity(np.linspace(0, 0.025, 5)), 20.0 / (2 * 2500 * 0.6 * 0.025)
    )


def _regularised(ref, eps_hat: float):
    """The regularised chute at eps_hat (eps_u_hat = 10 eps_hat, the defaults' ratio)."""
    g, d = CHUTE["gravity"], CHUTE["grain_diameter"]
    return regularised_chute(
        ref,
        eps=eps_hat * math.sqrt(g / d),
        eps_u=10 * eps_hat * math.sqrt(g * d),
        pressure_floor=1e-2 * CHUTE["grain_density"] * g * d,
        inertial_number_cap=1.5,
    )


@pytest.mark.parametrize("factor", [2.0, 0.5])  # slip and stuck branches
def test_regularised_chute_tends_to_exact(factor):
    """As eps -> 0 the regularised chute tends to the exact one, linearly in eps; its flow
    rate (by independent Gauss quadrature) is the imposed one at every eps; the jammed
    core creeps by u(0) - u(y_s) -> eps y_s (closed form of int eps r/sqrt(1 - r^2) with
    r = y/y_s, the stress ratio in a core of uniform phi)."""
    rheology = jop()
    threshold = threshold_mass_flow_rate(rheology, tan_delta=TAN25, **CHUTE)
    ref = exact_chute(rheology, tan_delta=TAN25, mass_flow_rate=factor * threshold, **CHUTE)
    y = np.linspace(0, 0.025, 2001)
    u_scale = float(ref.velocity(0.0))
    errors = []
    for eps_hat in (1e-5, 1e-6):
        reg = _regularised(ref, eps_hat)
        errors.append(np.max(np.abs(reg.velocity(y) - ref.velocity(y))) / u_scale)
        assert mass_flow_by_quadrature(ref, 200, reg) == pytest.approx(ref.mass_flow_rate, rel=1e-8)
        assert reg.pressure == pytest.approx(ref.pressure, rel=10 * eps_hat)
        eps = eps_hat * math.sqrt(CHUTE["gravity"] / CHUTE["grain_diameter"])
        creep = reg.velocity(0.0) - reg.velocity(ref.yield_distance)
        assert creep == pytest.approx(eps * ref.yield_distance, rel=0.05)
        if ref.branch == "stuck":  # the wall creeps at ~eps_u instead of sticking
            assert 0 < reg.slip_velocity < 10 * (10 * eps_hat * math.sqrt(9.81e-3))
        else:
            assert reg.slip_velocity == pytest.approx(ref.slip_velocity, rel=10 * eps_hat)
    assert errors[-1] < 1e-4
    assert 7 < errors[0] / errors[1] < 13  # first order in eps
