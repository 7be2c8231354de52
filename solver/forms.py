"""Weak form of the steady compressible mixing-length model, written once.

Unknowns: velocity u (P2 vector), pressure p (P1) and, when a flow rate is imposed,
a real number lambda (a normal stress on the flow-rate-controlled ends). The solid
fraction is not an unknown: the equation of state, eq. (EoS), eliminates it,

    phi = F^-1(I),   I = d |gamma_dot|_eps sqrt(rho_p / p_+),

with the regularised law of ``solver.regularization`` (|gamma_dot|_eps, the smooth
pressure floor p_+, the cap on I). Then

    eta = p_+ G(phi) / |gamma_dot|_eps                         eq. (eta2)
    sigma = -p I + 2 eta D(u),   rho = rho_p phi

and the residual is, for all test functions (v, q, mu), a sum of terms each built by
one function below:

    momentum (``_momentum``), eqs. (mod2)-(mod3):
        int rho (grad u) u . v + sigma : grad v - rho g . v dx + boundary terms
    mass (``_mass``), eq. (mod1), div(rho u) = 0 integrated by parts:
        -int rho u . grad q dx + int_openings rho (u . n) q ds
      (q = 1 gives the exact discrete balance: what enters leaves)
    flow rate (``_flow_rate``, only with a FlowRate condition):
        int_outlet rho (u . n) mu ds - Mdot_domain mu

Boundary conditions (``solver.conditions``, one per named boundary of the mesh):

* ``CoulombWall`` (``_coulomb_wall``), eq. (culomb), |tau_w| = tan(delta) sigma_n, by
  Nitsche's method: no penetration u.n = 0 through the consistent normal-stress term and
  the penalty gamma_N eta / h_n; the tangential traction -tan(delta) sigma_n+ u_t /
  |u_t|_eps_u with sigma_n smooth-floored at 0 (a wall cannot pull). ``friction_threshold``
  "stress": sigma_n = -n.sigma.n (default), or "nitsche": the Nitsche normal stress
  -n.sigma.n + gamma_N eta / h_n u.n (Chouly, Hild & Renard's friction threshold); both
  equal -n.sigma.n for the exact solution, u.n = 0. With "stress" the threshold carries
  the O(h^2) error of the discrete stress on the wall and the velocity L2 rate is 2, not
  3; "nitsche" restores 3.1 (tests/test_mms.py). It is not the default because at the
  edge of the model (chute at delta = 32 deg, wall I = 3.6) it converges to a stuck-wall
  state far from the 1D slip solution where "stress" fails (exit 3).
* ``NoSlipWall``: u = 0 (Dirichlet). ``Symmetry``: the velocity component across an
  axis-aligned symmetry line is 0 (Dirichlet), the tangential traction is free.
* ``Opening`` (``_opening``): normal traction -(s + lambda) n with a prescribed
  compressive normal stress s (surcharge) and, with ``flow_rate_multiplier``, the
  global unknown lambda; optionally some velocity components held at 0 (the chute's
  ends keep u_x = 0, DESIGN.md §3).
* ``FlowRate``: the mass flux out through one opening equals Mdot_domain (the flow rate
  of the solved domain: half of the whole width's when a symmetry line halves it).
* ``Axis`` (axisymmetric): u_r = 0 on r = 0 (Dirichlet); no traction condition.

Planar or axisymmetric (``solver.coordinates``): the terms are written once with the
coordinates' gradient (eq. cyl there: 3x3 with the hoop rate u_r / r in (r, z)), identity,
vectors and measures (r dr dz, weighted by r / d); in the planar case UFL's own.

The residual blocks are divided by rho_p |g| d^2 (momentum) and rho_p sqrt(|g| d) d
(mass, flow rate), so that the Newton residual norm is dimensionless and balanced. Every
number that changes between cases or continuation steps is a ``fem.Constant``
(``GranularForms.constants``): the forms are compiled once.
"""

from __future__ import annotations

import solver.environment  # noqa: F401  (MPI before dolfinx)

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import basix.ufl
import dolfinx
import numpy as np
import ufl
from dolfinx import fem
from dolfinx.fem.forms import derivative_block

from solver.conditions import (
    Axis,
    BoundaryCondition,
    CoulombWall,
    FlowRate,
    Grains,
    LoadPath,
    NoSlipWall,
    Opening,
    Symmetry,
)
from solver.coordinates import Coordinates
from solver.dual import DualStress
from solver.regularization import FloorLayer, RegularisedLaw, Scales
from solver.rheology import PARAMETER_NAMES
from solver.wellposedness import barker_gray_ufl, ill_posed_ufl

if TYPE_CHECKING:
    from solver.case import SolverOptions


