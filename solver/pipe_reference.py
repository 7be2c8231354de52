"""1D reference for the fully developed vertical pipe (DESIGN.md §3 axisymmetric, §4).

A round pipe of radius R, r the distance from the axis, no swirl, downward speed u(r).
The paper's chute analysis (§3, eqs. chute2-tosorela) in cylindrical coordinates, derived
in docs/axisymmetric/pipe_1d.md: p is uniform, and the axial balance
(1/r) d(r tau)/dr = rho_p phi g with tau = p G(phi) (eta2) gives

    p r G(phi(r)) = rho_p g int_0^r phi r' dr'                          (chute3, pipe)
    p             = rho_p g int_0^R phi r dr / (R G_w)                  (presb, pipe)
    u(r)          = u_slip + sqrt(p/rho_p)/d int_r^R F(phi) dr'          (chute4)
    2 pi rho_p int_0^R phi u r dr = Mdot  [kg/s]                        (tomare, pipe)

with G_w = tan(delta) while the Coulomb wall (culomb) slips. In x = lambda r,
lambda = rho_p g / p, the friction s = G(phi) obeys d(x s)/dx = phi(s) x, phi(s) = G^-1(s):
a jammed core s = phi_max x / 2 up to x_s = 2 G_jammed / phi_max, then

    ds/dt = e^t phi(s) - s,   t = ln x,   s(ln x_s) = G_jammed,

which, unlike the planar ds/dx = phi(s), is not separable. Its solution does not involve
p, R or the flow rate: one ``PipeProfile`` per rheology serves every pipe, the wall sitting
where s = G_w (x_w = lambda R). It is solved by Newton's method on a Chebyshev collocation
(integral form) from a Radau guess, to ~1e-15; velocity and flux are Chebyshev quadratures.

Below the flow rate at which u_slip reaches 0 (``pipe_threshold_mass_flow_rate``) the
wall sticks: u_slip = 0 and x_w (so G_w < tan delta) is what the flow rate fixes, the band
narrowing with Mdot ("stuck"). A no-slip wall (tan_delta None) is that branch at every
flow rate, up to the largest flow rate a no-slip pipe carries (``PipeProfile.peak``).

``quasistatic_pipe`` is the closed form (gapprox) G ~ (r/R) tan(delta), i.e. the planar
(phiprof), (velprof) with y -> r, b -> R.

``regularised_pipe`` is the same pipe for the regularised model that the 2D solver
discretises in (r, z) (``solver.regularization``, as ``solver.reference.regularised_chute``
for the slot): the initial guess that lets Newton start at the final eps.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np
from numpy.polynomial import Chebyshev
from numpy.polynomial.chebyshev import chebint, chebpts1, chebvander
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from solver.reference import (
    ChuteReference,
    FrictionProfiles,
    QuasistaticChute,
    RegularisedChute,
    RegularisedChuteProblem,
    adaptive_chebyshev,
    chebyshev_interpolant,
    check_wall,
    largest_friction,
    quasistatic_chute,
    solve_regularised,
)
from solver.regularization import RegularisedLaw
from solver.rheology import Rheology, RheologyError

_MARGIN = 0.1               # the profile runs this far in ln(lambda r) past the last wall needed
_LN_RANGE = 40.0            # largest ln(x_w / x_s) searched
_FLUX_EXPONENT = 3.5        # stuck flow rate ~ x_w^-3.5 K(x_w): its maximum (no-slip)
_MAX_COLLOCATION_DEGREE = 512
_NEWTON_STEPS = 30


def _phi(rheology: Rheology, s: np.ndarray) -> np.ndarray:
    """phi = G^-1(s) to the last bit (bisection run to its end); phi_max for s <= G_jammed."""
    return rheology.G_inverse(np.maximum(s, rheology.G_jammed), tol=0.0)


def _dphi_ds(rheology: Rheology, phi: np.ndarray) -> np.ndarray:
    """1/G'(phi) by a one-sided difference (Newton's Jacobian only)."""
    h = 1e-7 * rheology.phi_max
    return h / (rheology.G(phi) - rheology.G(phi - h))


def _collocation(n: int, span: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Chebyshev points of the first kind on ``span``, the values-to-coefficients matrix
    and the matrix taking values to int_{span[0]}^{t_i} of their interpolant."""
    z = chebpts1(n)
    to_coef = np.linalg.inv(chebvander(z, n - 1))
    half = 0.5 * (span[1] - span[0])
    integral = chebvander(z, n) @ chebint(np.eye(n), lbnd=-1, scl=half) @ to_coef
    return span[0] + half * (z + 1), to_coef, integral


