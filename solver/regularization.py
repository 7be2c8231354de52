"""The regularised constitutive law, written once for numpy and for UFL.

The model's law (paper eqs. eta2, EoS; DESIGN.md §1) is singular where the material is
jammed (|gamma_dot| -> 0) and where the pressure vanishes (sqrt(p)). The 2D forms
(``solver.forms``) and the regularised 1D chute (``solver.reference``) both solve

    |gamma_dot|_eps = sqrt(|gamma_dot|^2 + eps^2)
    p_+             = (p + sqrt(p^2 + p_floor^2)) / 2          (smooth floor, > 0)
    I               = d |gamma_dot|_eps sqrt(rho_p / p_+)       (EoS)
    phi             = F^-1(I / (1 + (I / I_max)^8)^(1/8))        (capped I)
    eta             = p_+ G(phi) / |gamma_dot|_eps               (eta2)

and the regularised Coulomb slip direction u_t / sqrt(|u_t|^2 + eps_u^2) (culomb).
``RegularisedLaw`` holds these once; its parameters are floats (numpy backend) or UFL
expressions of ``fem.Constant``s (UFL backend), so the forms compile once.

The cap on I: where p vanishes (a free outlet) I grows without bound and the Pouliquen
phi = phi_max - (phi_max - phi_min) I turns negative; the cap (default 3) keeps
phi >= F^-1(I_max) > 0 (``solver.case`` refuses a cap where it is not) and changes nothing
in dense flow (relative (I/I_max)^8 / 8: 2e-12 at the chutes' I = 0.15). Where the
grains dilate to the cap their density no longer depends on p or the shear rate; with a
cap of 1.5 or 2 a hopper's outlet edge had more than one discrete solution, reached by
different opening paths; from 3 it has one (docs/decisions/inertial-number-cap.md).
The floor: where the pressure vanishes (a free outlet, p = 0) I grows without bound, and
the grains dilate to F^-1(I_max) in a layer where p < (d |gamma_dot| / I_max)^2 rho_p, a
fraction of a grain thick; the floor spreads that layer over the pressure range p_floor,
and at a free outlet p_floor is tied to the outlet's cells (``solver.scenes``), so that
the layer spans about one cell and vanishes with it (docs/decisions/orifice.md). A free
top has the same layer, where its pressure falls to the surcharge; there the floor is
raised to the top's own cell size, in a layer as thick (``FloorLayer``). At an outlet's
edge, where it meets the floor, the pressure jumps from 0 to the floor's load; there the
floor is raised over a length of about a grain (``FloorLayer``, ``corners_with``).

The regularisation parameters are dimensionless in the case file (``Scales``):
eps = eps_hat sqrt(|g|/d), eps_u = eps_u_hat sqrt(|g| d), p_floor = p_floor_hat rho_p |g| d.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from solver.rheology import Rheology


def _math(backend: str) -> tuple[Any, Any]:
    """(sqrt, where(condition >= 0, a, b)) of a backend."""
    if backend == "numpy":
        return np.sqrt, lambda x, a, b: np.where(x >= 0, a, b)
    import ufl

    return ufl.sqrt, lambda x, a, b: ufl.conditional(ufl.ge(x, 0), a, b)


@dataclass(frozen=True, slots=True)
class Scales:
    """Magnitudes of one problem: shear rate sqrt(|g|/d), velocity sqrt(|g| d), stress
    rho_p |g| d (floats or UFL expressions)."""

    grain_diameter: Any
    grain_density: Any
    gravity: Any            # |g|
    backend: str = "numpy"

    @property
    def shear_rate(self) -> Any:
        return _math(self.backend)[0](self.gravity / self.grain_diameter)

    @property
    def velocity(self) -> Any:
        return _math(self.backend)[0](self.gravity * self.grain_diameter)

    @property
    def stress(self) -> Any:
        return self.grain_density * self.gravity * self.grain_diameter

    @property
    def momentum_residual(self) -> Any:
        """rho_p |g| d^2: the momentum residual's scale (a stress times a length)."""
        return self.stress * self.grain_diameter

    @property
    def mass_residual(self) -> Any:
        """rho_p sqrt(|g| d) d: the mass residual's scale (a mass flux per depth)."""
        return self.grain_density * self.velocity * self.grain_diameter