class DomainMesh(Protocol):
    """What the forms need from a mesh builder (meshes.DomainMesh satisfies it)."""

    mesh: dolfinx.mesh.Mesh
    facet_tags: dolfinx.mesh.MeshTags
    boundaries: dict[str, int]

    def distance(self, name: str, points: np.ndarray) -> np.ndarray: ...


ELEMENTS: dict[str, tuple[int, int]] = {"taylor_hood": (2, 1), "p1p1": (1, 1)}
"""(velocity degree, pressure degree) of each velocity/pressure pair."""


@dataclass(frozen=True, slots=True)
class FormOptions:
    """Discretisation and regularisation choices; the keys and defaults are the case
    schema's ``solver`` section (``from_solver``): docs/case-file.md."""

    element: str
    equal_order_stabilization: float
    quadrature_degree: int
    nitsche_penalty: float
    friction_threshold: str
    inertia: bool
    eps_hat: float                 # regularisation the forms start at (the walk changes it)
    eps_u_hat: float
    pressure_floor_hat: float
    pressure_stabilization: float
    inertial_number_cap: float
    linearization: str             # "primal" | "primal_dual" (``DualStress``)
    shear_rate_resolution: float   # kappa_h of the shear rate's cell term
    floor_layers: tuple[FloorLayer, ...] = ()   # raised next to free tops, outlets' edges

    @classmethod
    def from_solver(cls, s: SolverOptions) -> FormOptions:
        """The options of a case's ``solver`` section, starting at the walk's first eps."""
        r = s.regularization
        return cls(element=s.element, equal_order_stabilization=s.equal_order_stabilization,
                   quadrature_degree=s.quadrature_degree, nitsche_penalty=s.nitsche_penalty,
                   friction_threshold=s.friction_threshold, inertia=s.inertia,
                   eps_hat=s.continuation.start, eps_u_hat=s.continuation.start,
                   pressure_floor_hat=r.pressure_floor,
                   pressure_stabilization=s.pressure_stabilization,
                   inertial_number_cap=r.inertial_number_cap,
                   linearization=s.newton.linearization,
                   shear_rate_resolution=r.shear_rate_resolution)


@dataclass
class GranularForms:
    """Unknowns, residual blocks, Dirichlet conditions and derived fields of one problem."""

    mesh: dolfinx.mesh.Mesh
    velocity: fem.Function
    pressure: fem.Function
    multiplier: fem.Function | None
    residual: list[ufl.Form]
    bcs: list[fem.DirichletBC]
    constants: dict[str, fem.Constant]
    derived: dict[str, ufl.core.expr.Expr]
    mass_flux: dict[str, ufl.Form]
    boundary_conditions: dict[str, BoundaryCondition]
    coordinates: Coordinates
    """Planar or axisymmetric; its ``weight`` turns an integrand into the forms' measure."""
    boundary_constants: dict[str, fem.Constant] = field(default_factory=dict)
    """tan(delta) of each Coulomb wall, normal stress of each opening (by boundary name)."""
    load_path: LoadPath | None = None
    """Optional continuation in loads inside the regularisation walk (set by the guess)."""
    preconditioner: list[list[ufl.Form | None]] | None = None
    """Block matrix the iterative linear solver builds its preconditioner from
    (``_preconditioner``)."""
    jacobian: list[list[ufl.Form | None]] | None = None
    """The primal-dual Jacobian (``solver.dual``); None: the derivative of ``residual``."""
    dual: DualStress | None = None

    @property
    def unknowns(self) -> list[fem.Function]:
        """[u, p] or [u, p, lambda]: the order of the residual blocks."""
        return [f for f in (self.velocity, self.pressure, self.multiplier) if f is not None]

    @property
    def dofs(self) -> int:
        """Global number of unknowns."""
        return sum(f.function_space.dofmap.index_map.size_global
                   * f.function_space.dofmap.index_map_bs for f in self.unknowns)

    @property
    def scales(self) -> Scales:
        """The problem's magnitudes (floats)."""
        c = self.constants
        return Scales(float(c["grain_diameter"].value), float(c["grain_density"].value),
                      float(np.linalg.norm(c["gravity"].value)))

    def unknown_scales(self) -> list[float]:
        """Magnitudes that make the unknowns dimensionless: sqrt(|g| d) for u, rho_p |g| d
        for p and lambda (Newton's step test uses them)."""
        scales = self.scales
        return [scales.velocity, scales.stress, scales.stress][:len(self.unknowns)]

    def set_regularization(self, eps_hat: float, eps_u_hat: float) -> None:
        self.constants["eps_hat"].value = eps_hat
        self.constants["eps_u_hat"].value = eps_u_hat

    @property
    def regularization(self) -> tuple[float, float]:
        return float(self.constants["eps_hat"].value), float(self.constants["eps_u_hat"].value)

    def assemble_mass_flux(self, boundary: str) -> float:
        """int rho u.n over ``boundary`` [kg/(m s)], summed over ranks."""
        local = fem.assemble_scalar(fem.form(self.mass_flux[boundary]))
        return self.mesh.comm.allreduce(local)

    def imposed_pressure_flux(self, boundary: str, facets: np.ndarray) -> float:
        """Mass flux out through a free outlet (``Opening.pressure_imposed``) as the mass
        equation carries it [kg/(m s)]: its own integral minus the mass equation's
        residual tested with the outlet's nodal indicator. Its pressure is prescribed, so
        the mass equation is not tested there; this is the flux that balances what the
        other openings carry (the discrete balance is exact for it), while the integral
        at the outlet feels the under-resolved dilation of p -> 0 (docs/decisions/orifice.md)."""
        space = self.pressure.function_space
        indicator = fem.Function(space)
        dofs = fem.locate_dofs_topological(space, self.mesh.topology.dim - 1, facets)
        indicator.x.array[dofs] = 1.0
        test = self.residual[1].arguments()[0]
        tested = fem.form(ufl.replace(self.residual[1], {test: indicator}))
        residual = self.mesh.comm.allreduce(fem.assemble_scalar(tested))
        return self.assemble_mass_flux(boundary) - residual * self.scales.mass_residual

    @property
    def _stored(self) -> list[fem.Function]:
        """The unknowns, then the dual stress direction if there is one."""
        return self.unknowns + ([self.dual.dual] if self.dual is not None else [])

    def state(self) -> list[np.ndarray]:
        """Copy of the unknowns' arrays (ghosts included; the dual's last)."""
        return [f.x.array.copy() for f in self._stored]

    def restore(self, state: list[np.ndarray]) -> None:
        for f, values in zip(self._stored, state, strict=True):
            f.x.array[:] = values