def _newton_collocation(rheology: Rheology, span: tuple[float, float], degree: int,
                        guess: Callable[[np.ndarray], np.ndarray]) -> Chebyshev:
    """s(t) of degree ``degree`` solving s = G_j + int (e^t phi(s) - s) dt at the nodes.

    Newton's method from ``guess``; stops once a step is below 1e-13 of s (quadratic
    convergence puts the next one at round-off). Raises RheologyError if it does not.
    """
    t, to_coef, integral = _collocation(degree + 1, span)
    x, s = np.exp(t), guess(t)
    G_j = rheology.G_jammed
    for _ in range(_NEWTON_STEPS):
        phi = _phi(rheology, s)
        residual = s - G_j - integral @ (x * phi - s)
        jacobian = np.eye(len(t)) - integral * (x * _dphi_ds(rheology, phi) - 1.0)
        step = np.linalg.solve(jacobian, residual)
        s = s - step
        if np.max(np.abs(step)) < 1e-13 * np.max(np.abs(s)):
            return Chebyshev(to_coef @ s, domain=span)
    raise RheologyError("pipe reference: Newton's method on the friction profile did not converge")


def _radau_guess(rheology: Rheology, top: float | None
                 ) -> tuple[Callable[[np.ndarray], np.ndarray], tuple[float, float]]:
    """A rough s(t) (Radau, rtol 1e-7) and the span [t_s, t_end + margin] it must cover:
    t_end where s = top, or for a no-slip wall (top None) the maximum of the stuck flow
    rate, x^2 s F(phi) = 3.5 int x s F dx. phi(s) from a Chebyshev interpolant here."""
    G_j, phi_max = rheology.G_jammed, rheology.phi_max
    phi = chebyshev_interpolant(lambda s: rheology.G_inverse(s), (G_j, largest_friction(rheology)))

    def rhs(t: float, y: np.ndarray) -> list[float]:
        x, p = math.exp(t), float(phi(max(y[0], G_j)))
        return [x * p - y[0], x * x * y[0] * float(rheology.F(p))]

    def end(t: float, y: np.ndarray) -> float:
        if top is not None:
            return y[0] - top
        return rhs(t, y)[1] - _FLUX_EXPONENT * y[1]

    end.terminal, end.direction = True, (1 if top is not None else -1)
    t_s = math.log(2 * G_j / phi_max)
    legs = [solve_ivp(rhs, (t_s, t_s + _LN_RANGE), [G_j, 0.0], method="Radau", rtol=1e-7,
                      atol=1e-12, events=end, dense_output=True)]
    if legs[0].status != 1:
        raise RheologyError("pipe reference: the wall friction is not reached by the profile")
    t_end = float(legs[0].t[-1])
    legs.append(solve_ivp(rhs, (t_end, t_end + _MARGIN), legs[0].y[:, -1], method="Radau",
                          rtol=1e-7, atol=1e-12, dense_output=True))

    def guess(t: np.ndarray) -> np.ndarray:
        return np.where(t <= t_end, legs[0].sol(np.minimum(t, t_end))[0],
                        legs[1].sol(np.maximum(t, t_end))[0])

    return guess, (t_s, t_end + _MARGIN)


