"""Planar (x, y) or axisymmetric (r, z) coordinates: what the term builders of
``solver.forms`` ask of them, so that the weak form is written once.

Planar: the unknowns live on the (x, y) plane per metre of depth; grad is the 2D
gradient, the measure dx dy.

Axisymmetric, without swirl (DESIGN.md §3): x is the radius r >= 0, y the height z,
u = (u_r, u_z), u_theta = 0 and nothing depends on theta. The velocity gradient is the
3x3 tensor in the (r, z, theta) basis

    grad u = [[du_r/dr, du_r/dz, 0      ],
              [du_z/dr, du_z/dz, 0      ],
              [0,       0,       u_r / r]]                                   (cyl)

so D(u) = sym grad u carries the hoop strain rate u_r / r, |gamma_dot|^2 = 2 D:D and
div u = tr grad u = du_r/dr + u_r/r + du_z/dz include it, the stress sigma = -p I + 2 eta
D is 3x3 (sigma_thetatheta = -p + 2 eta u_r/r), and sigma : grad v is the cylindrical
stress power. Vectors enter the 3x3 algebra as (w_r, w_z, 0); the inertia (grad u) u
then has no theta component (no swirl: no u_theta^2 / r term). Every integral of the 3D
body is 2 pi int r dr dz; the forms use the measure (r / d) dr dz, r weighted by the
grain diameter d so that the weight is dimensionless and the residual blocks keep the
planar scales (``solver.regularization.Scales``). A whole-circle flux is then
``circle_factor(d)`` = 2 pi d times the forms' flux.

The axis r = 0 (boundary "axis") carries u_r = 0 strongly (``solver.conditions.Axis``)
and no traction condition: its boundary term has the weight r = 0. u_r / r stays finite:
with u_r = 0 at every axis node the P2 u_r vanishes on every axis edge and vertex, so
u_r / r is bounded on every cell, and the quadrature points, interior to cells and
facets, have r > 0. Only where a field is evaluated on the axis itself (the output's
interpolation at P2 nodes) is the quotient 0/0; there the hoop rate takes its limit
du_r/dr (l'Hopital, u_r = 0 on the axis): below r = AXIS_TOLERANCE d.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import ufl

if TYPE_CHECKING:
    import dolfinx

AXIS_TOLERANCE = 1e-9
"""Radius, in grain diameters, below which a point is on the axis (the hoop rate takes
its limit du_r/dr there): far below every quadrature point's radius (a fraction of a
cell), far above the round-off of nodes placed on r = 0."""


def circle_factor(grain_diameter: float) -> float:
    """The whole circle's flux over the flux in the forms' measure (r / d) dr dz: 2 pi d."""
    return 2 * math.pi * grain_diameter


@dataclass(frozen=True)
class WeightedMeasure:
    """A UFL measure with a weight put into every integrand: ``f * m`` is
    ``(f * weight) * measure``, ``m(tag)`` keeps the weight (the forms' r dr dz)."""

    measure: ufl.Measure
    weight: Any

    def __call__(self, *args: Any, **kwargs: Any) -> WeightedMeasure:
        return WeightedMeasure(self.measure(*args, **kwargs), self.weight)

    def __rmul__(self, integrand: Any) -> ufl.Form:
        return (integrand * self.weight) * self.measure


@dataclass(frozen=True)
class Coordinates:
    """The coordinate system of a mesh (module docstring); ``length`` is the grain
    diameter d (a UFL expression) that makes the axisymmetric weight r / d."""

    mesh: dolfinx.mesh.Mesh
    axisymmetric: bool
    length: Any               # UFL expression (the forms' fem.Constant d)

    @property
    def radius(self) -> Any:
        """r = x (axisymmetric)."""
        return ufl.SpatialCoordinate(self.mesh)[0]

    @property
    def weight(self) -> Any:
        """The integrands' weight: r / d (axisymmetric), 1 (planar)."""
        return self.radius / self.length if self.axisymmetric else 1.0

    def measure(self, measure: ufl.Measure, restriction: str | None = None) -> Any:
        """``measure`` with the weight (axisymmetric; restricted for interior facets), or
        itself (planar)."""
        if not self.axisymmetric:
            return measure
        weight = self.weight if restriction is None else self.weight(restriction)
        return WeightedMeasure(measure, weight)

    @property
    def dimension(self) -> int:
        """Size of the tensors: 3 (r, z, theta) or 2."""
        return 3 if self.axisymmetric else 2

    def identity(self) -> Any:
        return ufl.Identity(self.dimension)

    def vector(self, w: Any) -> Any:
        """A 2D vector field as the tensor algebra's vector: (w_r, w_z, 0) or w."""
        return ufl.as_vector((w[0], w[1], 0)) if self.axisymmetric else w

    def hoop_rate(self, w: Any) -> Any:
        """w_r / r, and its limit dw_r/dr on the axis (module docstring)."""
        r = self.radius
        return ufl.conditional(ufl.gt(r, AXIS_TOLERANCE * self.length), w[0] / r,
                               ufl.grad(w)[0, 0])

    def grad(self, w: Any) -> Any:
        """The velocity gradient, eq. (cyl) (axisymmetric) or the 2D gradient."""
        g = ufl.grad(w)
        if not self.axisymmetric:
            return g
        return ufl.as_matrix(((g[0, 0], g[0, 1], 0), (g[1, 0], g[1, 1], 0),
                              (0, 0, self.hoop_rate(w))))

    def strain_rate(self, w: Any) -> Any:
        """D(w) = sym grad w (3x3 with the hoop rate, axisymmetric)."""
        return ufl.sym(self.grad(w))