@dataclass
class _Terms:
    """The UFL objects every term builder uses: unknowns, tests, measures and the law."""

    mesh: dolfinx.mesh.Mesh
    facet_tags: dolfinx.mesh.MeshTags
    spaces: list[fem.FunctionSpace]
    unknowns: list[fem.Function]          # u, p (, lambda)
    tests: tuple
    trials: tuple
    c: dict[str, fem.Constant]
    law: RegularisedLaw
    options: FormOptions
    coordinates: Coordinates
    dx: Any = field(init=False)       # cells, facets, interior facets: weighted (r / d)
    ds: Any = field(init=False)       # in (r, z), UFL's own measures in (x, y)
    dS: Any = field(init=False)
    fields: dict[str, Any] = field(init=False)

    def __post_init__(self) -> None:
        metadata = {"quadrature_degree": self.options.quadrature_degree}
        measure = self.coordinates.measure
        self.dx = measure(ufl.Measure("dx", domain=self.mesh, metadata=metadata))
        self.ds = measure(ufl.Measure("ds", domain=self.mesh, subdomain_data=self.facet_tags,
                                      metadata=metadata))
        self.dS = measure(ufl.Measure("dS", domain=self.mesh, metadata=metadata), "+")
        self.fields = _constitutive_fields(self.law, self.coordinates, self.u, self.p,
                                           self.resolution)

    @property
    def u(self) -> fem.Function:
        return self.unknowns[0]

    @property
    def p(self) -> fem.Function:
        return self.unknowns[1]

    @property
    def resolution(self) -> Any | None:
        """kappa_h h: the length of the shear rate's cell term (``_resolved_shear_rate``);
        None without the term (kappa_h = 0: the forms do not carry it)."""
        if self.options.shear_rate_resolution == 0:
            return None
        return self.c["shear_rate_resolution"] * ufl.CellDiameter(self.mesh)

    @property
    def n(self) -> ufl.FacetNormal:
        return ufl.FacetNormal(self.mesh)

    direction: Any = None   # S of the deviatoric stress p_+ G S (None: 2 D(u) / |gamma_dot|_eps)

    def sigma(self) -> Any:
        """sigma = -p I + 2 eta D(u), eq. (mod3) with the viscosity (eta2), D(u) of the
        coordinates (3x3 with the hoop rate in (r, z)); with the primal-dual Jacobian's
        direction S (``DualStress``), -p I + p_+ G S."""
        f, coordinates = self.fields, self.coordinates
        identity = coordinates.identity()
        if self.direction is None:
            return -self.p * identity + 2 * f["viscosity"] * coordinates.strain_rate(self.u)
        return -self.p * identity + f["floored_pressure"] * f["friction"] * self.direction