@dataclass(frozen=True)
class PipeProfile:
    """The sheared profile of a rheology in any pipe, in t = ln(lambda r), lambda = rho_p g/p.

    friction s(t) = G(phi) (chute3, pipe); velocity_integral B(t) = int_{x_s}^x F(phi) dx'
    (chute4); flux_integral K(t) = int_{x_s}^x x' s F(phi) dx', so that
    int_0^R phi (u - u_slip) r dr = sqrt(p/rho_p)/d K(t_w)/lambda^3 (tomare, by parts).
    """

    rheology: Rheology
    friction: Chebyshev
    velocity_integral: Chebyshev
    flux_integral: Chebyshev

    @property
    def span(self) -> tuple[float, float]:
        return tuple(float(v) for v in self.friction.domain)

    def ln_radius(self, wall_friction: float) -> float:
        """t_w = ln x_w where s(t_w) = G_w (s increases with t)."""
        t_s, t_e = self.span
        if wall_friction <= self.rheology.G_jammed:
            return t_s
        if wall_friction > float(self.friction(t_e)):
            raise ValueError(f"wall friction {wall_friction} beyond this profile's range")
        return brentq(lambda t: float(self.friction(t)) - wall_friction, t_s, t_e,
                      xtol=1e-15, rtol=1e-15, maxiter=200)

    def flux_slope(self, t: float) -> float:
        """d ln(x^-3.5 K)/dt times K: > 0 below the no-slip flux maximum, < 0 above."""
        s = float(self.friction(t))
        F = float(self.rheology.F(_phi(self.rheology, np.array([s]))[0]))
        return math.exp(2 * t) * s * F - _FLUX_EXPONENT * float(self.flux_integral(t))

    @cached_property
    def peak(self) -> float:
        """t_w at which a stuck (no-slip) wall carries the most: beyond it, a lower
        pressure carries less, so the stuck branch is t_w in (t_s, peak]."""
        t_s, t_e = self.span
        return brentq(self.flux_slope, t_s + 1e-3 * (t_e - t_s), t_e, xtol=1e-14, rtol=1e-14)


@lru_cache(maxsize=32)
def pipe_profile(rheology: Rheology, top: float | None) -> PipeProfile:
    """The ``PipeProfile`` of a rheology, far enough for a wall friction ``top`` (tan delta)
    or, top None, for a no-slip wall (past the flow-rate maximum). Needs top > G_jammed."""
    guess, span = _radau_guess(rheology, top)
    friction = adaptive_chebyshev(lambda n: _newton_collocation(rheology, span, n, guess),
                                  _MAX_COLLOCATION_DEGREE)

    def F_of(t: np.ndarray) -> np.ndarray:
        return np.asarray(rheology.F(_phi(rheology, friction(t))), dtype=float)

    B = chebyshev_interpolant(lambda t: F_of(t) * np.exp(t), span).integ(lbnd=span[0])
    K = chebyshev_interpolant(lambda t: F_of(t) * friction(t) * np.exp(2 * t),
                              span).integ(lbnd=span[0])
    return PipeProfile(rheology, friction, B, K)


def _stuck_flow_rate(profile: PipeProfile | None, t_w: float, radius: float, gravity: float,
                     grain_diameter: float, grain_density: float) -> float:
    """2 pi rho_p int_0^R phi (u - u_slip) r dr for the wall at x_w = e^t_w = lambda R:
    2 pi rho_p sqrt(p/rho_p)/d K(t_w) (R/x_w)^3 with p = rho_p g R/x_w (presb, pipe)."""
    if profile is None:
        return 0.0
    x_w = math.exp(t_w)
    return (2 * math.pi * grain_density * math.sqrt(gravity * radius / x_w) / grain_diameter
            * float(profile.flux_integral(t_w)) * (radius / x_w) ** 3)


