"""What a problem is made of, before any finite element: grains, boundary conditions,
the flow-rate constraint and a load path (DESIGN.md §2, §3).

``solver.scenes`` builds these from a case; ``solver.forms`` turns them into UFL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from solver.rheology import Rheology


@dataclass(slots=True)
class Grains:
    """The granular material and gravity, SI."""

    grain_diameter: float
    grain_density: float
    rheology: Rheology
    gravity: tuple[float, float]


@dataclass(slots=True)
class CoulombWall:
    """Coulomb friction, eq. (culomb): tau_w = tan(delta) sigma_w, imposed by Nitsche."""

    friction_angle_deg: float

    @property
    def tan_delta(self) -> float:
        return math.tan(math.radians(self.friction_angle_deg))


@dataclass(slots=True)
class NoSlipWall:
    """u = 0 (Dirichlet): a layer of grains glued to the wall."""


@dataclass(slots=True)
class Symmetry:
    """Axis-aligned symmetry line: velocity component ``component`` (0 = x) is 0."""

    component: int = 0


@dataclass(slots=True)
class Axis:
    """The axis r = 0 of an axisymmetric domain: u_r = 0 (Dirichlet). No traction
    condition: in the measure r dr dz its boundary term has the weight r = 0."""


@dataclass(slots=True)
class Opening:
    """Boundary the grains cross: normal traction -(normal_stress + lambda) n.

    normal_stress is compressive (> 0 pushes on the grains, e.g. a surcharge on a top);
    flow_rate_multiplier adds the global unknown lambda (fixed by a FlowRate);
    zero_velocity_components are held at 0 by Dirichlet conditions (0 = u_x).

    pressure_imposed: the grains cross freely (a silo's orifice or free top, a hopper's
    outlet), and the pressure equals the normal stress there (Dirichlet; 0 when traction
    free). With sigma = p (-I + G S) and |G S n| < 1 (G < 1/sqrt(2)), sigma.n = -s n holds
    only if p = s: imposed weakly (the natural condition alone), the discrete solution
    keeps a pressure on the opening that differs from s (at an orifice it carries
    pressure; at a free top, dragged down by the walls, it turns negative near them:
    docs/decisions/orifice.md). The mass flux through it is the one the mass equation
    carries (``GranularForms.imposed_pressure_flux``).

    inflow_at_rest: grains enter through it at the density of the jammed state,
    rho_p phi_max (a silo's top fed with material at rest), not at the state's own density
    there, which dilates where p -> 0 and the walls shear the top layer.
    """

    normal_stress: float = 0.0
    flow_rate_multiplier: bool = False
    zero_velocity_components: tuple[int, ...] = ()
    pressure_imposed: bool = False
    inflow_at_rest: bool = False

    @property
    def traction_free(self) -> bool:
        """sigma.n = 0: no load, no multiplier, no velocity held (a silo's orifice)."""
        return (self.normal_stress == 0 and not self.flow_rate_multiplier
                and not self.zero_velocity_components)


@dataclass(slots=True)
class FlowRate:
    """Mass flux out through ``boundary`` = mass_flow_rate [kg/(m s)] of the solved domain."""

    boundary: str
    mass_flow_rate: float


BoundaryCondition = CoulombWall | NoSlipWall | Symmetry | Axis | Opening


@dataclass(frozen=True, slots=True)
class LoadSteps:
    """Step control of a load path (``solver.continuation.StepPolicy`` in t)."""

    first_step: float
    max_step: float
    min_step: float
    max_stages: int

    @classmethod
    def from_case(cls, case: Any) -> LoadSteps:
        s = case.solver.load_continuation
        return cls(s.first_step, s.max_step, s.min_step, s.max_stages)


@dataclass(slots=True)
class LoadPath:
    """A continuation in loads, walked inside the regularisation walk.

    The ``constants`` (e.g. ``GranularForms.boundary_constants["inlet"]``, a surcharge)
    move linearly from ``start`` to ``end`` as t goes from 0 to 1: the regularisation is
    walked at t = 0, where the problem is easy (e.g. a developing chute loaded at its
    saturated pressure is fully developed), down to ``eps_hat`` (or to its final value
    if that is larger; inf: at the walk's first eps); t is walked there, then the
    regularisation to its end at t = 1 (``solver.newton``).
    """

    constants: list[Any]        # fem.Constants
    start: list[float]
    end: list[float]
    steps: LoadSteps
    label: str = "load"
    eps_hat: float | None = None
    last_step: float | None = None
    """None: the step control alone; a load change: above it from the end, no step goes
    more than half of the remaining way, and the last step is at most this change (a
    silo's orifice: ``solver.guess.orifice_load_path``)."""

    def halve_until(self) -> float | None:
        """``last_step`` in t (``solver.continuation.StepPolicy.halve_until``)."""
        span = max(abs(b - a) for a, b in zip(self.start, self.end, strict=True))
        return None if self.last_step is None or span == 0 else self.last_step / span

    def set(self, t: float) -> None:
        for constant, a, b in zip(self.constants, self.start, self.end, strict=True):
            constant.value = a + t * (b - a)

    def values(self, t: float) -> list[float]:
        return [a + t * (b - a) for a, b in zip(self.start, self.end, strict=True)]