def _resolved_shear_rate(law: RegularisedLaw, coordinates: Coordinates, w: Any,
                         resolution: Any | None) -> Any:
    """|gamma_dot|_eps with the cell term: sqrt(2 D:D + (kappa_h h)^2 2 grad D : grad D
    + eps^2), ``resolution`` = kappa_h h (None: sqrt(2 D:D + eps^2)).

    Why: where the creeping zone meets the flow, |gamma_dot| crosses zero inside cells
    (D(u) is linear in a P2 cell) and eta = p_+ G / |gamma_dot|_eps peaks there over a
    width eps / |grad gamma_dot|; once eps falls below about h |grad gamma_dot| the
    quadrature no longer resolves that peak, the discrete residual turns rough in u and
    the eps walk stalls (the finer the mesh, the lower the eps it reaches). The cell term
    bounds the rate from below by about kappa_h h |grad gamma_dot| in each cell, so eta
    varies by a bounded factor inside any cell; where the flow is smooth it changes
    |gamma_dot|^2 by O(h^2) (docs/decisions/shear-rate-resolution.md)."""
    D = coordinates.strain_rate(w)
    if resolution is None:
        return law.shear_rate(2 * ufl.inner(D, D))
    grad_D = ufl.grad(D)
    return law.shear_rate(2 * ufl.inner(D, D)
                          + resolution * resolution * 2 * ufl.inner(grad_D, grad_D))


def _constitutive_fields(law: RegularisedLaw, coordinates: Coordinates, u: Any, p: Any,
                         resolution: Any | None) -> dict[str, Any]:
    """The law at (u, p): eqs. (EoS), (eta2), (hyps) regularised (solver.regularization);
    D(u) with the hoop rate in (r, z) (``solver.coordinates``); ``resolution``: kappa_h h
    of the cell term (``_resolved_shear_rate``)."""
    D = coordinates.strain_rate(u)
    shear_rate_squared = 2 * ufl.inner(D, D)
    shear_rate_eps = _resolved_shear_rate(law, coordinates, u, resolution)
    pressure = ufl.variable(p)
    p_plus = law.floored_pressure(pressure)
    phi = law.solid_fraction(shear_rate_eps, p_plus)
    friction = law.friction(phi)
    return {"shear_rate": ufl.sqrt(shear_rate_squared), "regularized_shear_rate": shear_rate_eps,
            "floored_pressure": p_plus,
            "inertial_number": law.inertial_number(shear_rate_eps, p_plus),
            "solid_fraction": phi, "dphi_dp": ufl.diff(phi, pressure), "friction": friction,
            "viscosity": law.viscosity(p_plus, friction, shear_rate_eps),
            "density": law.grain_density * phi}


def _constant(mesh: dolfinx.mesh.Mesh, value: Any) -> fem.Constant:
    return fem.Constant(mesh, np.asarray(value, dtype=dolfinx.default_scalar_type))


def _constants(mesh: dolfinx.mesh.Mesh, grains: Grains, options: FormOptions
               ) -> dict[str, fem.Constant]:
    """Every number of the forms that may change at run time (no recompilation)."""
    rh = grains.rheology
    values = {name: getattr(rh, name) for name in PARAMETER_NAMES}
    values.update(grain_diameter=grains.grain_diameter, grain_density=grains.grain_density,
                  gravity=grains.gravity, eps_hat=options.eps_hat,
                  eps_u_hat=options.eps_u_hat, pressure_floor_hat=options.pressure_floor_hat,
                  nitsche_penalty=options.nitsche_penalty,
                  inertia=1.0 if options.inertia else 0.0,
                  pressure_stabilization=options.pressure_stabilization,
                  inertial_number_cap=options.inertial_number_cap,
                  shear_rate_resolution=options.shear_rate_resolution,
                  equal_order_stabilization=options.equal_order_stabilization)
    return {name: _constant(mesh, value) for name, value in values.items()}


def _law(c: dict[str, fem.Constant], grains: Grains, pressure_floor_hat: Any) -> RegularisedLaw:
    """The regularised law on the UFL constants of ``c``, with the floor ``pressure_floor_hat``
    (``_pressure_floor``)."""
    return RegularisedLaw.from_dimensionless(
        grains.rheology, _scales(c), eps_hat=c["eps_hat"], eps_u_hat=c["eps_u_hat"],
        pressure_floor_hat=pressure_floor_hat,
        inertial_number_cap=c["inertial_number_cap"],
        constants={name: c[name] for name in PARAMETER_NAMES})


def _pressure_floor(domain: DomainMesh, space: fem.FunctionSpace, c: dict[str, fem.Constant],
                    layers: tuple[FloorLayer, ...]) -> Any:
    """The floor [rho_p |g| d]: the constant ``pressure_floor_hat``, raised next to free
    tops and at free outlets' edges to the largest ``FloorLayer`` floor_hat
    exp(-distance / thickness), interpolated in ``space`` (P1: the floor varies over a
    layer of cells)."""
    if not layers:
        return c["pressure_floor_hat"]
    points = space.tabulate_dof_coordinates()

    def distance(layer: FloorLayer) -> np.ndarray:
        if layer.corners_with:
            return domain.corner_distance(layer.boundary, layer.corners_with, points)
        return domain.distance(layer.boundary, points)

    raised = fem.Function(space, name="raised_pressure_floor")
    raised.x.array[:] = np.max([layer.floor_hat * np.exp(-distance(layer) / layer.thickness)
                                for layer in layers], axis=0)
    return ufl.max_value(c["pressure_floor_hat"], raised)