@dataclass(frozen=True)
class PipeReference(FrictionProfiles):
    """Exact 1D fully developed pipe; r is the distance from the axis, u(r) >= 0 downward.

    Built by ``exact_pipe``: ``profile`` is the rheology's ``PipeProfile`` (None when
    tan(delta) <= G_jammed and the whole section is jammed), ``wall_friction`` picks the
    wall on it.
    """

    rheology: Rheology
    grain_diameter: float
    grain_density: float
    gravity: float
    radius: float
    tan_delta: float | None
    mass_flow_rate: float    # kg/s, whole circle
    wall_friction: float     # G at the wall: tan(delta) in the slip branch
    branch: str              # "slip" or "stuck"
    profile: PipeProfile | None = field(repr=False, compare=False)   # None: jammed throughout

    @cached_property
    def scaled_wall_radius(self) -> float:
        """x_w = lambda R = rho_p g R / p: where s = G_w (2 G_w/phi_max if all is jammed)."""
        if self.profile is None or self.wall_friction <= self.rheology.G_jammed:
            return 2 * self.wall_friction / self.rheology.phi_max
        return math.exp(self.profile.ln_radius(self.wall_friction))

    @property
    def pressure(self) -> float:
        """p = rho_p g R / x_w, i.e. (presb, pipe) rho_p g int_0^R phi r dr / (R G_w)."""
        return self.grain_density * self.gravity * self.radius / self.scaled_wall_radius

    @property
    def integral_phi(self) -> float:
        """int_0^R phi r dr = R G_w / lambda (wall value of p r G = rho_p g int phi r)."""
        return self.radius**2 * self.wall_friction / self.scaled_wall_radius

    @property
    def mean_solid_fraction(self) -> float:
        """Cross-section average 2/R^2 int_0^R phi r dr."""
        return 2 * self.integral_phi / self.radius**2

    @property
    def yield_radius(self) -> float:
        """r_s: edge of the jammed core, where s = G_jammed (x_s = 2 G_jammed / phi_max)."""
        core = 2 * self.rheology.G_jammed / self.rheology.phi_max
        return min(self.radius, self.radius * core / self.scaled_wall_radius)

    @property
    def band_width(self) -> float:
        """Width of the sheared annulus at the wall, R - r_s."""
        return self.radius - self.yield_radius

    @property
    def half_width(self) -> float:
        """R = W/2: the distance from the axis to the wall, as the slot's b (the 2D
        solver's mesh and checks read both references through it)."""
        return self.radius

    @property
    def yield_distance(self) -> float:
        """r_s, as the slot's y_s."""
        return self.yield_radius

    @property
    def threshold_mass_flow_rate(self) -> float:
        """Mdot [kg/s] at which u_slip = 0 (``pipe_threshold_mass_flow_rate``)."""
        return pipe_threshold_mass_flow_rate(self.rheology, self.grain_diameter,
                                             self.grain_density, self.gravity, self.radius,
                                             self.tan_delta)

    @property
    def stuck_mass_flow_rate(self) -> float:
        """2 pi rho_p int_0^R phi (u - u_slip) r dr [kg/s]: the flow rate with u_slip = 0."""
        return _stuck_flow_rate(self.profile, math.log(self.scaled_wall_radius), self.radius,
                                self.gravity, self.grain_diameter, self.grain_density)

    @property
    def slip_velocity(self) -> float:
        """Eq. (tosorela), pipe: u_slip from the flow rate (0 on the stuck branch)."""
        if self.branch == "stuck":
            return 0.0
        return (self.mass_flow_rate - self.stuck_mass_flow_rate) / (
            2 * math.pi * self.grain_density * self.integral_phi)

    def friction(self, r: np.ndarray) -> np.ndarray:
        """s = G(phi(r)) = tau/p: phi_max x/2 in the core, the profile's s(ln x) beyond."""
        x = self.scaled_wall_radius * self._r(r) / self.radius
        core = self.rheology.phi_max * x / 2
        if self.profile is None:
            return core
        t_s = self.profile.span[0]
        return np.where(x <= math.exp(t_s), core,
                        self.profile.friction(np.log(np.maximum(x, math.exp(t_s)))))

    def velocity(self, r: np.ndarray) -> np.ndarray:
        """Downward speed u(r) >= 0, eq. (chute4): u_slip + sqrt(p/rho_p)/(d lambda) (B_w - B)."""
        r = self._r(r)
        if self.profile is None:
            return np.full_like(r, self.slip_velocity)
        B = self.profile.velocity_integral
        t = np.log(np.maximum(self.scaled_wall_radius * r / self.radius,
                              math.exp(self.profile.span[0])))
        scale = (math.sqrt(self.pressure / self.grain_density) / self.grain_diameter
                 * self.radius / self.scaled_wall_radius)
        return self.slip_velocity + scale * (float(B(math.log(self.scaled_wall_radius))) - B(t))

    def _r(self, r: np.ndarray) -> np.ndarray:
        r = np.abs(np.asarray(r, dtype=float))
        if np.any(r > self.radius * (1 + 1e-12)):
            raise ValueError(f"r must lie in [0, R = {self.radius}]")
        return np.minimum(r, self.radius)


