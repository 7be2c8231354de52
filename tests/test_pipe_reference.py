"""The 1D pipe reference against balances, closed forms and an independent ODE solver."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from solver.pipe_reference import (
    PipeReference,
    exact_pipe,
    pipe_no_slip_capacity,
    pipe_threshold_mass_flow_rate,
    quasistatic_pipe,
    regularised_pipe,
)
from solver.rheology import Rheology, RheologyError

from conftest import JOP, jop

PIPE = {"grain_diameter": 1e-3, "grain_density": 2500.0, "gravity": 9.81, "radius": 0.025}
R, RHO, G = PIPE["radius"], PIPE["grain_density"], PIPE["gravity"]
TAN25 = math.tan(math.radians(25.0))


def gauss(f, a: float, b: float, nodes: int = 80) -> float:
    """int_a^b f by Gauss-Legendre."""
    x, w = leggauss(nodes)
    return 0.5 * (b - a) * float(np.sum(w * f(0.5 * (b - a) * x + 0.5 * (a + b))))


def split_integral(ref: PipeReference, f, upper: float) -> float:
    """int_0^upper f dr, split at the yield radius (phi and u' have a kink there)."""
    edge = min(ref.yield_radius, upper)
    return gauss(f, 0.0, edge) + (gauss(f, edge, upper) if upper > edge else 0.0)


def mass_flow_by_quadrature(ref: PipeReference) -> float:
    """2 pi rho_p int_0^R phi u r dr, eq. (tomare) for the whole circle."""
    return 2 * math.pi * RHO * split_integral(
        ref, lambda r: ref.solid_fraction(r) * ref.velocity(r) * r, R)


def linear_rheology() -> Rheology:
    """G linear in phi: phi(s) = a - b s makes d(x s)/dx = phi(s) x a linear ODE."""
    return Rheology(mu_s=JOP["mu_s"], mu_2=JOP["mu_2"], I0=JOP["I0"], phi_max=0.6,
                    phi_min=0.5, G_source="mu_s + (mu_2 - mu_s) * phit")


def linear_closed_form(rheology: Rheology, x: np.ndarray) -> np.ndarray:
    """s(x) of the linear ODE s' + (b + 1/x) s = a, s(x_s) = mu_s, x_s = 2 mu_s/phi_max:
    x e^(bx) s = mu_s x_s e^(b x_s) + a [e^(bz) (z/b - 1/b^2)]_{x_s}^x."""
    k = (rheology.mu_2 - rheology.mu_s) / (rheology.phi_max - rheology.phi_min)
    a, b = rheology.phi_max + rheology.mu_s / k, 1 / k
    x_s = 2 * rheology.mu_s / rheology.phi_max

    def E(z):
        return np.exp(b * z) * (z / b - 1 / b**2)

    return (rheology.mu_s * x_s * np.exp(b * x_s) + a * (E(x) - E(x_s))) / (x * np.exp(b * x))


@pytest.mark.parametrize("degrees", [25.0, 40.0])
def test_linear_rheology_matches_its_closed_form(degrees):
    """Wall radius x_w = rho_p g R/p and s(r) against the closed form, to round-off."""
    rheology, tan_delta = linear_rheology(), math.tan(math.radians(degrees))
    ref = exact_pipe(rheology, tan_delta=tan_delta, mass_flow_rate=20.0, **PIPE)
    assert ref.branch == "slip"
    x_w = brentq(lambda x: linear_closed_form(rheology, x) - tan_delta, 1.3, 10.0, xtol=1e-15)
    assert ref.pressure == pytest.approx(RHO * G * R / x_w, rel=1e-13)
    r = np.linspace(ref.yield_radius, R, 501)
    np.testing.assert_allclose(ref.friction(r), linear_closed_form(rheology, x_w * r / R),
                               rtol=0, atol=4e-15)


@pytest.mark.parametrize("tan_delta,factor", [(TAN25, 3.0), (TAN25, 0.4),
                                              (math.tan(math.radians(30.0)), 2.0)])
def test_force_balance_residual(tan_delta, factor):
    """p r G(phi(r)) = rho_p g int_0^r phi r' dr' (chute3 in the pipe), G(phi(R)) = G_w,
    G_w = tan(delta) when slipping; strongly varying phi (phi_min = 0.3)."""
    rheology = jop(phi_min=0.3)
    threshold = pipe_threshold_mass_flow_rate(rheology, tan_delta=tan_delta, **PIPE)
    ref = exact_pipe(rheology, tan_delta=tan_delta, mass_flow_rate=factor * threshold, **PIPE)
    assert ref.branch == ("slip" if factor > 1 else "stuck")
    for r in np.linspace(1e-4, R, 23):
        weight = RHO * G * split_integral(ref, lambda q: ref.solid_fraction(q) * q, r)
        assert ref.pressure * r * float(ref.friction(r)) == pytest.approx(weight, rel=1e-13)
    s_wall = float(ref.friction(R))
    assert s_wall == pytest.approx(ref.wall_friction, rel=1e-15)
    assert (s_wall == pytest.approx(tan_delta, rel=1e-15)) == (factor > 1)
    sheared = np.linspace(ref.yield_radius, R, 200)[1:]
    np.testing.assert_allclose(rheology.G(ref.solid_fraction(sheared)), ref.friction(sheared),
                               rtol=1e-14)


@pytest.mark.parametrize("factor", [3.0, 0.4])
def test_eos_residual(factor):
    """u(r) - u(R) = int_r^R |u'| with d |u'| = sqrt(p/rho_p) F(phi) (EoS); u(R) = u_slip."""
    rheology = jop(phi_min=0.3)
    threshold = pipe_threshold_mass_flow_rate(rheology, tan_delta=TAN25, **PIPE)
    ref = exact_pipe(rheology, tan_delta=TAN25, mass_flow_rate=factor * threshold, **PIPE)
    rate = math.sqrt(ref.pressure / RHO) / PIPE["grain_diameter"]
    u_wall = float(ref.velocity(R))
    assert u_wall == pytest.approx(ref.slip_velocity, abs=1e-15)
    for r in np.linspace(0.0, R, 17):
        lo = max(r, ref.yield_radius)
        drop = gauss(lambda q: rate * rheology.F(ref.solid_fraction(q)), lo, R) if lo < R else 0
        assert float(ref.velocity(r)) - u_wall == pytest.approx(drop, rel=1e-12, abs=1e-16)
    np.testing.assert_allclose(ref.shear_rate(np.linspace(0, ref.yield_radius, 5)), 0.0)


def test_profile_against_an_independent_ode_solver():
    """s(r) from DOP853 (rtol 1e-13) on d(r s)/dr = (rho_p g/p) phi(s) r from the yield
    radius, at the reference's pressure: it reaches tan(delta) at r = R."""
    rheology = jop(phi_min=0.3)
    ref = exact_pipe(rheology, tan_delta=TAN25, mass_flow_rate=1.0, **PIPE)
    lam = RHO * G / ref.pressure

    def rhs(r, s):
        return [lam * rheology.G_inverse(s[0], tol=0.0)[0] - s[0] / r]

    sol = solve_ivp(rhs, (ref.yield_radius, R), [rheology.G_jammed], method="DOP853",
                    rtol=1e-13, atol=1e-16, dense_output=True)
    r = np.linspace(ref.yield_radius, R, 301)
    np.testing.assert_allclose(sol.sol(r)[0], ref.friction(r), rtol=0, atol=1e-12)
    assert sol.y[0, -1] == pytest.approx(TAN25, abs=1e-12)


@pytest.mark.parametrize("mdot,tan_delta,phi_min", [
    (1.0, TAN25, 0.5), (0.1, TAN25, 0.5), (1.0, TAN25, 0.3),
    (2.0, math.tan(math.radians(30.0)), 0.5), (1.0, None, 0.5), (1.0, None, 0.3)])
def test_mass_flow_rate_reproduced(mdot, tan_delta, phi_min):
    """2 pi rho_p int phi u r dr (tomare, pipe) recomputed by Gauss quadrature."""
    ref = exact_pipe(jop(phi_min=phi_min), tan_delta=tan_delta, mass_flow_rate=mdot, **PIPE)
    assert ref.branch == ("stuck" if tan_delta is None or mdot < 0.2 else "slip")
    assert mass_flow_by_quadrature(ref) == pytest.approx(mdot, rel=1e-12)
    assert ref.mean_solid_fraction == pytest.approx(
        2 / R**2 * split_integral(ref, lambda r: ref.solid_fraction(r) * r, R), rel=1e-13)


def test_branches_meet_continuously_at_threshold():
    rheology = jop()
    threshold = pipe_threshold_mass_flow_rate(rheology, tan_delta=TAN25, **PIPE)
    above = exact_pipe(rheology, tan_delta=TAN25, mass_flow_rate=threshold * (1 + 1e-8), **PIPE)
    below = exact_pipe(rheology, tan_delta=TAN25, mass_flow_rate=threshold * (1 - 1e-8), **PIPE)
    assert (above.branch, below.branch) == ("slip", "stuck")
    assert above.slip_velocity == pytest.approx(0.0, abs=1e-7 * above.velocity(0.0))
    assert below.wall_friction == pytest.approx(TAN25, rel=1e-7)
    assert below.pressure == pytest.approx(above.pressure, rel=1e-7)
    r = np.linspace(0, R, 101)
    np.testing.assert_allclose(below.velocity(r), above.velocity(r), rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(below.solid_fraction(r), above.solid_fraction(r), atol=1e-8)


def test_stuck_band_narrows_with_flow_rate():
    """Below the threshold: u_slip = 0, mu_s < G_w < tan(delta), all growing with Mdot."""
    rheology = jop()
    threshold = pipe_threshold_mass_flow_rate(rheology, tan_delta=TAN25, **PIPE)
    refs = [exact_pipe(rheology, tan_delta=TAN25, mass_flow_rate=f * threshold, **PIPE)
            for f in (0.1, 0.4, 0.8)]
    assert all(r.branch == "stuck" and r.slip_velocity == 0 for r in refs)
    frictions = [r.wall_friction for r in refs]
    bands = [r.band_width for r in refs]
    assert rheology.mu_s < frictions[0] < frictions[1] < frictions[2] < TAN25
    assert 0 < bands[0] < bands[1] < bands[2]
    assert abs(float(refs[0].velocity(R))) < 1e-15
    assert [r.pressure for r in refs] == sorted((r.pressure for r in refs), reverse=True)


def test_slip_profiles_do_not_depend_on_flow_rate():
    rheology = jop()
    r = np.linspace(0, R, 301)
    refs = [exact_pipe(rheology, tan_delta=TAN25, mass_flow_rate=m, **PIPE)
            for m in (0.4, 1.0, 5.0)]
    assert all(ref.branch == "slip" for ref in refs)
    for ref in refs[1:]:
        np.testing.assert_allclose(ref.scaled_velocity(r), refs[0].scaled_velocity(r), atol=1e-13)
        np.testing.assert_allclose(ref.solid_fraction(r), refs[0].solid_fraction(r), atol=1e-15)
        assert ref.pressure == refs[0].pressure
    assert refs[0].slip_velocity < refs[1].slip_velocity < refs[2].slip_velocity


def test_closed_form_band_width():
    """Quasistatic band R (1 - mu_s/tan(delta)); phit vanishes exactly at its edge."""
    rheology = jop()
    for degrees in (22.0, 25.0, 28.0):
        tan_delta = math.tan(math.radians(degrees))
        qs = quasistatic_pipe(rheology, R, tan_delta)
        expected = R * (1 - rheology.mu_s / tan_delta)
        assert qs.band_width == pytest.approx(expected, rel=1e-14)
        edge = R - expected
        assert qs.phit(edge * (1 - 1e-9)) == 0 and qs.phit(edge * (1 + 1e-6)) > 0


@pytest.mark.parametrize("degrees", [22.0, 25.0, 28.0])
def test_exact_tends_to_closed_form(degrees):
    """As phi_max - phi_min -> 0, phi ~ phi_ave: the exact pipe's scaled velocity, phit
    and band width tend to the closed form's, and p to rho_p phi_max g R/(2 tan delta)."""
    tan_delta = math.tan(math.radians(degrees))
    r = np.linspace(0, R, 401)
    errors, band_errors = [], []
    for spread in (1e-1, 1e-2, 1e-3):
        rheology = jop(phi_max=0.6, phi_min=0.6 - spread)
        ref = exact_pipe(rheology, tan_delta=tan_delta, mass_flow_rate=2.0, **PIPE)
        assert ref.branch == "slip"
        qs = quasistatic_pipe(rheology, R, tan_delta)
        phit = (rheology.phi_max - ref.solid_fraction(r)) / spread
        errors.append(max(np.max(np.abs(ref.scaled_velocity(r) - qs.scaled_velocity(r))),
                          np.max(np.abs(phit - qs.phit(r)))))
        band_errors.append(abs(ref.band_width - qs.band_width) / qs.band_width)
        quasistatic_p = RHO * rheology.phi_max * G * R / (2 * tan_delta)
        assert ref.pressure == pytest.approx(quasistatic_p, rel=2 * spread)
    assert errors[0] > errors[1] > errors[2] and band_errors[0] > band_errors[1] > band_errors[2]
    assert errors[2] < 5e-4 and band_errors[2] < 1e-3
    assert errors[0] / errors[2] > 50     # first order in phi_max - phi_min


def test_sliding_plug_below_mu_s():
    """tan(delta) <= mu_s: no sheared zone; the jammed pipe slides at
    Mdot/(pi rho_p phi_max R^2) under p = rho_p g phi_max R/(2 tan delta)."""
    rheology = jop()
    tan_delta = 0.9 * rheology.mu_s
    ref = exact_pipe(rheology, tan_delta=tan_delta, mass_flow_rate=1.0, **PIPE)
    assert ref.band_width == 0.0 and ref.branch == "slip"
    np.testing.assert_allclose(ref.velocity(np.linspace(0, R, 5)),
                               1.0 / (math.pi * RHO * rheology.phi_max * R**2), rtol=1e-15)
    p_plug = RHO * G * rheology.phi_max * R / (2 * tan_delta)
    assert ref.pressure == pytest.approx(p_plug, rel=1e-15)
    assert pipe_threshold_mass_flow_rate(rheology, tan_delta=tan_delta, **PIPE) == 0.0


def test_no_slip_capacity_is_the_largest_stuck_flow_rate():
    """A no-slip pipe carries up to its capacity and refuses more; wall states on either side
    of the capacity's wall friction carry less (flow rates recomputed by quadrature)."""
    rheology = jop()
    capacity = pipe_no_slip_capacity(rheology, **PIPE)
    near = exact_pipe(rheology, tan_delta=None, mass_flow_rate=0.999 * capacity, **PIPE)
    with pytest.raises(RheologyError, match="cannot carry"):
        exact_pipe(rheology, tan_delta=None, mass_flow_rate=1.001 * capacity, **PIPE)
    peak = exact_pipe(rheology, tan_delta=None, mass_flow_rate=capacity * (1 - 1e-12), **PIPE)
    t_peak = math.log(peak.scaled_wall_radius)
    for offset in (-0.05, 0.05):          # in ln(x_w) = ln(rho_p g R / p)
        wall = float(peak.profile.friction(t_peak + offset))
        other = PipeReference(rheology, **PIPE, tan_delta=None, mass_flow_rate=0.0,
                              wall_friction=wall, branch="stuck", profile=peak.profile)
        assert mass_flow_by_quadrature(other) < 0.9999 * capacity
    assert near.wall_friction < peak.wall_friction < rheology.G(1e-3)
    assert mass_flow_by_quadrature(peak) == pytest.approx(capacity, rel=1e-10)


@pytest.mark.parametrize("factor", [2.0, 0.5])       # slip and stuck branches
def test_regularised_pipe_tends_to_exact(factor):
    """The regularised pipe (the 2D solver's law in the fully developed pipe, its initial
    guess) tends to the exact one linearly in eps (eps_u = 10 eps, the defaults' ratio);
    its flow rate, by Gauss quadrature of 2 pi rho_p int phi u r dr on core and band, is the
    imposed one at every eps; its jammed core creeps by u(0) - u(r_s) -> eps r_s (the
    stress ratio grows linearly in r in a core of uniform phi, as in the slot)."""
    rheology = jop()
    threshold = pipe_threshold_mass_flow_rate(rheology, tan_delta=TAN25, **PIPE)
    ref = exact_pipe(rheology, tan_delta=TAN25, mass_flow_rate=factor * threshold, **PIPE)
    r = np.linspace(0.0, R, 2001)
    errors = []
    for eps_hat in (1e-5, 1e-6):
        eps = eps_hat * math.sqrt(G / PIPE["grain_diameter"])
        reg = regularised_pipe(ref, eps=eps, eps_u=10 * eps_hat * math.sqrt(G * 1e-3),
                               pressure_floor=1e-2 * RHO * G * 1e-3, inertial_number_cap=1.5)
        errors.append(np.max(np.abs(reg.velocity(r) - ref.velocity(r))) / ref.velocity(0.0))
        flow = 2 * math.pi * RHO * split_integral(
            ref, lambda x: reg.solid_fraction(x) * reg.velocity(x) * x, R)
        assert flow == pytest.approx(ref.mass_flow_rate, rel=1e-8)
        assert reg.pressure == pytest.approx(ref.pressure, rel=10 * eps_hat)
        creep = reg.velocity(0.0) - reg.velocity(ref.yield_radius)
        assert creep == pytest.approx(eps * ref.yield_radius, rel=0.05)
        if ref.branch == "stuck":       # the wall creeps at ~eps_u instead of sticking
            assert 0 < reg.slip_velocity < 100 * eps_hat * math.sqrt(G * 1e-3)
        else:
            assert reg.slip_velocity == pytest.approx(ref.slip_velocity, rel=10 * eps_hat)
    assert errors[-1] < 1e-4
    assert 7 < errors[0] / errors[1] < 13              # first order in eps