def _spaces(mesh: dolfinx.mesh.Mesh, element: str, with_multiplier: bool
            ) -> list[fem.FunctionSpace]:
    """Taylor-Hood P2/P1 or P1/P1, plus a real number for the flow-rate multiplier."""
    cell, dtype = mesh.basix_cell(), mesh.geometry.x.dtype
    velocity_degree, pressure_degree = ELEMENTS[element]
    spaces = [fem.functionspace(mesh, basix.ufl.element(
                  "Lagrange", cell, velocity_degree, shape=(mesh.geometry.dim,), dtype=dtype)),
              fem.functionspace(mesh, basix.ufl.element("Lagrange", cell, pressure_degree,
                                                        dtype=dtype))]
    if with_multiplier:
        spaces.append(fem.functionspace(mesh, basix.ufl.real_element(cell, value_shape=(),
                                                                     dtype=dtype)))
    return spaces


def _momentum(t: _Terms) -> ufl.Form:
    """Bulk momentum, eqs. (mod2)-(mod3): rho (grad u) u . v + sigma : grad v - rho g . v.

    The inertia is written in the convective form rho (grad u) u. It equals the paper's
    div(rho u (x) u) = rho (grad u) u + u div(rho u) only where div(rho u) = 0, which the
    mass equation holds weakly (exactly for the continuous solution); the convective form
    needs no boundary term on the openings and keeps the Jacobian's inertia block free of
    the mass residual. In (r, z) the gradients are the 3x3 ones of ``solver.coordinates``:
    sigma : grad v carries sigma_thetatheta v_r / r, and dx is r dr dz.
    """
    u, v, coordinates = t.u, t.tests[0], t.coordinates
    rho, g = t.fields["density"], t.c["gravity"]
    inertia = ufl.dot(ufl.dot(coordinates.grad(u), coordinates.vector(u)), coordinates.vector(v))
    return (t.c["inertia"] * rho * inertia
            + ufl.inner(t.sigma(), coordinates.grad(v)) - rho * ufl.dot(g, v)) * t.dx


def _mass(t: _Terms) -> ufl.Form:
    """Bulk mass, eq. (mod1): -rho u . grad q (div(rho u) = 0 integrated by parts; the
    openings add their flux), plus the pressure stabilisations."""
    u, q = t.u, t.tests[1]
    mass = -t.fields["density"] * ufl.dot(u, ufl.grad(q)) * t.dx + _pressure_stabilization(t)
    velocity_degree, pressure_degree = ELEMENTS[t.options.element]
    if velocity_degree == pressure_degree:
        mass += _equal_order_stabilization(t)
    return mass


def _pressure_stabilization(t: _Terms) -> ufl.Form:
    """Continuous interior penalty on the pressure gradient's jumps, for the mass equation.

    Through the EoS the density depends on p (rho = rho_p F^-1(I), I ~ p^(-1/2)), so the
    mass equation div(rho u) = 0 transports p along the streamlines with the velocity
    beta = (d rho/d p) u = rho_p |dphi/dp| u. Galerkin P1 has no control of that
    transport across the streamlines: a developing flow grows streamwise pressure stripes
    from its inlet, one cell wide. The term (Burman & Hansbo's CIP, with |beta| for the
    crosswind modes)

        gamma_p sum_F int_F h_F^2 {|beta|} [[grad p]] . [[grad q]] dS

    damps them and vanishes where p is linear across the facets (exactly in a fully
    developed chute, p uniform); it is weakly consistent, O(h^2 |grad grad p|) per facet.
    """
    f, law = t.fields, t.law
    speed = ufl.sqrt(ufl.dot(t.u, t.u) + law.eps_u * law.eps_u)
    beta = law.grain_density * abs(f["dphi_dp"]) * speed
    h_f = ufl.FacetArea(t.mesh)
    return t.c["pressure_stabilization"] * h_f("+") * h_f("+") * ufl.avg(beta) \
        * ufl.inner(ufl.jump(ufl.grad(t.p)), ufl.jump(ufl.grad(t.tests[1]))) * t.dS


def _equal_order_stabilization(t: _Terms) -> ufl.Form:
    """Brezzi-Pitkaranta term for equal-order P1/P1, added to the mass equation:

        alpha sum_K int_K rho h_K^2 / eta grad p . grad q dx

    Equal order violates the inf-sup condition (checkerboard pressure modes in the
    nearly incompressible plug, where d rho/d p -> 0); the term gives the pressure an
    H1 control scaled, like the velocity-pressure coupling, by h^2 / eta (Brezzi &
    Pitkaranta 1984). It is consistent to O(h) only, and exact where grad p = 0 (the
    fully developed chute: p uniform, so the verification against 1D is unaffected).
    """
    h = ufl.CellDiameter(t.mesh)
    return t.c["equal_order_stabilization"] * t.fields["density"] * h * h \
        / t.fields["viscosity"] * ufl.inner(ufl.grad(t.p), ufl.grad(t.tests[1])) * t.dx