SectionReference = ChuteReference | PipeReference
"""The exact 1D reference of a fully developed section: the slot's or the pipe's (both
read through ``half_width``, ``band_width``, ``velocity``, ``pressure``, ...)."""


def pipe_threshold_mass_flow_rate(rheology: Rheology, grain_diameter: float,
                                  grain_density: float, gravity: float, radius: float,
                                  tan_delta: float) -> float:
    """Mdot [kg/s] at which u_slip = 0: below it the Coulomb wall sticks (0 if
    tan(delta) <= G_jammed: the pipe then slides as a plug at every flow rate)."""
    check_wall(rheology, tan_delta, 0.0)
    if tan_delta <= rheology.G_jammed:
        return 0.0
    profile = pipe_profile(rheology, tan_delta)
    return _stuck_flow_rate(profile, profile.ln_radius(tan_delta), radius, gravity,
                            grain_diameter, grain_density)


def pipe_no_slip_capacity(rheology: Rheology, grain_diameter: float, grain_density: float,
                          gravity: float, radius: float) -> float:
    """The largest Mdot [kg/s] that a stuck (no-slip) wall carries: at the wall radius
    ``PipeProfile.peak``; a looser, lower-pressure wall state carries less."""
    profile = pipe_profile(rheology, None)
    return _stuck_flow_rate(profile, profile.peak, radius, gravity, grain_diameter,
                            grain_density)


def exact_pipe(rheology: Rheology, *, grain_diameter: float, grain_density: float,
               gravity: float, radius: float, tan_delta: float | None,
               mass_flow_rate: float) -> PipeReference:
    """Exact 1D fully developed pipe with a Coulomb wall (tan_delta) or no-slip (None).

    Slip branch while Mdot [kg/s] >= the threshold flow rate; stuck branch below it, where
    the wall radius x_w = lambda R (so G_w in [G_jammed, tan delta)) is found so that
    u_slip = 0 gives Mdot. A no-slip pipe carries at most the flow rate at
    ``PipeProfile.peak``; beyond it RheologyError.
    """
    check_wall(rheology, tan_delta, mass_flow_rate)
    args = (rheology, grain_diameter, grain_density, gravity, radius, tan_delta, mass_flow_rate)
    if tan_delta is not None and tan_delta <= rheology.G_jammed:
        return PipeReference(*args, tan_delta, "slip", None)       # sliding plug
    profile = pipe_profile(rheology, tan_delta)
    if tan_delta is not None:
        slip = PipeReference(*args, tan_delta, "slip", profile)
        if mass_flow_rate >= slip.stuck_mass_flow_rate:
            return slip
        top = math.log(slip.scaled_wall_radius)
    else:
        top = profile.peak

    def excess(t_w: float) -> float:
        return _stuck_flow_rate(profile, t_w, radius, gravity, grain_diameter,
                                grain_density) - mass_flow_rate

    if excess(top) < 0:      # only a no-slip wall: the stuck flow rate at tan(delta) is >= Mdot
        raise RheologyError(f"no-slip pipe cannot carry {mass_flow_rate} kg/s: at most "
                            f"{excess(top) + mass_flow_rate:.6g} kg/s (pipe_no_slip_capacity)")
    if mass_flow_rate == 0:
        return PipeReference(*args, rheology.G_jammed, "stuck", profile)
    t_w = brentq(excess, profile.span[0], top, xtol=1e-15, rtol=1e-15, maxiter=200)
    return PipeReference(*args, float(profile.friction(t_w)), "stuck", profile)


