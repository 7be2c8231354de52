"""1D references for the fully developed vertical chute (paper §3, DESIGN.md §4).

With y the distance from the centreline (0) to the wall (b), the chute equations
(chute2)-(chute4) and the Coulomb wall (culomb), (ccphi) give

    G(phi(y)) = G_w int_0^y phi / int_0^b phi                        (gtrue)
    p         = rho_p g int_0^b phi / G_w                            (presb)
    u(y)      = u_slip + sqrt(p/rho_p)/d int_y^b F(phi) dy'           (chute4)
    2 rho_p int_0^b phi u dy = Mdot                                   (tomare)

with G_w = tan(delta) while the wall slips. ``exact_chute`` solves this without
approximation. Parametrised by the friction s = G(phi) instead of y, the first
equation becomes explicit: with Pb = int_0^b phi, the material is jammed
(phi = phi_max) for y < y_s = G_jammed Pb / (G_w phi_max), and on the sheared part

    dy/ds = Pb / (G_w phi(s)),   phi(s) = G^-1(s),   G_jammed <= s <= G_w,

so Pb = b G_w / (G_jammed/phi_max + int ds/phi(s)). Every profile is then a
quadrature in s, done with Chebyshev interpolants to machine precision.

Below the flow rate at which u_slip reaches 0 (``threshold_mass_flow_rate``) the wall
sticks: u_slip = 0, the wall friction G_w < tan(delta) is what the flow rate fixes,
and the band narrows with Mdot ("stuck" branch). A no-slip wall (tan_delta=None) is
this branch at every flow rate.

``regularised_chute`` is the same chute for the regularised model that the 2D solver
discretises (|gamma_dot|_eps, pressure floor, inertial-number cap, regularised slip): the
jammed core creeps at a shear rate ~eps, and on the stuck branch the wall creeps at
~eps_u. It is the initial guess that lets Newton start at the final eps.

``quasistatic_chute`` is the paper's closed form: with phi ~ phi_ave, G ~ (y/b) tan(delta)
(gapprox), and for the Pouliquen preset (hyps) phit(y) (phiprof) and the scaled
velocity (velprof).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.polynomial import Chebyshev
from scipy.integrate import cumulative_simpson
from scipy.interpolate import CubicHermiteSpline
from scipy.optimize import brentq

from solver.regularization import RegularisedLaw
from solver.rheology import Rheology, RheologyError

_CHEB_TOL = 1e-15
_CHEB_NOISE = 1e-13     # round-off floor accepted once doubling the degree stops helping
_CHEB_MAX_DEGREE = 4096


def chebyshev_interpolant(func: Callable[[np.ndarray], np.ndarray],
                          domain: tuple[float, float]) -> Chebyshev:
    """Chebyshev interpolant of a smooth function, degree doubled until the tail is negligible
    (``adaptive_chebyshev``)."""
    return adaptive_chebyshev(lambda degree: Chebyshev.interpolate(func, degree, domain=domain))


def adaptive_chebyshev(build: Callable[[int], Chebyshev],
                       max_degree: int = _CHEB_MAX_DEGREE) -> Chebyshev:
    """The series ``build(degree)``, degree doubled from 32 until the tail is negligible.

    Negligible: below 1e-15 of the largest coefficient, or below 1e-13 of it once a doubling
    no longer shrinks the tail tenfold (the round-off floor of the function, e.g. of
    phi_max - phi near the yield line); the lower degree is then kept. At ``max_degree``
    the series is returned as it is.
    """
    degree = 32
    previous: tuple[Chebyshev, float] | None = None
    while True:
        cheb = build(degree)
        scale = max(np.max(np.abs(cheb.coef)), 1e-300)
        tail = float(np.max(np.abs(cheb.coef[-4:])))
        if tail < _CHEB_TOL * scale or degree >= max_degree:
            return cheb.trim(_CHEB_TOL * scale)
        if previous is not None and previous[1] < _CHEB_NOISE * scale and tail > 0.1 * previous[1]:
            return previous[0].trim(previous[1])
        previous = (cheb, tail)
        degree *= 2


class _ShearedLayer:
    """Profiles of the sheared part in terms of s = G(phi), for a given wall friction G_w."""

    def __init__(self, rheology: Rheology, wall_friction: float) -> None:
        self.rheology = rheology
        self.G_w = wall_friction
        self.G_j = rheology.G_jammed
        self.sheared = self.G_w > self.G_j
        if self.sheared:
            domain = (self.G_j, self.G_w)
            inv_phi = chebyshev_interpolant(lambda s: 1.0 / rheology.G_inverse(s), domain)
            F_over_phi = chebyshev_interpolant(
                lambda s: rheology.F(rheology.G_inverse(s)) / rheology.G_inverse(s), domain)
            self.A = inv_phi.integ(lbnd=self.G_j)          # int_{G_j}^s ds/phi
            self.B = F_over_phi.integ(lbnd=self.G_j)       # int_{G_j}^s F/phi ds
            self.B_int = self.B.integ(lbnd=self.G_j)       # int_{G_j}^s B ds
            self.A_w, self.B_w = float(self.A(self.G_w)), float(self.B(self.G_w))
        else:
            self.A_w = self.B_w = 0.0

    def integral_phi(self, half_width: float) -> float:
        """Pb = int_0^b phi dy."""
        if not self.sheared:
            return half_width * self.rheology.phi_max
        return half_width * self.G_w / (self.G_j / self.rheology.phi_max + self.A_w)

    def friction_at(self, y: np.ndarray, y_s: float, Pb: float) -> np.ndarray:
        """s = G(phi(y)) by bisection on the monotone y(s) = y_s + Pb/G_w A(s)."""
        y = np.asarray(y, dtype=float)
        jammed_friction = self.G_w * self.rheology.phi_max * y / Pb   # (gtrue) with phi = phi_max
        if not self.sheared:
            return jammed_friction
        target = (y - y_s) * self.G_w / Pb
        lo, hi = np.full_like(y, self.G_j), np.full_like(y, self.G_w)
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            below = self.A(mid) < target
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        s = 0.5 * (lo + hi)
        return np.where(y <= y_s, jammed_friction, s)


class FrictionProfiles:
    """Profiles that follow pointwise from a 1D reference's friction s = G(phi) (eq. eta2)
    and its velocity: shared by the planar chute and the pipe (``solver.pipe_reference``).

    A subclass provides ``rheology``, ``grain_diameter``, ``grain_density``, ``pressure``,
    ``slip_velocity``, ``friction(position)`` and ``velocity(position)``, with the
    position measured from the centreline (or axis).
    """

    def solid_fraction(self, y: np.ndarray) -> np.ndarray:
        """phi = G^-1(s); phi_max where s <= G_jammed (the jammed core)."""
        s = self.friction(y)
        G_j = self.rheology.G_jammed
        return np.where(s <= G_j, self.rheology.phi_max,
                        self.rheology.G_inverse(np.maximum(s, G_j)))

    def inertial_number(self, y: np.ndarray) -> np.ndarray:
        """F(phi) = d |gamma_dot| sqrt(rho_p/p) (EoS)."""
        return np.asarray(self.rheology.F(self.solid_fraction(y)), dtype=float)

    def shear_rate(self, y: np.ndarray) -> np.ndarray:
        """|gamma_dot| from the EoS."""
        return (np.sqrt(self.pressure / self.grain_density) / self.grain_diameter
                * self.inertial_number(y))

    def scaled_velocity(self, y: np.ndarray) -> np.ndarray:
        """(u - u_slip)/(u_max - u_slip), eq. (shearbandw)."""
        u = self.velocity(y)
        return (u - self.slip_velocity) / (self.velocity(0.0) - self.slip_velocity)


@dataclass(frozen=True)
class ChuteReference(FrictionProfiles):
    """Exact 1D fully developed chute; y is the distance from the centreline."""

    rheology: Rheology
    grain_diameter: float
    grain_density: float
    gravity: float
    half_width: float
    tan_delta: float | None
    mass_flow_rate: float
    wall_friction: float     # G at the wall: tan(delta) in the slip branch
    branch: str              # "slip" or "stuck"

    @cached_property
    def _layer(self) -> _ShearedLayer:
        return _ShearedLayer(self.rheology, self.wall_friction)

    @cached_property
    def integral_phi(self) -> float:
        """int_0^b phi dy = b phi_ave."""
        return self._layer.integral_phi(self.half_width)

    @property
    def mean_solid_fraction(self) -> float:
        return self.integral_phi / self.half_width

    @property
    def pressure(self) -> float:
        """Eq. (presb), with the wall friction G_w in place of tan(delta)."""
        return self.grain_density * self.gravity * self.integral_phi / self.wall_friction

    @property
    def yield_distance(self) -> float:
        """y_s: edge of the jammed core, G(phi_max) reached."""
        return min(self.half_width, self._layer.G_j * self.integral_phi
                   / (self.wall_friction * self.rheology.phi_max))

    @property
    def band_width(self) -> float:
        """Width of the sheared zone next to each wall, b - y_s."""
        return self.half_width - self.yield_distance

    @property
    def _velocity_scale(self) -> float:
        """sqrt(p/rho_p)/d * Pb/G_w: converts int F/phi ds into int F dy."""
        return (np.sqrt(self.pressure / self.grain_density) / self.grain_diameter
                * self.integral_phi / self.wall_friction)

    @property
    def sheared_mass_flux(self) -> float:
        """int_0^b phi (u - u_slip) dy, from the quadratures in s."""
        layer = self._layer
        if not layer.sheared:
            return 0.0
        c = self._velocity_scale
        sheared = self.integral_phi / self.wall_friction * (
            layer.B_w * (layer.G_w - layer.G_j) - float(layer.B_int(layer.G_w)))
        return c * (self.rheology.phi_max * self.yield_distance * layer.B_w + sheared)

    @property
    def slip_velocity(self) -> float:
        """Eq. (tosorela): u_slip from the flow rate (0 on the stuck branch)."""
        if self.branch == "stuck":
            return 0.0
        return (self.mass_flow_rate / (2 * self.grain_density) - self.sheared_mass_flux) \
            / self.integral_phi

    def friction(self, y: np.ndarray) -> np.ndarray:
        """G(phi(y)); G grows from 0 at the centreline to G_w at the wall."""
        return self._layer.friction_at(self._y(y), self.yield_distance, self.integral_phi)

    def velocity(self, y: np.ndarray) -> np.ndarray:
        """Downward speed u(y) > 0, eq. (chute4)."""
        layer = self._layer
        if not layer.sheared:
            return np.full_like(self._y(y), self.slip_velocity)
        s = np.maximum(self.friction(y), layer.G_j)
        return self.slip_velocity + self._velocity_scale * (layer.B_w - layer.B(s))

    @property
    def threshold_mass_flow_rate(self) -> float:
        """Mdot at which u_slip = 0 (``threshold_mass_flow_rate``; Coulomb walls)."""
        return threshold_mass_flow_rate(self.rheology, self.grain_diameter, self.grain_density,
                                        self.gravity, self.half_width, self.tan_delta)

    def _y(self, y: np.ndarray) -> np.ndarray:
        y = np.abs(np.asarray(y, dtype=float))
        if np.any(y > self.half_width * (1 + 1e-12)):
            raise ValueError(f"y must lie in [0, b = {self.half_width}]")
        return np.minimum(y, self.half_width)


def _reference(rheology: Rheology, grain_diameter: float, grain_density: float, gravity: float,
               half_width: float, tan_delta: float | None, mass_flow_rate: float,
               wall_friction: float, branch: str) -> ChuteReference:
    return ChuteReference(rheology, grain_diameter, grain_density, gravity, half_width,
                          tan_delta, mass_flow_rate, wall_friction, branch)


def check_wall(rheology: Rheology, tan_delta: float | None, mass_flow_rate: float) -> None:
    """Raise unless Mdot >= 0 and a Coulomb wall's tan(delta) > 0 is a friction that some
    phi > 0 carries (G(phi) = tan(delta) solvable); tan_delta None is a no-slip wall."""
    if mass_flow_rate < 0:
        raise ValueError("mass_flow_rate must be >= 0")
    if tan_delta is not None:
        if tan_delta <= 0:
            raise ValueError("tan_delta must be > 0")
        rheology.G_inverse(tan_delta)          # raises if no phi > 0 carries that friction


def threshold_mass_flow_rate(rheology: Rheology, grain_diameter: float, grain_density: float,
                             gravity: float, half_width: float, tan_delta: float) -> float:
    """Mdot at which u_slip = 0: below it the Coulomb wall sticks."""
    ref = _reference(rheology, grain_diameter, grain_density, gravity, half_width, tan_delta,
                     0.0, tan_delta, "slip")
    return 2 * grain_density * ref.sheared_mass_flux


def exact_chute(rheology: Rheology, *, grain_diameter: float, grain_density: float,
                gravity: float, half_width: float, tan_delta: float | None,
                mass_flow_rate: float) -> ChuteReference:
    """Exact 1D fully developed chute with Coulomb walls (tan_delta) or no-slip walls (None).

    Slip branch while Mdot >= the threshold flow rate; stuck branch below it, where the
    wall friction G_w in (G_jammed, tan_delta) is found so that u_slip = 0 gives Mdot.
    """
    check_wall(rheology, tan_delta, mass_flow_rate)
    args = (rheology, grain_diameter, grain_density, gravity, half_width)
    limit = tan_delta
    if tan_delta is not None:
        if tan_delta <= rheology.G_jammed or \
                mass_flow_rate >= threshold_mass_flow_rate(*args, tan_delta):
            return _reference(*args, tan_delta, mass_flow_rate, tan_delta, "slip")
    else:
        limit = largest_friction(rheology)
    if mass_flow_rate == 0:
        return _reference(*args, tan_delta, 0.0, rheology.G_jammed, "stuck")

    def excess(G_w: float) -> float:
        return 2 * grain_density * _reference(*args, tan_delta, mass_flow_rate, G_w,
                                              "stuck").sheared_mass_flux - mass_flow_rate

    if excess(limit) < 0:
        raise RheologyError(f"no-slip chute cannot carry {mass_flow_rate} kg/(m s): "
                            f"the wall friction would exceed G = {limit:.6g}")
    lowest = thinnest_band_friction(rheology)
    if excess(lowest) >= 0:          # a flow rate below that of the thinnest band resolved
        return _reference(*args, tan_delta, mass_flow_rate, lowest, "stuck")
    G_w = brentq(excess, lowest, limit, xtol=1e-15, rtol=1e-15, maxiter=200)
    return _reference(*args, tan_delta, mass_flow_rate, G_w, "stuck")


def thinnest_band_friction(rheology: Rheology) -> float:
    """The smallest wall friction of a stuck chute's root search: G where phit = 1e-8.

    Closer to G_jammed, G(phi) is round-off (phi within ulps of phi_max: G - G_jammed is
    noise of ~1e-14), and the sheared layer's Chebyshev series over (G_jammed, G_w) turn
    into that noise: with mu_s = 1.7e-8 (found by studies/fuzz_cases.py) their evaluation
    overflowed. At phit = 1e-8 the band is resolved (G - G_jammed = 9.4e-9 for the Jop
    parameters) and carries next to nothing: 1.4e-13 kg/(m s) on the default chute, whose
    threshold flow rate is 10.5."""
    phi = rheology.phi_max - 1e-8 * (rheology.phi_max - rheology.phi_min)
    return float(rheology.G(np.float64(phi)))


def largest_friction(rheology: Rheology) -> float:
    """A wall friction just below the largest G with phi > 0 (no-slip walls' upper bound)."""
    return float(rheology.G(np.float64(1e-6 * rheology.phi_max))) * (1 - 1e-9)


@dataclass(frozen=True)
class QuasistaticChute:
    """The paper's quasistatic closed form, eqs. (gapprox), (phiprof), (velprof)."""

    mu_s: float
    mu_2: float
    I0: float
    half_width: float
    tan_delta: float

    @property
    def band_width(self) -> float:
        """b (1 - mu_s/tan(delta)): where G = (y/b) tan(delta) exceeds mu_s."""
        return self.half_width * max(0.0, 1 - self.mu_s / self.tan_delta)

    @property
    def _a_c(self) -> tuple[float, float]:
        scale = self.half_width / self.tan_delta      # mu' = mu b / tan(delta)
        return self.mu_s * scale, self.mu_2 * scale

    def phit(self, y: np.ndarray) -> np.ndarray:
        """Eq. (phiprof): I0 (y - mu_s')/(mu_2' - y) beyond y = mu_s', else 0."""
        a, c = self._a_c
        y = np.abs(np.asarray(y, dtype=float))
        return np.where(y > a, self.I0 * (y - a) / (c - y), 0.0)

    def _int_phit_to_wall(self, y: np.ndarray) -> np.ndarray:
        """int_y^b phit dy' / I0 = -(b - y) + (c - a) ln((c - y)/(c - b)), for y >= a."""
        a, c = self._a_c
        b = self.half_width
        return -(b - y) + (c - a) * np.log((c - y) / (c - b))

    def scaled_velocity(self, y: np.ndarray) -> np.ndarray:
        """Eq. (velprof): A (y - b) + B ln(C - D y), with F = phit; 1 in the plug."""
        a, _ = self._a_c
        y = np.abs(np.asarray(y, dtype=float))
        if self.band_width == 0:
            return np.ones_like(y)
        return np.where(y > a, self._int_phit_to_wall(np.maximum(y, a))
                        / self._int_phit_to_wall(np.asarray(a)), 1.0)


def quasistatic_chute(rheology: Rheology, half_width: float, tan_delta: float) -> QuasistaticChute:
    """Closed form of the paper for the Pouliquen preset (needs tan_delta < mu_2)."""
    if tan_delta >= rheology.mu_2:
        raise ValueError("the closed form needs tan(delta) < mu_2")
    return QuasistaticChute(rheology.mu_s, rheology.mu_2, rheology.I0, half_width, tan_delta)


@dataclass(frozen=True)
class RegularisedChute:
    """Fully developed chute of the regularised model that the 2D forms solve.

    ``solver.forms`` replaces |gamma_dot| by |gamma_dot|_eps = sqrt(u'^2 + eps^2), p by
    its smooth floor p_+, caps the inertial number (I_max) and regularises the slip
    direction with eps_u (``solver.regularization``). In the fully developed chute
    (u' = du/dy, y from the centreline) the momentum balance (chute2) still gives the
    shear stress from the weight above, tau(y) = rho_p g int_0^y phi, and (eta2), (EoS) with these
    regularisations make it, pointwise,

        tau = p_+ G(phi) |u'| / sqrt(u'^2 + eps^2),   phi = F^-1(cap(I)),
        I = d sqrt(u'^2 + eps^2) sqrt(rho_p / p_+),

    monotone in |u'|: solved for |u'| by bisection. The jammed core then creeps,
    |u'| ~ eps r / sqrt(1 - r^2) with r = tau / (p_+ G). The Coulomb wall (culomb) reads
    tau(b) = tan(delta) p_+ u_slip / sqrt(u_slip^2 + eps_u^2); a no-slip wall u_slip = 0.
    With u_slip (or p for a no-slip wall) given, phi(y) is the fixed point of
    phi -> tau -> u' -> phi (a contraction, G' large); the flow rate (tomare) fixes
    u_slip (or p) by a root search. As eps, eps_u -> 0 this is ``exact_chute``; at
    finite eps it is the limit of the 2D finite-element solution as the mesh is refined,
    and so the initial guess that lets Newton start at the final eps.

    Profiles are tabulated on ``distance`` (cosine-clustered on the jammed core and on
    the band, the limit yield line a node) and interpolated by cubic Hermite splines.
    The pipe's regularised section (``solver.pipe_reference.regularised_pipe``) is held in
    the same form, ``distance`` then the radius r.
    """

    distance: np.ndarray          # y in [0, b]
    speed: np.ndarray             # downward speed u(y) > 0
    shear_rate: np.ndarray        # |du/dy|
    solid_fraction_nodes: np.ndarray
    pressure: float               # p (= the ends' normal stress), not its floor p_+
    slip_velocity: float

    def velocity(self, y: np.ndarray) -> np.ndarray:
        """Downward speed at distances |y| <= b from the centreline."""
        return CubicHermiteSpline(self.distance, self.speed, -self.shear_rate)(np.abs(y))

    def solid_fraction(self, y: np.ndarray) -> np.ndarray:
        return np.interp(np.abs(y), self.distance, self.solid_fraction_nodes)


def _clustered(a: float, b: float, points: int) -> np.ndarray:
    """Cosine-clustered points on [a, b], ends included."""
    return a + (b - a) * 0.5 * (1 - np.cos(np.linspace(0.0, np.pi, points)))


class RegularisedChuteProblem:
    """The fixed point and root searches of ``regularised_chute`` on the nodes ``y``.

    The section's geometry enters through two methods, the shear stress the weight puts
    on a section (``shear_stress_of``, eq. chute2) and the flow rate (``flow_rate_of``,
    eq. tomare): the pipe (``solver.pipe_reference.RegularisedPipeProblem``) overrides
    them."""

    def __init__(self, ref: ChuteReference, law: RegularisedLaw, y: np.ndarray,
                 tolerance: float) -> None:
        self.ref, self.law, self.y, self.tolerance = ref, law, y, tolerance
        self.last_phi = ref.solid_fraction(y)     # warm start of the fixed point

    def cumulative(self, f: np.ndarray) -> np.ndarray:
        """int_0^y f, by Simpson on each segment (trapezoid on its first interval)."""
        y = self.y
        if len(y) < 3:
            return np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(y))])
        return cumulative_simpson(f, x=y, initial=0.0)

    def shear_stress_of(self, phi: np.ndarray) -> np.ndarray:
        """tau(y) = rho_p g int_0^y phi, eq. (chute2)."""
        return self.ref.grain_density * self.ref.gravity * self.cumulative(phi)

    def flow_rate_of(self, phi: np.ndarray, speed: np.ndarray) -> float:
        """2 rho_p int_0^b phi u dy, eq. (tomare)."""
        return 2 * self.ref.grain_density * float(self.cumulative(phi * speed)[-1])

    def phi_of(self, rate: np.ndarray, p_plus: float) -> np.ndarray:
        law = self.law
        return law.solid_fraction(law.shear_rate(rate**2), p_plus)

    def log_stress(self, z: np.ndarray, p_plus: float) -> np.ndarray:
        return np.log(self.law.shear_stress(np.exp(z), p_plus))

    def shear_rate(self, tau: np.ndarray, p_plus: float) -> np.ndarray:
        """|u'| with stress(|u'|) = tau (0 where tau = 0): z = ln |u'| interpolated in a
        table of ln stress (monotone in z), then safeguarded Newton steps on
        ln stress(e^z) = ln tau inside the table's bracket."""
        law = self.law
        top = math.log(law.shear_rate_at_inertial_number(law.largest_inertial_number, p_plus))
        table_z = np.linspace(math.log(law.eps) - 60.0, top, 800)
        table = self.log_stress(table_z, p_plus)
        if np.any(tau >= math.exp(table[-1])):
            raise RheologyError("the capped rheology cannot carry the wall stress "
                                f"{tau.max():.6g} Pa at p = {p_plus:.6g} Pa")
        positive = tau > 0
        target = np.log(tau[positive])
        cell = np.clip(np.searchsorted(table, target), 1, len(table) - 1)
        lo, hi = table_z[cell - 1], table_z[cell]
        z = np.interp(target, table, table_z)
        step = 1e-7
        for _ in range(60):
            f = self.log_stress(z, p_plus) - target
            if np.max(np.abs(f)) < 1e-13:
                break
            slope = (self.log_stress(z + step, p_plus) - self.log_stress(z - step, p_plus)) \
                / (2 * step)
            lo, hi = np.where(f < 0, z, lo), np.where(f < 0, hi, z)
            newton = z - f / np.maximum(slope, 1e-12)
            near = (newton > lo - 1e-3 * (hi - lo)) & (newton < hi + 1e-3 * (hi - lo))
            z = np.where(near, np.clip(newton, lo, hi), 0.5 * (lo + hi))
        rate = np.zeros_like(tau)
        rate[positive] = np.exp(z)
        return rate

    def profile(self, slip: float, p_plus: float | None) -> tuple[np.ndarray, np.ndarray, float]:
        """(phi, |u'|, p_+) at a given slip velocity (Coulomb) or p_+ (no-slip): the fixed
        point of phi -> tau (chute2) -> |u'| -> phi."""
        ref, law = self.ref, self.law
        phi = self.last_phi
        for _ in range(200):
            tau = self.shear_stress_of(phi)
            if ref.tan_delta is not None:       # (culomb) with the regularised slip
                p_plus = tau[-1] / (ref.tan_delta * slip * law.slip_factor(slip**2))
            rate = self.shear_rate(tau, p_plus)
            new = self.phi_of(rate, p_plus)
            change = float(np.max(np.abs(new - phi)))
            phi = new
            if change < self.tolerance:
                self.last_phi = phi
                return phi, rate, p_plus
        raise RheologyError("regularised chute: no fixed point of phi -> tau -> u' -> phi")

    def speed(self, slip: float, rate: np.ndarray) -> np.ndarray:
        tail = self.cumulative(rate)
        return slip + tail[-1] - tail

    def flow_rate_excess(self, slip: float, p_plus: float | None) -> float:
        """Flow rate (tomare) of the profile minus the case's."""
        phi, rate, _ = self.profile(slip, p_plus)
        return self.flow_rate_of(phi, self.speed(slip, rate)) - self.ref.mass_flow_rate

    def slip_and_pressure(self) -> tuple[float, float | None]:
        """u_slip (Coulomb wall) or p_+ (no-slip wall) that carries the flow rate."""
        ref, eps_u = self.ref, float(self.law.eps_u)
        if ref.tan_delta is not None:
            # u_slip spans eps_u-sized creep (stuck branch) to the exact slip: search log u_slip
            bracket = (math.log(eps_u) - 30.0,
                       math.log(max(ref.slip_velocity, 1e3 * eps_u)) + 2.0)
            root = brentq(lambda z: self.flow_rate_excess(math.exp(z), None), *bracket,
                          xtol=1e-14, rtol=1e-14)
            return math.exp(root), None
        # p within 1 % of the exact one (regularisation shifts it by O(eps)); much lower
        # and the wall stress rho_p g int phi exceeds what the capped rheology carries
        p_ref = ref.pressure
        root = brentq(lambda z: self.flow_rate_excess(0.0, p_ref * math.exp(z)), -1e-2, 1e-2,
                      xtol=1e-14, rtol=1e-14)
        return 0.0, p_ref * math.exp(root)