def _coulomb_wall(t: _Terms, tag: int, tan_delta: fem.Constant
                  ) -> tuple[ufl.Form, ufl.Form]:
    """Nitsche's Coulomb wall, eq. (culomb) (module docstring): the momentum terms, and
    the secant (Picard) friction tan(delta) sigma_n+ (du_t . v_t) / |u_t|_eps_u that the
    iterative solver's preconditioner uses (``_preconditioner``). In (r, z) the vectors are
    (w_r, w_z, 0) and ds is r ds."""
    vector = t.coordinates.vector
    u, v, n = vector(t.u), vector(t.tests[0]), vector(t.n)
    eta = t.fields["viscosity"]
    sigma_nn = ufl.dot(n, ufl.dot(t.sigma(), n))
    u_n, v_n = ufl.dot(u, n), ufl.dot(v, n)
    u_t, v_t = u - u_n * n, v - v_n * n
    h_n = 2 * ufl.CellVolume(t.mesh) / ufl.FacetArea(t.mesh)   # cell height over the facet
    penalty = t.c["nitsche_penalty"] * eta / h_n * u_n
    threshold = -sigma_nn + (penalty if t.options.friction_threshold == "nitsche" else 0)
    compressive = t.law.floored_pressure(threshold)            # sigma_n >= 0
    slip_factor = t.law.slip_factor(ufl.dot(u_t, u_t))
    ds = t.ds(tag)
    momentum = (-sigma_nn * v_n                                # consistency
                + penalty * v_n                                # penalty
                + tan_delta * compressive * slip_factor * ufl.dot(u_t, v_t)) * ds   # culomb
    du = vector(t.trials[0])
    du_t = du - ufl.dot(du, n) * n
    secant = tan_delta * compressive * slip_factor * ufl.dot(du_t, v_t) * ds
    return momentum, secant


def _opening(t: _Terms, tag: int, bc: Opening, normal_stress: fem.Constant
             ) -> tuple[ufl.Form, ufl.Form, ufl.Form]:
    """An opening: the normal load -(s + lambda) n on the momentum, the mass flux
    rho (u . n) q on the mass equation, and the outward mass flux form. An inflow at rest
    (``Opening.inflow_at_rest``) carries the grains in at rho_p phi_max, the density of the
    jammed state F(phi) = 0: the incoming density is upwind data of the mass equation, not
    the state's own density at the opening (docs/decisions/orifice.md, "The free top's
    inflow density")."""
    lam = t.unknowns[2] if bc.flow_rate_multiplier else None
    load = normal_stress if lam is None else normal_stress + lam
    density = t.law.grain_density * t.c["phi_max"] if bc.inflow_at_rest \
        else t.fields["density"]
    flux = density * ufl.dot(t.u, t.n)
    ds = t.ds(tag)
    return load * ufl.dot(t.tests[0], t.n) * ds, flux * t.tests[1] * ds, flux * ds


def _flow_rate(t: _Terms, tag: int, flow_rate: FlowRate) -> ufl.Form:
    """int_outlet (rho u . n - Mdot / |outlet|) mu ds: the flux out equals Mdot_domain."""
    one = _constant(t.mesh, 1.0) * t.ds(tag)
    length = t.mesh.comm.allreduce(fem.assemble_scalar(fem.form(one)))
    t.c["mass_flow_rate"] = _constant(t.mesh, flow_rate.mass_flow_rate)
    t.c["flow_rate_length"] = _constant(t.mesh, length)
    return (t.fields["density"] * ufl.dot(t.u, t.n)
            - t.c["mass_flow_rate"] / t.c["flow_rate_length"]) * t.tests[2] * t.ds(tag)


def _dirichlet(space: fem.FunctionSpace, facets: np.ndarray,
               components: tuple[int, ...] | None) -> list[fem.DirichletBC]:
    """u = 0 on ``facets`` (components None), or the listed components of u = 0."""
    fdim = space.mesh.topology.dim - 1
    if components is None:
        dofs = fem.locate_dofs_topological(space, fdim, facets)
        zero = np.zeros(space.mesh.geometry.dim, dtype=dolfinx.default_scalar_type)
        return [fem.dirichletbc(zero, dofs, space)]
    return [fem.dirichletbc(dolfinx.default_scalar_type(0),
                            fem.locate_dofs_topological(space.sub(k), fdim, facets),
                            space.sub(k)) for k in components]