def quasistatic_pipe(rheology: Rheology, radius: float, tan_delta: float) -> QuasistaticChute:
    """The quasistatic closed form of the pipe: with phi ~ phi_ave, p r G = rho_p g int phi r
    gives G ~ (r/R) tan(delta) (gapprox), so phit(r) and the scaled velocity are the planar
    (phiprof), (velprof) with y -> r and b -> R (``half_width`` holds R); band width
    R (1 - mu_s/tan delta). Pouliquen preset, tan(delta) < mu_2."""
    return quasistatic_chute(rheology, radius, tan_delta)


class RegularisedPipeProblem(RegularisedChuteProblem):
    """The regularised pipe: the slot's fixed point and root searches with the pipe's
    shear stress and flow rate (nodes ``y`` are radii r).

    In the fully developed pipe D(u) has only D_rz = u'/2 (u_r = 0: no hoop rate), so
    |gamma_dot|_eps = sqrt(u'^2 + eps^2) and the regularised law relates tau and |u'| as
    in the slot; the weight of the core of radius r gives tau = rho_p g int_0^r phi r'
    dr' / r (chute3, pipe), and the Coulomb wall tau(R) = tan(delta) p_+ u_slip /
    sqrt(u_slip^2 + eps_u^2) with sigma_n = p (isotropic normal stresses)."""

    def shear_stress_of(self, phi: np.ndarray) -> np.ndarray:
        """tau(r) = rho_p g int_0^r phi r' dr' / r, 0 on the axis (chute3, pipe)."""
        r = self.y
        weight = self.ref.grain_density * self.ref.gravity * self.cumulative(phi * r)
        return np.divide(weight, r, out=np.zeros_like(weight), where=r > 0)

    def flow_rate_of(self, phi: np.ndarray, speed: np.ndarray) -> float:
        """2 pi rho_p int_0^R phi u r dr [kg/s] (tomare, pipe)."""
        return 2 * math.pi * self.ref.grain_density * float(self.cumulative(phi * speed
                                                                            * self.y)[-1])


def regularised_pipe(ref: PipeReference, *, eps: float, eps_u: float, pressure_floor: float,
                     inertial_number_cap: float, points: int = 801,
                     tolerance: float = 1e-13) -> RegularisedChute:
    """The regularised 1D pipe of the same case as ``ref`` (``RegularisedPipeProblem``):
    profiles on the radius r (``RegularisedChute.distance``), the regularised law built
    from the same ``RegularisedLaw`` as the 2D forms'. eps [1/s], eps_u [m/s],
    pressure_floor [Pa] in SI; ``points`` nodes on each of the jammed core and the band.
    Raises RheologyError if the capped rheology cannot carry the wall's stress."""
    law = RegularisedLaw(ref.rheology, ref.grain_diameter, ref.grain_density, eps, eps_u,
                         pressure_floor, inertial_number_cap)
    return solve_regularised(RegularisedPipeProblem, ref, law, ref.radius, ref.yield_radius,
                             points, tolerance)