@dataclass(frozen=True, slots=True)
class FloorLayer:
    """The floor raised to ``floor_hat`` [rho_p |g| d] on boundary ``boundary`` (or, with
    ``corners_with``, at the points where it meets those boundaries), decaying as
    exp(-distance / thickness) into the domain (thickness [m]); the floor is the larger of
    the layers and the scene's own everywhere.

    Why, next to a free top: where a no-slip wall meets a free top without surcharge, the
    top layer at the wall is dragged into tension (p < 0); under the outlet's floor, a
    fraction of the top's cells, its p_+ and viscosity collapse and the orifice's opening
    stalls there (docs/decisions/orifice.md, "The free top's floor").

    Why, at a free outlet's edge (its corners with the floor): the pressure jumps there
    from the outlet's p = 0 to the floor's load within one cell, whatever the cell's size,
    and the orifice's opening stalled in that cell; the layer resolves the jump of p_+ over
    a physical length instead (docs/decisions/orifice.md, "The orifice's edge floor")."""

    boundary: str
    floor_hat: float
    thickness: float
    corners_with: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class RegularisedLaw:
    """eqs. (eta2), (EoS) with the regularisations of the module docstring, SI.

    ``constants``: the rheology's parameters as UFL constants (UFL backend) or None (the
    rheology's own floats).
    """

    rheology: Rheology
    grain_diameter: Any
    grain_density: Any
    eps: Any                    # shear-rate regularisation [1/s]
    eps_u: Any                  # slip-velocity regularisation [m/s]
    pressure_floor: Any         # [Pa]
    inertial_number_cap: Any
    backend: str = "numpy"
    constants: dict[str, Any] | None = None

    @classmethod
    def from_dimensionless(cls, rheology: Rheology, scales: Scales, *, eps_hat: Any,
                           eps_u_hat: Any, pressure_floor_hat: Any, inertial_number_cap: Any,
                           constants: dict[str, Any] | None = None) -> RegularisedLaw:
        """The law at the case file's dimensionless regularisation (module docstring)."""
        return cls(rheology, scales.grain_diameter, scales.grain_density,
                   eps_hat * scales.shear_rate, eps_u_hat * scales.velocity,
                   pressure_floor_hat * scales.stress, inertial_number_cap,
                   scales.backend, constants)

    def shear_rate(self, shear_rate_squared: Any) -> Any:
        """|gamma_dot|_eps from |gamma_dot|^2 (= 2 D:D)."""
        return _math(self.backend)[0](shear_rate_squared + self.eps * self.eps)

    def floored_pressure(self, p: Any) -> Any:
        """p_+ = (p + sqrt(p^2 + p_floor^2))/2: p for p >> p_floor, > 0 always.

        Written without cancellation for p < 0 (p_floor^2 / (2 (sqrt(..) - p))), so a
        Newton iterate with a very negative pressure cannot produce 0 and then Inf."""
        sqrt, where = _math(self.backend)
        floor_sq = self.pressure_floor * self.pressure_floor
        root = sqrt(p * p + floor_sq)
        return where(p, 0.5 * (p + root), 0.5 * floor_sq / (root - p))

    def pressure_of_floored(self, p_plus: Any) -> Any:
        """p from p_+ (the smooth floor's inverse)."""
        return p_plus - self.pressure_floor * self.pressure_floor / (4 * p_plus)

    def inertial_number(self, shear_rate_eps: Any, p_plus: Any) -> Any:
        """I = d |gamma_dot|_eps sqrt(rho_p / p_+), eq. (EoS): the flow's inertial number
        (output, well-posedness)."""
        sqrt = _math(self.backend)[0]
        return self.grain_diameter * shear_rate_eps * sqrt(self.grain_density / p_plus)

    def capped_inertial_number(self, shear_rate_eps: Any, p_plus: Any) -> Any:
        """The inertial number that F^-1 sees: I / (1 + (I / I_max)^8)^(1/8) with
        I = d |gamma_dot|_eps sqrt(rho_p / p_+), written as A / (p_+^4 + (A / I_max)^8)^(1/8),
        A = d |gamma_dot|_eps sqrt(rho_p), which is finite for every p_+ >= 0."""
        sqrt = _math(self.backend)[0]
        A = self.grain_diameter * shear_rate_eps * sqrt(self.grain_density)
        return A / (p_plus ** 4 + (A / self.inertial_number_cap) ** 8) ** 0.125

    def solid_fraction(self, shear_rate_eps: Any, p_plus: Any) -> Any:
        """phi = F^-1(capped I), eq. (EoS)."""
        return self.rheology.F_inverse(self.capped_inertial_number(shear_rate_eps, p_plus),
                                       backend=self.backend, constants=self.constants)

    def friction(self, solid_fraction: Any) -> Any:
        """G(phi), eq. (hyps) for the preset."""
        return self.rheology.G(solid_fraction, backend=self.backend, constants=self.constants)

    def viscosity(self, p_plus: Any, friction: Any, shear_rate_eps: Any) -> Any:
        """eta = p_+ G / |gamma_dot|_eps, eq. (eta2)."""
        return p_plus * friction / shear_rate_eps

    def slip_factor(self, slip_speed_squared: Any) -> Any:
        """1 / sqrt(|u_t|^2 + eps_u^2): u_t times it is the regularised slip direction."""
        return 1 / _math(self.backend)[0](slip_speed_squared + self.eps_u * self.eps_u)

    def shear_stress(self, shear_rate: Any, p_plus: Any) -> Any:
        """eta |gamma_dot| in simple shear at |gamma_dot| = shear_rate and the floored
        pressure p_+ (numpy)."""
        rate_eps = self.shear_rate(shear_rate * shear_rate)
        phi = self.solid_fraction(rate_eps, p_plus)
        return self.viscosity(p_plus, self.friction(phi), rate_eps) * shear_rate

    @property
    def largest_inertial_number(self) -> float:
        """An inertial number far above the cap (numpy tables need an upper end)."""
        return float(self.inertial_number_cap) * 1e3

    def shear_rate_at_inertial_number(self, inertial_number: float, p_plus: float) -> float:
        """|gamma_dot| at which I reaches ``inertial_number`` (numpy)."""
        return inertial_number / self.grain_diameter * math.sqrt(p_plus / self.grain_density)