@dataclass
class _Boundaries:
    """What the boundary conditions add: momentum and mass terms, Dirichlet conditions,
    flux forms, constants and the preconditioner's secant friction."""

    momentum: list[ufl.Form] = field(default_factory=list)
    mass: list[ufl.Form] = field(default_factory=list)
    bcs: list[fem.DirichletBC] = field(default_factory=list)
    mass_flux: dict[str, ufl.Form] = field(default_factory=dict)
    constants: dict[str, fem.Constant] = field(default_factory=dict)
    friction_secant: list[ufl.Form] = field(default_factory=list)


def _boundary_terms(t: _Terms, domain: DomainMesh,
                    conditions: dict[str, BoundaryCondition]) -> _Boundaries:
    """Each named boundary's condition (module docstring) as terms and Dirichlet data."""
    out, V = _Boundaries(), t.spaces[0]
    for name, bc in conditions.items():
        tag = domain.boundaries[name]
        facets = domain.facet_tags.find(tag)
        if isinstance(bc, CoulombWall):
            out.constants[name] = _constant(t.mesh, bc.tan_delta)
            momentum, secant = _coulomb_wall(t, tag, out.constants[name])
            out.momentum.append(momentum)
            out.friction_secant.append(secant)
        elif isinstance(bc, NoSlipWall):
            out.bcs += _dirichlet(V, facets, None)
        elif isinstance(bc, Symmetry):
            out.bcs += _dirichlet(V, facets, (bc.component,))
        elif isinstance(bc, Axis):
            out.bcs += _dirichlet(V, facets, (0,))
        elif isinstance(bc, Opening):
            out.constants[name] = _constant(t.mesh, bc.normal_stress)
            momentum, mass, out.mass_flux[name] = _opening(t, tag, bc, out.constants[name])
            out.momentum.append(momentum)
            out.mass.append(mass)
            out.bcs += _dirichlet(V, facets, bc.zero_velocity_components)
            if bc.pressure_imposed:      # p = s on it (the Opening docstring)
                Q = t.spaces[1]
                dofs = fem.locate_dofs_topological(Q, t.mesh.topology.dim - 1, facets)
                out.bcs.append(fem.dirichletbc(out.constants[name], dofs, Q))
        else:
            raise TypeError(f"unknown boundary condition {bc!r} on {name!r}")
    return out


def _preconditioner(t: _Terms, residual: list[ufl.Form], secant: list[ufl.Form],
                    momentum_scale: Any, mass_scale: Any) -> list[list[ufl.Form | None]]:
    """Preconditioning matrix for a Schur-complement factorisation [[A, B], [C, D]] of the
    Jacobian, split velocity | (pressure, multiplier): the Jacobian blocks, plus

    * on the pressure-pressure block, the pressure mass matrix weighted by 1/(2 eta) (in
      the mass equation's scale, times rho): the Schur complement D - C A^-1 B of viscous
      flow is spectrally equivalent to it (Elman-Silvester-Wathen; for a viscosity varying
      over decades, with the viscosity inside the integral: Grinevich & Olshanskii 2009).
      The Jacobian's own pressure block D (the compressibility) is kept: where the plug's
      eta is huge the weighted mass is tiny and D dominates;
    * on the multiplier (a uniform end stress, which acts on the velocity like a uniform
      pressure shift), the same weighted mass of the uniform pressure, 1^T M 1;
    * on the velocity block, the secant (Picard) Coulomb friction beside the Jacobian's
      tangent: a slipping wall's tangent is nearly zero, which leaves the velocity block
      nearly singular along a chute (a rigid translation costs nothing).
    Measurements behind these choices: docs/decisions/iterative-preconditioner.md.
    """
    blocks = [list(row) for row in derivative_block(residual, t.unknowns, list(t.trials))]
    if secant:
        blocks[0][0] = blocks[0][0] + momentum_scale * sum(secant[1:], secant[0])
    weight = mass_scale * t.fields["density"] / (2 * t.fields["viscosity"])
    blocks[1][1] = blocks[1][1] + weight * t.trials[1] * t.tests[1] * t.dx
    if len(t.unknowns) == 3:
        blocks[2][2] = weight * t.trials[2] * t.tests[2] * t.dx
    return blocks


def _derived(t: _Terms) -> dict[str, ufl.core.expr.Expr]:
    """Fields written with the solution; the Barker-Gray criterion of the local mu(I) law
    at the run's I (ill-posed where C >= 0), and its 0/1 indicator on the sheared region."""
    f, law = t.fields, t.law
    names = ("solid_fraction", "inertial_number", "shear_rate", "regularized_shear_rate",
             "viscosity", "friction", "density")
    derived = {name: f[name] for name in names}
    derived["barker_gray"] = barker_gray_ufl(law.rheology, f["inertial_number"], law.constants)
    derived["ill_posed"] = ill_posed_ufl(law.rheology, f["inertial_number"], law.constants)
    return derived