def regularised_chute(ref: ChuteReference, *, eps: float, eps_u: float, pressure_floor: float,
                      inertial_number_cap: float, points: int = 801,
                      tolerance: float = 1e-13) -> RegularisedChute:
    """The regularised 1D chute of the same case as ``ref`` (see ``RegularisedChute``).

    eps [1/s], eps_u [m/s] and pressure_floor [Pa] in SI, as ``solver.forms`` builds
    them; ``points`` nodes on each of the jammed core and the band. Raises RheologyError
    if the capped rheology cannot carry the wall's stress.
    """
    law = RegularisedLaw(ref.rheology, ref.grain_diameter, ref.grain_density, eps, eps_u,
                         pressure_floor, inertial_number_cap)
    return solve_regularised(RegularisedChuteProblem, ref, law, ref.half_width,
                             ref.yield_distance, points, tolerance)


def solve_regularised(problem_class: type[RegularisedChuteProblem], ref: FrictionProfiles,
                      law: RegularisedLaw, extent: float, yield_at: float, points: int,
                      tolerance: float) -> RegularisedChute:
    """The regularised section of ``problem_class`` on [0, extent] (the wall at
    ``extent``), ``points`` nodes on each of the limit's jammed core [0, yield_at] and
    band: the slip velocity (or pressure) by the flow rate, then the profiles."""
    segments = [(a, c) for a, c in ((0.0, yield_at), (yield_at, extent))
                if c - a > 1e-12 * extent]
    y = np.unique(np.concatenate([_clustered(a, c, points) for a, c in segments]))
    problem = problem_class(ref, law, y, tolerance)
    slip, fixed_p = problem.slip_and_pressure()
    phi, rate, p_plus = problem.profile(slip, fixed_p)
    return RegularisedChute(y, problem.speed(slip, rate), rate, phi,
                            law.pressure_of_floored(p_plus), slip)
