"""The stress direction as a dual variable: a primal-dual Newton linearisation.

The deviatoric stress of the model is p_+ G(phi) S with S = 2 D(u) / |gamma_dot|_eps
(eqs. eta2, mod3). In the jammed plug |gamma_dot| << eps and S ~ 2 D / eps: the Newton
linearisation of S multiplies every error in D(u) by 1/eps, and Newton's basin shrinks
as eps falls. Following Chan, Golub & Mulet (total variation) and Aposporidis, Haber,
Olshanskii & Veneziani (Bingham, CMAME 2011), S becomes an unknown Lambda of its own,
tied to u by |gamma_dot|_eps Lambda = 2 D(u) at every quadrature point, and Newton is
taken on (u, p, Lambda) with Lambda eliminated point by point. The result:

* the residual is the primal one (Lambda = 2 D(u) / |gamma_dot|_eps);
* the Jacobian is the primal Jacobian with the undifferentiated S replaced by Lambda,
  dS = (2 D(du) - Lambda d|gamma_dot|[du]) / |gamma_dot|_eps (``direction``);
* after each Newton step delta, Lambda moves to the linearised constraint,
  Lambda = (2 D(u) + 2 D(delta) - Lambda d|gamma_dot|[delta]) / |gamma_dot|_eps at the old
  u, and is projected onto |Lambda|_* = sqrt(Lambda : Lambda / 2) <= 1, the set S lies in.

At a solution Lambda = S and the Jacobian is the exact one (quadratic convergence); away
from it the projected dual keeps the plug's stress bounded, which the primal Jacobian
does not. Lambda lives on the cells' quadrature points (the rule of the forms' dx); the
boundary terms keep the primal S. Lambda has the shape of D(u): 2x2, or 3x3 with the hoop
rate in the axisymmetric case (``solver.coordinates``).
"""

from __future__ import annotations

import solver.environment  # noqa: F401  (MPI before dolfinx)

from collections.abc import Callable
from typing import Any

import basix.ufl
import ufl
from dolfinx import fem


def _project(tensor: Any) -> Any:
    """tensor / max(1, |tensor|_*): the nearest point of the unit ball of |.|_*."""
    size = ufl.sqrt(ufl.inner(tensor, tensor) / 2)
    return tensor / ufl.max_value(1.0, size)


class DualStress:
    """Lambda on the quadrature points of ``quadrature_degree``, and its updates."""

    def __init__(self, velocity: fem.Function, strain_rate: Callable[[Any], Any],
                 shear_rate_eps: Callable[[Any], Any], quadrature_degree: int) -> None:
        """``strain_rate``: D(w) of the forms' coordinates; ``shear_rate_eps``:
        |gamma_dot|_eps(w)."""
        mesh = velocity.function_space.mesh
        element = basix.ufl.quadrature_element(mesh.basix_cell(),
                                               value_shape=ufl.shape(strain_rate(velocity)),
                                               degree=quadrature_degree)
        self.space = fem.functionspace(mesh, element)
        self.dual = fem.Function(self.space, name="stress_direction")
        self._next = fem.Function(self.space)
        self.velocity = velocity
        V = velocity.function_space
        self.frozen, self.previous, self.step = (fem.Function(V) for _ in range(3))
        self.rate, self.strain_rate = shear_rate_eps, strain_rate
        points = self.space.element.interpolation_points
        strain = self.strain
        self._primal = fem.Expression(_project(strain(velocity) / self.rate(velocity)), points)
        old, delta, lam = self.previous, self.step, self.dual
        rate_old = self.rate(old)
        change = ufl.inner(strain(old), strain_rate(delta)) / rate_old   # d|gamma_dot|
        self._update = fem.Expression(
            _project((strain(old) + strain(delta) - lam * change) / rate_old), points)
        self._projected = fem.Expression(_project(lam), points)

    def strain(self, w: Any) -> Any:
        """2 D(w)."""
        return 2 * self.strain_rate(w)

    def direction(self, velocity: Any) -> Any:
        """Lambda + (2 D(u) - Lambda |gamma_dot|_eps(u)) / |gamma_dot|_eps(u_frozen): equal
        to S = 2 D(u) / |gamma_dot|_eps where u_frozen = u, with the primal-dual derivative."""
        lam = self.dual
        return lam + (self.strain(velocity) - lam * self.rate(velocity)) / self.rate(self.frozen)

    def _set(self, expression: fem.Expression) -> None:
        self._next.interpolate(expression)
        self.dual.x.array[:] = self._next.x.array

    def start(self, initialize: bool) -> None:
        """At a solve's first iterate: Lambda = S(u) if ``initialize``, else Lambda
        projected (after a predictor); remember u."""
        self._set(self._primal if initialize else self._projected)
        self.previous.x.array[:] = self.velocity.x.array

    def after_step(self) -> None:
        """After a Newton step: Lambda on the linearised constraint, projected."""
        self.step.x.array[:] = self.velocity.x.array - self.previous.x.array
        self._set(self._update)
        self.previous.x.array[:] = self.velocity.x.array

    def freeze(self) -> None:
        """u_frozen = u: before each Jacobian assembly."""
        self.frozen.x.array[:] = self.velocity.x.array