def _check(domain: DomainMesh, conditions: dict[str, BoundaryCondition],
           flow_rate: FlowRate | None, options: FormOptions) -> bool:
    """Raise ValueError on an inconsistent problem; True if it has a flow-rate multiplier."""
    unknown = set(conditions) - set(domain.boundaries)
    if unknown:
        raise ValueError(f"boundaries {sorted(unknown)} are not in the mesh "
                         f"(it has {sorted(domain.boundaries)})")
    if flow_rate is not None and not isinstance(conditions.get(flow_rate.boundary), Opening):
        raise ValueError(f"flow rate boundary {flow_rate.boundary!r} must be an Opening")
    with_multiplier = any(isinstance(bc, Opening) and bc.flow_rate_multiplier
                          for bc in conditions.values())
    if with_multiplier != (flow_rate is not None):
        raise ValueError("an Opening with flow_rate_multiplier needs a FlowRate, and back")
    if options.friction_threshold not in ("stress", "nitsche"):
        raise ValueError(f"friction_threshold {options.friction_threshold!r}: stress or nitsche")
    if options.element not in ELEMENTS:
        raise ValueError(f"element {options.element!r} is not one of {sorted(ELEMENTS)}")
    return with_multiplier


def build_problem(domain: DomainMesh, grains: Grains,
                  conditions: dict[str, BoundaryCondition],
                  flow_rate: FlowRate | None = None, *, options: FormOptions,
                  axisymmetric: bool) -> GranularForms:
    """The UFL residual of the model on ``domain`` (see the module docstring), in (x, y)
    or, ``axisymmetric``, in the (r, z) half plane (``solver.coordinates``)."""
    mesh = domain.mesh
    spaces = _spaces(mesh, options.element, _check(domain, conditions, flow_rate, options))
    W = ufl.MixedFunctionSpace(*spaces)
    names = ("velocity", "pressure", "end_stress")
    unknowns = [fem.Function(space, name=name) for space, name in zip(spaces, names)]
    c = _constants(mesh, grains, options)
    coordinates = Coordinates(mesh, axisymmetric, c["grain_diameter"])
    t = _Terms(mesh, domain.facet_tags, spaces, unknowns, ufl.TestFunctions(W),
               ufl.TrialFunctions(W), c,
               _law(c, grains, _pressure_floor(domain, spaces[1], c, options.floor_layers)),
               options, coordinates)
    bounds = _boundary_terms(t, domain, conditions)
    scales = _scales(c)
    momentum_scale, mass_scale = 1 / scales.momentum_residual, 1 / scales.mass_residual
    total = momentum_scale * sum(bounds.momentum, _momentum(t)) \
        + mass_scale * sum(bounds.mass, _mass(t))
    if flow_rate is not None:
        total += mass_scale * _flow_rate(t, domain.boundaries[flow_rate.boundary], flow_rate)
    residual = ufl.extract_blocks(total)
    dual, jacobian = _primal_dual(t, total, momentum_scale) \
        if options.linearization == "primal_dual" else (None, None)
    return GranularForms(
        mesh=mesh, velocity=unknowns[0], pressure=unknowns[1],
        multiplier=unknowns[2] if len(unknowns) == 3 else None, residual=residual,
        bcs=bounds.bcs, constants=c, derived=_derived(t), mass_flux=bounds.mass_flux,
        boundary_conditions=dict(conditions), coordinates=coordinates,
        boundary_constants=bounds.constants,
        preconditioner=_preconditioner(t, residual, bounds.friction_secant,
                                       momentum_scale, mass_scale),
        jacobian=jacobian, dual=dual)


def _primal_dual(t: _Terms, total: ufl.Form, momentum_scale: Any
                 ) -> tuple[DualStress, list[list[ufl.Form | None]]]:
    """The dual stress direction and the Jacobian of ``total`` with the bulk momentum's S
    linearised by it (``solver.dual``); the boundary terms keep the primal S."""
    def rate(w: Any) -> Any:
        return _resolved_shear_rate(t.law, t.coordinates, w, t.resolution)
    dual = DualStress(t.u, t.coordinates.strain_rate, rate, t.options.quadrature_degree)
    primal = momentum_scale * _momentum(t)
    t.direction = dual.direction(t.u)
    total_pd = total - primal + momentum_scale * _momentum(t)
    t.direction = None
    jacobian = derivative_block(ufl.extract_blocks(total_pd), t.unknowns, list(t.trials))
    return dual, [list(row) for row in jacobian]


def _scales(c: dict[str, fem.Constant]) -> Scales:
    """The problem's magnitudes as UFL expressions of its constants."""
    g = c["gravity"]
    return Scales(c["grain_diameter"], c["grain_density"], ufl.sqrt(ufl.dot(g, g)), "ufl")
