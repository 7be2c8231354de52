"""Weak form of the steady compressible mixing-length model, written once.

Unknowns: velocity u (P2 vector), pressure p (P1) and, when a flow rate is imposed,
a real number lambda (a normal stress on the flow-rate-controlled ends). The solid
fraction is not an unknown: the equation of state, eq. (EoS),

    d |gamma_dot| = sqrt(p / rho_p) F(phi)      =>   phi = F^-1(I),
    I = d |gamma_dot|_eps sqrt(rho_p / p_+),

eliminates it, with the regularised shear rate |gamma_dot|_eps = sqrt(2 D:D + eps^2)
and a smooth floor p_+ = (p + sqrt(p^2 + p_floor^2)) / 2 of the pressure. Then

    eta = p_+ G(phi) / |gamma_dot|_eps                         eq. (eta2)
    sigma = -p I + 2 eta D(u),   rho = rho_p phi

and the residual is, for all test functions (v, q, mu),

    momentum, eqs. (mod2)-(mod3):
        int rho (grad u) u . v + sigma : grad v - rho g . v dx + boundary terms
    mass, eq. (mod1), div(rho u) = 0 integrated by parts:
        -int rho u . grad q dx + int_openings rho (u . n) q ds
      (q = 1 gives the exact discrete balance: what enters leaves)
    flow rate (only with a FlowRate condition):
        int_outlet rho (u . n) mu ds - Mdot_domain mu

Boundary conditions (one per named boundary of the mesh):

* ``CoulombWall`` -- eq. (culomb), |tau_w| = tan(delta) sigma_n, by Nitsche's method:
  no penetration u.n = 0 through the consistent normal-stress term and the penalty
  gamma_N eta / h_n; the tangential traction -tan(delta) sigma_n+ u_t / |u_t|_eps_u
  with sigma_n smooth-floored at 0 (a wall cannot pull): ``friction_threshold``
  "stress", sigma_n = -n.sigma.n (default), or "nitsche", the Nitsche normal stress
  -n.sigma.n + gamma_N eta / h_n u.n (Chouly, Hild & Renard's friction threshold; both
  equal -n.sigma.n for the exact solution, u.n = 0). With "stress" the threshold carries
  the O(h^2) error of the discrete stress on the wall and the velocity L2 rate is 2, not
  3; "nitsche" restores 3.1 (tests/test_mms.py). It is not the default because at the
  edge of the model (chute at delta = 32 deg, wall I = 3.6) it converges to a stuck-wall
  state far from the 1D slip solution where "stress" fails (exit 3).
* ``NoSlipWall`` -- u = 0 (Dirichlet).
* ``Symmetry`` -- the velocity component across an axis-aligned symmetry line is 0
  (Dirichlet), the tangential traction is free.
* ``Opening`` -- inlet, outlet, orifice, top: normal traction -(s + lambda) n with a
  prescribed compressive normal stress s (surcharge) and, if ``flow_rate_multiplier``,
  the global unknown lambda; optionally some velocity components held at 0 (the
  chute's ends keep u_x = 0, see DESIGN.md §3).
* ``FlowRate`` -- not a boundary but a constraint: the mass flux out through one
  opening equals Mdot_domain (the flow rate of the solved domain: half of the whole
  width's when a symmetry line halves it); lambda is its multiplier.

Regularisation scales (so the continuation parameters are dimensionless):
eps = eps_hat sqrt(|g|/d), eps_u = eps_u_hat sqrt(|g| d), p_floor = p_floor_hat rho_p |g| d.
The residual blocks are divided by rho_p |g| d^2 (momentum) and rho_p sqrt(|g| d) d
(mass, flow rate) so that the Newton residual norm is dimensionless and balanced.

Preconditioner (``GranularForms.preconditioner``, used by the iterative linear solver of
``solver.newton``): the Jacobian blocks with three changes that make a Schur-complement
block factorisation work, see ``_preconditioner``.

Every number that changes between cases or continuation steps is a ``fem.Constant``
(``GranularForms.constants``): the forms are compiled once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import basix.ufl
import dolfinx
import numpy as np
import ufl
from dolfinx import fem
from dolfinx.fem.forms import derivative_block

from solver.rheology import PARAMETER_NAMES, Rheology
from solver.wellposedness import barker_gray_ufl, ill_posed_ufl

class DomainMesh(Protocol):
    """What the forms need from a mesh builder (meshes.DomainMesh satisfies it)."""

    mesh: dolfinx.mesh.Mesh
    facet_tags: dolfinx.mesh.MeshTags
    boundaries: dict[str, int]


@dataclass(slots=True)
class Material:
    """Grains and gravity, SI."""

    grain_diameter: float
    grain_density: float
    rheology: Rheology
    gravity: tuple[float, float] = (0.0, -9.81)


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
class Opening:
    """Boundary the grains cross: normal traction -(normal_stress + lambda) n.

    normal_stress is compressive (> 0 pushes on the grains, e.g. a surcharge on a top);
    flow_rate_multiplier adds the global unknown lambda (fixed by a FlowRate);
    zero_velocity_components are held at 0 by Dirichlet conditions (0 = u_x).
    """

    normal_stress: float = 0.0
    flow_rate_multiplier: bool = False
    zero_velocity_components: tuple[int, ...] = ()


@dataclass(slots=True)
class FlowRate:
    """Mass flux out through ``boundary`` = mass_flow_rate [kg/(m s)] of the solved domain."""

    boundary: str
    mass_flow_rate: float


BoundaryCondition = CoulombWall | NoSlipWall | Symmetry | Opening


@dataclass(slots=True)
class FormOptions:
    """Discretisation and regularisation choices (defaults used by the chute runs).

    element: velocity/pressure pair, a key of ``ELEMENTS``: "taylor_hood" (P2/P1,
        inf-sup stable) or "p1p1" (equal-order P1/P1, stabilised by the Brezzi-Pitkaranta
        term of ``_equal_order_stabilization`` with coefficient equal_order_stabilization).

    quadrature_degree: on dx and ds for every form (the coefficients are not polynomial;
        residual and Jacobian must use the same rule for quadratic Newton convergence).
    nitsche_penalty: gamma_N in gamma_N eta / h_n (h_n = 2|K|/|F|, the cell height over
        the wall facet, right on anisotropic wall-refined cells).
    nitsche_theta: 0 incomplete (default), 1 symmetric, -1 skew-symmetric adjoint term
        (viscous part); a fem.Constant, switch at run time.
    friction_threshold: sigma_n in the Coulomb law, "stress" (-n.sigma.n) or "nitsche"
        (-n.sigma.n + gamma_N eta/h_n u.n); see the module docstring.
    inertia: include rho (grad u) u (a fem.Constant 0/1).
    eps_hat, eps_u_hat: initial regularisation (the Newton driver changes them).
    pressure_floor_hat: p_floor / (rho_p |g| d).
    pressure_stabilization: gamma_p of the continuous-interior-penalty term on the mass
        equation (see ``_pressure_stabilization``); 0 switches it off (a fem.Constant).
    inertial_number_cap: I_max of the smooth cap I / (1 + (I/I_max)^8)^(1/8) on the
        inertial number that F^-1 turns into phi (a fem.Constant). Where p vanishes (a
        traction-free orifice and its edges) I grows without bound and the Pouliquen phi =
        phi_max - (phi_max - phi_min) I turns negative; the cap (default 1.5, just past
        the I = 1 where the preset reaches phi_min) keeps phi >= phi_max - 1.5 (phi_max -
        phi_min) and changes nothing in dense flow (relative (I/I_max)^8 / 8: 1e-9 at the
        chutes' I = 0.15).
    """

    element: str = "taylor_hood"
    equal_order_stabilization: float = 0.1
    quadrature_degree: int = 6
    nitsche_penalty: float = 20.0
    nitsche_theta: float = 0.0
    friction_threshold: str = "stress"
    inertia: bool = True
    eps_hat: float = 1e-2
    eps_u_hat: float = 1e-2
    pressure_floor_hat: float = 1e-2
    pressure_stabilization: float = 0.0
    inertial_number_cap: float = 1.5


@dataclass(slots=True)
class LoadPath:
    """A continuation in loads, walked after the regularisation has reached its end.

    The ``constants`` (e.g. ``GranularForms.boundary_constants["inlet"]``, a surcharge)
    move linearly from ``start`` to ``end`` as t goes from 0 to 1: the regularisation is
    walked at t = 0, where the problem is easy (e.g. a developing chute loaded at its
    saturated pressure is fully developed), down to ``eps_hat`` (or to its final value if
    that is larger); t is walked there, then the regularisation to its end at t = 1.
    Steps in t: ``first_step``, doubled after easy ones up to ``max_step``, halved after
    failures down to ``min_step`` (see ``solver.newton.ContinuationSolver``).
    """

    constants: list[fem.Constant]
    start: list[float]
    end: list[float]
    label: str = "load"
    eps_hat: float | None = 1e-4
    first_step: float = 0.25
    max_step: float = 0.5
    min_step: float = 1.0 / 256
    max_stages: int = 60

    def set(self, t: float) -> None:
        for constant, a, b in zip(self.constants, self.start, self.end, strict=True):
            constant.value = a + t * (b - a)

    def values(self, t: float) -> list[float]:
        return [a + t * (b - a) for a, b in zip(self.start, self.end, strict=True)]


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
    boundary_constants: dict[str, fem.Constant] = field(default_factory=dict)
    """tan(delta) of each Coulomb wall, normal stress of each opening (by boundary name)."""
    load_path: LoadPath | None = None
    """Optional continuation in loads after the regularisation walk (set by the guess)."""
    preconditioner: list[list[ufl.Form | None]] | None = None
    """Block matrix the iterative linear solver builds its preconditioner from
    (``_preconditioner``); the Jacobian itself is the derivative of ``residual``."""

    @property
    def unknowns(self) -> list[fem.Function]:
        """[u, p] or [u, p, lambda]: the order of the residual blocks."""
        return [f for f in (self.velocity, self.pressure, self.multiplier) if f is not None]

    @property
    def dofs(self) -> int:
        """Global number of unknowns."""
        return sum(f.function_space.dofmap.index_map.size_global
                   * f.function_space.dofmap.index_map_bs for f in self.unknowns)

    def unknown_scales(self) -> list[float]:
        """Magnitudes that make the unknowns dimensionless: sqrt(|g| d) for u, rho_p |g| d
        for p and lambda (Newton's step test uses them)."""
        g = float(np.linalg.norm(self.constants["gravity"].value))
        d = float(self.constants["grain_diameter"].value)
        stress = float(self.constants["grain_density"].value) * g * d
        return [math.sqrt(g * d), stress, stress][:len(self.unknowns)]

    def set_regularization(self, eps_hat: float, eps_u_hat: float) -> None:
        self.constants["eps_hat"].value = eps_hat
        self.constants["eps_u_hat"].value = eps_u_hat

    @property
    def regularization(self) -> tuple[float, float]:
        return float(self.constants["eps_hat"].value), float(self.constants["eps_u_hat"].value)

    def assemble_mass_flux(self, boundary: str) -> float:
        """Mass flux out through ``boundary`` [kg/(m s)], summed over ranks."""
        local = fem.assemble_scalar(fem.form(self.mass_flux[boundary]))
        return self.mesh.comm.allreduce(local)

    def state(self) -> list[np.ndarray]:
        """Copy of the unknowns' arrays (ghosts included)."""
        return [f.x.array.copy() for f in self.unknowns]

    def restore(self, state: list[np.ndarray]) -> None:
        for f, values in zip(self.unknowns, state, strict=True):
            f.x.array[:] = values


ELEMENTS: dict[str, tuple[int, int]] = {"taylor_hood": (2, 1), "p1p1": (1, 1)}
"""(velocity degree, pressure degree) of each velocity/pressure pair."""


def _constant(mesh: dolfinx.mesh.Mesh, value) -> fem.Constant:
    return fem.Constant(mesh, np.asarray(value, dtype=dolfinx.default_scalar_type))


def _pressure_stabilization(gamma_p, rh: Rheology, constants, inertial_number, rho_p, p_plus, u,
                            eps_u, p, q, mesh, metadata) -> ufl.Form:
    """Continuous interior penalty on the pressure gradient's jumps, for the mass equation.

    Through the EoS the density depends on p (rho = rho_p F^-1(I), I ~ p^(-1/2)), so the
    mass equation div(rho u) = 0 transports p along the streamlines with the velocity
    beta = (d rho/d p) u = rho_p |dphi/dI| I / (2 p) u. Galerkin P1 has no control of that
    transport across the streamlines: a developing flow grows streamwise pressure stripes
    from its inlet, one cell wide. The term (Burman & Hansbo's CIP, with |beta| for the
    crosswind modes)

        gamma_p sum_F int_F h_F^2 {|beta|} [[grad p]] . [[grad q]] dS

    damps them and vanishes where p is linear across the facets (exactly in a fully
    developed chute, p uniform); it is weakly consistent, O(h^2 |grad grad p|) per facet.
    """
    I_var = ufl.variable(inertial_number)
    dphi_dI = ufl.diff(rh.F_inverse(I_var, backend="ufl", constants=constants), I_var)
    speed = ufl.sqrt(ufl.dot(u, u) + eps_u * eps_u)
    beta = rho_p * abs(dphi_dI) * inertial_number / (2 * p_plus) * speed
    h_f = ufl.FacetArea(mesh)
    dS = ufl.Measure("dS", domain=mesh, metadata=metadata)
    return gamma_p * h_f("+") * h_f("+") * ufl.avg(beta) \
        * ufl.inner(ufl.jump(ufl.grad(p)), ufl.jump(ufl.grad(q))) * dS


def _equal_order_stabilization(alpha, rho, eta, p, q, mesh, dx) -> ufl.Form:
    """Brezzi-Pitkaranta term for equal-order P1/P1, added to the mass equation:

        alpha sum_K int_K rho h_K^2 / eta grad p . grad q dx

    Equal order violates the inf-sup condition (checkerboard pressure modes in the
    nearly incompressible plug, where d rho/d p -> 0); the term gives the pressure an
    H1 control scaled, like the velocity-pressure coupling, by h^2 / eta (Brezzi &
    Pitkaranta 1984). It is consistent to O(h) only, and exact where grad p = 0 (the
    fully developed chute: p uniform, so the verification against 1D is unaffected).
    """
    h = ufl.CellDiameter(mesh)
    return alpha * rho * h * h / eta * ufl.inner(ufl.grad(p), ufl.grad(q)) * dx


def _preconditioner(residual: list[ufl.Form], unknowns: list[fem.Function],
                    trials: tuple, weighted_mass: ufl.Form,
                    multiplier_mass: ufl.Form | None, friction_secant: ufl.Form | None
                    ) -> list[list[ufl.Form | None]]:
    """Preconditioning matrix for a Schur-complement factorisation [[A, B], [C, D]] of the
    Jacobian, split velocity | (pressure, multiplier): the Jacobian blocks, plus

    * on the pressure-pressure block, the pressure mass matrix weighted by 1/(2 eta) (in
      the mass equation's scale, times rho): the Schur complement D - C A^-1 B of viscous
      flow, -div(2 eta D(u)) + grad p, is spectrally equivalent to it (the
      Elman-Silvester-Wathen approximation; for a viscosity varying over decades, with the
      viscosity inside the integral: Grinevich & Olshanskii 2009). The Jacobian's own
      pressure block D (the compressibility: d rho/d p transports p along the
      streamlines) is kept: where the plug's eta is huge the weighted mass is tiny and D
      dominates. Measured on the fully developed chute at eps_hat = 1e-6 (2.7e3 dofs,
      exact D - C A^-1 B): generalised eigenvalues in [0.5, 1.8] with it, [0.8, 3.6]
      without D, but without D the Krylov solve fails on the default mesh;
    * on the multiplier (a uniform end stress, which acts on the velocity like a uniform
      pressure shift), the same weighted mass of the uniform pressure, 1^T M 1;
    * on the velocity block, the secant (Picard) Coulomb friction tan(delta) sigma_n /
      |u_t|_eps (u_t . v_t) beside the Jacobian's tangent. A slipping wall's tangent,
      tan(delta) sigma_n eps_u^2 / |u_t|^3, is nearly zero, so the Jacobian's velocity
      block is nearly singular along the chute (a rigid translation costs nothing; only
      the flow-rate constraint fixes it): its inverse in the factorisation then
      amplifies round-off (one block solve with exact blocks missed the flow-rate row by
      1e3 relative). The secant term fixes the translation in the preconditioner only.
    """
    blocks = [list(row) for row in derivative_block(residual, unknowns, list(trials))]
    if friction_secant is not None:
        blocks[0][0] = blocks[0][0] + friction_secant
    blocks[1][1] = blocks[1][1] + weighted_mass
    if multiplier_mass is not None:
        blocks[2][2] = multiplier_mass
    return blocks


def build_problem(domain: DomainMesh, material: Material,
                  boundary_conditions: dict[str, BoundaryCondition],
                  flow_rate: FlowRate | None = None,
                  options: FormOptions | None = None) -> GranularForms:
    """Assemble the UFL residual of the model on ``domain`` (see the module docstring)."""
    options = options or FormOptions()
    mesh = domain.mesh
    unknown = set(boundary_conditions) - set(domain.boundaries)
    if unknown:
        raise ValueError(f"boundaries {sorted(unknown)} are not in the mesh "
                         f"(it has {sorted(domain.boundaries)})")
    if flow_rate is not None:
        outlet = boundary_conditions.get(flow_rate.boundary)
        if not isinstance(outlet, Opening):
            raise ValueError(f"flow rate boundary {flow_rate.boundary!r} must be an Opening")
    with_multiplier = any(isinstance(bc, Opening) and bc.flow_rate_multiplier
                          for bc in boundary_conditions.values())
    if with_multiplier != (flow_rate is not None):
        raise ValueError("an Opening with flow_rate_multiplier needs a FlowRate, and back")

    if options.friction_threshold not in ("stress", "nitsche"):
        raise ValueError(f"friction_threshold {options.friction_threshold!r}: stress or nitsche")
    if options.element not in ELEMENTS:
        raise ValueError(f"element {options.element!r} is not one of {sorted(ELEMENTS)}")

    # Spaces: Taylor-Hood P2/P1 or P1/P1, plus a real number for the flow-rate multiplier
    cell, gdim, fdim = mesh.basix_cell(), mesh.geometry.dim, mesh.topology.dim - 1
    dtype = mesh.geometry.x.dtype
    velocity_degree, pressure_degree = ELEMENTS[options.element]
    V = fem.functionspace(mesh, basix.ufl.element("Lagrange", cell, velocity_degree,
                                                  shape=(gdim,), dtype=dtype))
    Q = fem.functionspace(mesh, basix.ufl.element("Lagrange", cell, pressure_degree,
                                                  dtype=dtype))
    spaces = [V, Q]
    if with_multiplier:
        spaces.append(fem.functionspace(mesh, basix.ufl.real_element(cell, value_shape=(),
                                                                     dtype=dtype)))
    W = ufl.MixedFunctionSpace(*spaces)
    tests = ufl.TestFunctions(W)
    trials = ufl.TrialFunctions(W)
    u, p = fem.Function(V, name="velocity"), fem.Function(Q, name="pressure")
    v, q = tests[0], tests[1]
    lam = fem.Function(spaces[2], name="end_stress") if with_multiplier else None
    mu = tests[2] if with_multiplier else None

    # Constants (changed at run time without recompiling)
    rh = material.rheology
    c = {name: _constant(mesh, getattr(rh, name)) for name in PARAMETER_NAMES}
    c.update(grain_diameter=_constant(mesh, material.grain_diameter),
             grain_density=_constant(mesh, material.grain_density),
             gravity=_constant(mesh, material.gravity),
             eps_hat=_constant(mesh, options.eps_hat),
             eps_u_hat=_constant(mesh, options.eps_u_hat),
             pressure_floor_hat=_constant(mesh, options.pressure_floor_hat),
             nitsche_penalty=_constant(mesh, options.nitsche_penalty),
             nitsche_theta=_constant(mesh, options.nitsche_theta),
             inertia=_constant(mesh, 1.0 if options.inertia else 0.0),
             pressure_stabilization=_constant(mesh, options.pressure_stabilization),
             inertial_number_cap=_constant(mesh, options.inertial_number_cap),
             equal_order_stabilization=_constant(mesh, options.equal_order_stabilization))
    rheology_constants = {name: c[name] for name in PARAMETER_NAMES}
    d, rho_p, g = c["grain_diameter"], c["grain_density"], c["gravity"]
    g_abs = ufl.sqrt(ufl.dot(g, g))
    eps = c["eps_hat"] * ufl.sqrt(g_abs / d)              # shear-rate scale sqrt(g/d)
    eps_u = c["eps_u_hat"] * ufl.sqrt(g_abs * d)           # velocity scale sqrt(g d)
    p_floor = c["pressure_floor_hat"] * rho_p * g_abs * d  # stress scale rho_p g d

    def smooth_floor(x):
        """(x + sqrt(x^2 + p_floor^2))/2: x for x >> p_floor, > 0 always.

        Written without cancellation for x < 0 (p_floor^2 / (2 (sqrt(..) - x))), so a
        Newton iterate with a very negative pressure cannot produce 0 and then Inf.
        """
        root = ufl.sqrt(x * x + p_floor * p_floor)
        return ufl.conditional(ufl.ge(x, 0), 0.5 * (x + root),
                               0.5 * p_floor * p_floor / (root - x))

    # Constitutive relations
    D = ufl.sym(ufl.grad(u))
    shear_rate = ufl.sqrt(2 * ufl.inner(D, D))
    shear_rate_eps = ufl.sqrt(2 * ufl.inner(D, D) + eps * eps)
    p_plus = smooth_floor(p)
    inertial_number = d * shear_rate_eps * ufl.sqrt(rho_p / p_plus)           # EoS
    # smooth cap I_max of the inertial number fed to F^-1 (dense-flow range; see FormOptions)
    capped = inertial_number / (1 + (inertial_number / c["inertial_number_cap"]) ** 8) ** 0.125
    phi = rh.F_inverse(capped, backend="ufl", constants=rheology_constants)
    friction = rh.G(phi, backend="ufl", constants=rheology_constants)       # hyps
    eta = p_plus * friction / shear_rate_eps                                 # eta2
    rho = rho_p * phi
    identity = ufl.Identity(gdim)

    def sigma(w, r):
        return -r * identity + 2 * eta * ufl.sym(ufl.grad(w))

    metadata = {"quadrature_degree": options.quadrature_degree}
    dx = ufl.Measure("dx", domain=mesh, metadata=metadata)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=domain.facet_tags, metadata=metadata)
    n = ufl.FacetNormal(mesh)
    h_n = 2 * ufl.CellVolume(mesh) / ufl.FacetArea(mesh)

    # Bulk: momentum (mod2)-(mod3) and mass (mod1)
    momentum = (c["inertia"] * rho * ufl.dot(ufl.dot(ufl.grad(u), u), v)
                + ufl.inner(sigma(u, p), ufl.grad(v)) - rho * ufl.dot(g, v)) * dx
    mass = -rho * ufl.dot(u, ufl.grad(q)) * dx
    mass += _pressure_stabilization(c["pressure_stabilization"], rh, rheology_constants,
                                    inertial_number, rho_p, p_plus, u, eps_u, p, q, mesh, metadata)
    if velocity_degree == pressure_degree:
        mass += _equal_order_stabilization(c["equal_order_stabilization"], rho, eta, p, q, mesh, dx)
    constraint = None

    friction_secant = None     # Picard Coulomb friction, for the preconditioner only
    bcs: list[fem.DirichletBC] = []
    boundary_constants: dict[str, fem.Constant] = {}
    mass_flux: dict[str, ufl.Form] = {}
    for name, bc in boundary_conditions.items():
        tag = domain.boundaries[name]
        facets = domain.facet_tags.find(tag)
        if isinstance(bc, CoulombWall):
            tan_delta = _constant(mesh, bc.tan_delta)
            boundary_constants[name] = tan_delta
            sigma_nn = ufl.dot(n, ufl.dot(sigma(u, p), n))
            u_n, v_n = ufl.dot(u, n), ufl.dot(v, n)
            u_t, v_t = u - u_n * n, v - v_n * n
            penalty = c["nitsche_penalty"] * eta / h_n * u_n
            threshold = -sigma_nn + (penalty if options.friction_threshold == "nitsche" else 0)
            compressive = smooth_floor(threshold)                            # sigma_n >= 0
            momentum += (
                -sigma_nn * v_n                                              # consistency
                - c["nitsche_theta"] * 2 * eta * ufl.dot(n, ufl.dot(ufl.sym(ufl.grad(v)), n)) * u_n
                + penalty * v_n                                              # penalty
                + tan_delta * compressive * ufl.dot(u_t, v_t)
                / ufl.sqrt(ufl.dot(u_t, u_t) + eps_u * eps_u)                # culomb
            ) * ds(tag)
            du_t = trials[0] - ufl.dot(trials[0], n) * n
            secant = tan_delta * compressive * ufl.dot(du_t, v_t) \
                / ufl.sqrt(ufl.dot(u_t, u_t) + eps_u * eps_u) * ds(tag)
            friction_secant = secant if friction_secant is None else friction_secant + secant
        elif isinstance(bc, NoSlipWall):
            dofs = fem.locate_dofs_topological(V, fdim, facets)
            bcs.append(fem.dirichletbc(np.zeros(gdim, dtype=dolfinx.default_scalar_type), dofs, V))
        elif isinstance(bc, Symmetry):
            dofs = fem.locate_dofs_topological(V.sub(bc.component), fdim, facets)
            bcs.append(fem.dirichletbc(dolfinx.default_scalar_type(0), dofs, V.sub(bc.component)))
        elif isinstance(bc, Opening):
            normal_stress = _constant(mesh, bc.normal_stress)
            boundary_constants[name] = normal_stress
            load = normal_stress + lam if bc.flow_rate_multiplier else normal_stress
            momentum += load * ufl.dot(v, n) * ds(tag)
            mass += rho * ufl.dot(u, n) * q * ds(tag)
            mass_flux[name] = rho * ufl.dot(u, n) * ds(tag)
            for component in bc.zero_velocity_components:
                dofs = fem.locate_dofs_topological(V.sub(component), fdim, facets)
                bcs.append(fem.dirichletbc(dolfinx.default_scalar_type(0), dofs,
                                           V.sub(component)))
        else:
            raise TypeError(f"unknown boundary condition {bc!r} on {name!r}")

    if flow_rate is not None:
        tag = domain.boundaries[flow_rate.boundary]
        length = mesh.comm.allreduce(fem.assemble_scalar(fem.form(_constant(mesh, 1.0) * ds(tag))))
        c["mass_flow_rate"] = _constant(mesh, flow_rate.mass_flow_rate)
        c["flow_rate_length"] = _constant(mesh, length)
        constraint = (rho * ufl.dot(u, n) - c["mass_flow_rate"] / c["flow_rate_length"]) \
            * mu * ds(tag)

    momentum_scale = 1 / (rho_p * g_abs * d * d)
    mass_scale = 1 / (rho_p * ufl.sqrt(g_abs * d) * d)
    total = momentum_scale * momentum + mass_scale * mass
    if constraint is not None:
        total += mass_scale * constraint
    residual = ufl.extract_blocks(total)
    viscous_mass = mass_scale * rho / (2 * eta)
    preconditioner = _preconditioner(
        residual, [f for f in (u, p, lam) if f is not None], trials,
        weighted_mass=viscous_mass * trials[1] * q * dx,
        multiplier_mass=viscous_mass * trials[2] * mu * dx if with_multiplier else None,
        friction_secant=None if friction_secant is None else momentum_scale * friction_secant)

    derived = {"solid_fraction": phi, "inertial_number": inertial_number,
               "shear_rate": shear_rate, "regularized_shear_rate": shear_rate_eps,
               "viscosity": eta, "friction": friction, "density": rho,
               # Barker-Gray criterion of the local mu(I) law at the run's I (ill-posed
               # where C >= 0), and its 0/1 indicator on the sheared region
               "barker_gray": barker_gray_ufl(rh, inertial_number, rheology_constants),
               "ill_posed": ill_posed_ufl(rh, inertial_number, rheology_constants)}
    return GranularForms(mesh=mesh, velocity=u, pressure=p, multiplier=lam, residual=residual,
                         bcs=bcs, constants=c, derived=derived, mass_flux=mass_flux,
                         boundary_conditions=dict(boundary_conditions),
                         boundary_constants=boundary_constants, preconditioner=preconditioner)
