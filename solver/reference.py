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

``quasistatic_chute`` is the paper's closed form: with phi ~ phi_ave, G ~ (y/b) tan(delta)
(gapprox), and for the Pouliquen preset (hyps) phit(y) (phiprof) and the scaled
velocity (velprof).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.polynomial import Chebyshev
from scipy.optimize import brentq

from solver.rheology import Rheology, RheologyError

_CHEB_TOL = 1e-15
_CHEB_NOISE = 1e-13     # round-off floor accepted once doubling the degree stops helping
_CHEB_MAX_DEGREE = 4096


def _chebyshev(func, domain: tuple[float, float]) -> Chebyshev:
    """Chebyshev interpolant of a smooth function, degree doubled until the tail is negligible.

    Negligible: below 1e-15 of the largest coefficient, or below 1e-13 of it once a doubling
    no longer shrinks the tail tenfold (the round-off floor of ``func``, e.g. of
    phi_max - phi near the yield line); the lower degree is then kept.
    """
    degree = 32
    previous: tuple[Chebyshev, float] | None = None
    while True:
        cheb = Chebyshev.interpolate(func, degree, domain=domain)
        scale = max(np.max(np.abs(cheb.coef)), 1e-300)
        tail = float(np.max(np.abs(cheb.coef[-4:])))
        if tail < _CHEB_TOL * scale or degree >= _CHEB_MAX_DEGREE:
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
            inv_phi = _chebyshev(lambda s: 1.0 / rheology.G_inverse(s), domain)
            F_over_phi = _chebyshev(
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


@dataclass(frozen=True)
class ChuteReference:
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

    def solid_fraction(self, y: np.ndarray) -> np.ndarray:
        s = self.friction(y)
        return np.where(s <= self._layer.G_j, self.rheology.phi_max,
                        self.rheology.G_inverse(np.maximum(s, self._layer.G_j)))

    def inertial_number(self, y: np.ndarray) -> np.ndarray:
        """F(phi(y)) = d |du/dy| sqrt(rho_p/p) (EoS)."""
        return np.asarray(self.rheology.F(self.solid_fraction(y)), dtype=float)

    def shear_rate(self, y: np.ndarray) -> np.ndarray:
        """|du/dy| from the EoS."""
        return (np.sqrt(self.pressure / self.grain_density) / self.grain_diameter
                * self.inertial_number(y))

    def velocity(self, y: np.ndarray) -> np.ndarray:
        """Downward speed u(y) > 0, eq. (chute4)."""
        layer = self._layer
        if not layer.sheared:
            return np.full_like(self._y(y), self.slip_velocity)
        s = np.maximum(self.friction(y), layer.G_j)
        return self.slip_velocity + self._velocity_scale * (layer.B_w - layer.B(s))

    def scaled_velocity(self, y: np.ndarray) -> np.ndarray:
        """(u - u_slip)/(u_max - u_slip), eq. (shearbandw)."""
        u = self.velocity(y)
        return (u - self.slip_velocity) / (self.velocity(0.0) - self.slip_velocity)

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
    if mass_flow_rate < 0:
        raise ValueError("mass_flow_rate must be >= 0")
    args = (rheology, grain_diameter, grain_density, gravity, half_width)
    limit = tan_delta
    if tan_delta is not None:
        if tan_delta <= 0:
            raise ValueError("tan_delta must be > 0")
        rheology.G_inverse(tan_delta)          # raises if no phi > 0 carries that friction
        if tan_delta <= rheology.G_jammed or \
                mass_flow_rate >= threshold_mass_flow_rate(*args, tan_delta):
            return _reference(*args, tan_delta, mass_flow_rate, tan_delta, "slip")
    else:
        limit = _largest_friction(rheology)
    if mass_flow_rate == 0:
        return _reference(*args, tan_delta, 0.0, rheology.G_jammed, "stuck")

    def excess(G_w: float) -> float:
        return 2 * grain_density * _reference(*args, tan_delta, mass_flow_rate, G_w,
                                              "stuck").sheared_mass_flux - mass_flow_rate

    G_j = rheology.G_jammed
    if excess(limit) < 0:
        raise RheologyError(f"no-slip chute cannot carry {mass_flow_rate} kg/(m s): "
                            f"the wall friction would exceed G = {limit:.6g}")
    G_w = brentq(excess, G_j * (1 + 1e-14) + 1e-300, limit, xtol=1e-15, rtol=1e-15, maxiter=200)
    return _reference(*args, tan_delta, mass_flow_rate, G_w, "stuck")


def _largest_friction(rheology: Rheology) -> float:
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
