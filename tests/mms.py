"""Manufactured solutions of the full granflow system (helpers of tests/test_mms.py).

The domain is a square of side L, rotated by ``angle_deg`` about its corner x0, meshed
by gmsh (unstructured triangles). Local coordinates (s, t) = R^T (x - x0), a = s/L,
b = t/L in [0, 1]; edges: "wall" (b = 0), "top" (b = 1), "inlet" (a = 0), "outlet"
(a = 1). The exact velocity, in the local frame,

    u_s = U (0.5 + b + A1 sin(pi a) cos(pi b)),   u_t = -U A2 sin(pi b) cos(pi a),

is tangential to the wall and the top (u_t = 0 at b = 0, 1), slips along the wall
(u_s >= 0.4 U there), has a nonzero divergence, and shears everywhere:
du_s/dt + du_t/ds = (U/L) (1 + (A2 - A1) pi sin(pi a) sin(pi b)) >= U/L, so
|gamma_dot| >= U/L. The exact pressure is

    p = P0 (1 + 0.25 a - 0.15 b + 0.1 sin(pi a) sin(pi b)) > 0.

phi follows from the equation of state, so it is manufactured too. The source terms
are written from the *strong* equations of DESIGN.md §1-2 with the constitutive law
coded here again (not taken from solver/forms.py), so that a wrong sign, factor or
boundary term in the weak form shows up as a loss of convergence:

    momentum:  rho (grad u) u - div(sigma) - rho g = f      (rho (grad u) u: the forms'
               convective term; it equals div(rho u (x) u) - s u)
    mass:      div(rho u) = s
    sigma = -p I + 2 eta D(u),  eta = p_+ G(phi) / |gamma_dot|_eps,
    phi = phi_max - (phi_max - phi_min) I,  I = d |gamma_dot|_eps sqrt(rho_p / p_+),
    G = mu_s + (mu_2 - mu_s) I / (I0 + I)                    (Pouliquen, F = phit)

with the forms' regularisations |gamma_dot|_eps = sqrt(2 D:D + eps^2) and
p_+ = (p + sqrt(p^2 + p_floor^2))/2 (the exact solution is then exact for the
regularised model at any eps; eps is kept small anyway).

Boundary conditions, by edge kind:

* "dirichlet": u = u_exact (a DirichletBC on the forms' velocity space). The edge is
  declared an ``Opening`` to the forms, so that the mass equation carries its flux
  int rho(u_h, p_h) u.n q (right for an outflow or a tangential velocity); the
  Opening's normal load acts on constrained velocity dofs only and is harmless.
* "inflow": u = u_exact, and the edge is *not* given to the forms: its mass flux is data,
  int rho_e u_e.n q (u_e.n < 0), added to the mass block. The density of the grains
  that enter must be prescribed: with the forms' Opening flux int rho(u_h, p_h) u.n q on
  an inflow the discrete solutions do not converge (see tests/test_mms.py).
* "traction": an ``Opening`` with normal stress 0, plus the boundary source
  int (sigma_exact n) . v ds, so that the exact traction is imposed.
* "coulomb": a ``CoulombWall`` (Nitsche), plus the boundary source
  int b . v ds with b = (sigma_e n)_t + tan(delta) sigma_n+ u_t / |u_t|_eps_u, the
  tangential traction that the exact solution leaves over; u_exact . n = 0 there.

Each source is multiplied by the forms' block scale (1/(rho_p g d^2) for momentum,
1/(rho_p sqrt(g d) d) for mass), built from the same fem.Constants.
"""

from __future__ import annotations

import dolfinx_solver  # noqa: F401  (MPI before dolfinx)

import dataclasses
import math
import time
from dataclasses import dataclass, field

import dolfinx
import gmsh
import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from meshes import BOUNDARY_IDS, DomainMesh
from meshes.session import build_on_root
from solver import forms as gf
from solver.case import SolverOptions
from solver.conditions import CoulombWall, Grains, Opening
from solver.rheology import pouliquen
from solver.snes import NewtonOptions, SnesProblem

EDGES = ("wall", "outlet", "top", "inlet")   # b = 0, a = 1, b = 1, a = 0 (counter-clockwise)


# -- mesh ---------------------------------------------------------------------------
def rotated_square(comm: MPI.Comm, side: float, angle_deg: float, cell_size: float,
                   origin: tuple[float, float] = (0.0, 0.0)) -> DomainMesh:
    """Square of side ``side`` rotated by ``angle_deg`` about its corner ``origin``,
    unstructured gmsh triangles of size ``cell_size``; edges named as in ``EDGES``."""
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    local = [(0.0, 0.0), (side, 0.0), (side, side), (0.0, side)]
    corners = [(origin[0] + c * a - s * b, origin[1] + s * a + c * b) for a, b in local]

    def build() -> dict[str, int]:
        geo = gmsh.model.geo
        points = [geo.addPoint(x, y, 0.0) for x, y in corners]
        lines = [geo.addLine(points[i], points[(i + 1) % 4]) for i in range(4)]
        geo.addPlaneSurface([geo.addCurveLoop(lines)])
        geo.synchronize()
        for name, line in zip(EDGES, lines, strict=True):
            gmsh.model.addPhysicalGroup(1, [line], BOUNDARY_IDS[name], name=name)
        gmsh.model.addPhysicalGroup(2, [1], 1, name="domain")
        size = gmsh.model.mesh.field.add("MathEval")
        gmsh.model.mesh.field.setString(size, "F", repr(float(cell_size)))
        gmsh.model.mesh.field.setAsBackgroundMesh(size)
        gmsh.model.mesh.generate(2)
        return {name: BOUNDARY_IDS[name] for name in EDGES}

    return build_on_root(comm, build)


# -- exact solution -----------------------------------------------------------------
@dataclass(frozen=True)
class Manufactured:
    """Sizes of the manufactured solution (SI). Defaults: d = 1 mm, L = 20 d,
    P0 = 20 rho_p g d, U such that I is about 0.2 at P0 and |gamma_dot| = U/L."""

    grain_diameter: float = 1e-3
    grain_density: float = 2500.0
    gravity: float = 9.81
    side_in_d: float = 20.0
    pressure_in_rho_g_d: float = 20.0
    inertial_number: float = 0.2
    A1: float = 0.1
    A2: float = 0.15

    @property
    def side(self) -> float:
        return self.side_in_d * self.grain_diameter

    @property
    def P0(self) -> float:
        return self.pressure_in_rho_g_d * self.grain_density * self.gravity * self.grain_diameter

    @property
    def U(self) -> float:
        shear = self.inertial_number * math.sqrt(self.P0 / self.grain_density) / self.grain_diameter
        return shear * self.side

    def fields(self, x, angle_deg: float, origin=(0.0, 0.0)):
        """(u, p) as UFL of the spatial coordinate x (global frame)."""
        c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
        L, U, P0, pi = self.side, self.U, self.P0, math.pi
        xs, ys = x[0] - origin[0], x[1] - origin[1]
        a = (c * xs + s * ys) / L
        b = (-s * xs + c * ys) / L
        u_s = U * (0.5 + b + self.A1 * ufl.sin(pi * a) * ufl.cos(pi * b))
        u_t = -U * self.A2 * ufl.sin(pi * b) * ufl.cos(pi * a)
        u = ufl.as_vector((c * u_s - s * u_t, s * u_s + c * u_t))
        p = P0 * (1 + 0.25 * a - 0.15 * b + 0.1 * ufl.sin(pi * a) * ufl.sin(pi * b))
        return u, p

    def material(self, rheology) -> Grains:
        return Grains(grain_diameter=self.grain_diameter, grain_density=self.grain_density,
                           rheology=rheology, gravity=(0.0, -self.gravity))


def jop():
    return pouliquen(mu_s=math.tan(math.radians(20.9)), mu_2=math.tan(math.radians(32.76)),
                     I0=0.279, phi_max=0.6, phi_min=0.5)


def constitutive(c: dict[str, fem.Constant], u, p):
    """DESIGN.md §1 with the forms' regularisations, coded independently of forms.py:
    (sigma, rho, eta, I, phi) of the UFL fields (u, p); p must be > 0."""
    d, rho_p, g = c["grain_diameter"], c["grain_density"], c["gravity"]
    g_abs = ufl.sqrt(ufl.dot(g, g))
    eps = c["eps_hat"] * ufl.sqrt(g_abs / d)
    p_floor = c["pressure_floor_hat"] * rho_p * g_abs * d
    D = ufl.sym(ufl.grad(u))
    shear_eps = ufl.sqrt(2 * ufl.inner(D, D) + eps**2)
    p_plus = 0.5 * (p + ufl.sqrt(p**2 + p_floor**2))
    inertial = d * shear_eps * ufl.sqrt(rho_p / p_plus)
    phi = c["phi_max"] - (c["phi_max"] - c["phi_min"]) * inertial
    friction = c["mu_s"] + (c["mu_2"] - c["mu_s"]) * inertial / (c["I0"] + inertial)
    eta = p_plus * friction / shear_eps
    sigma = -p * ufl.Identity(2) + 2 * eta * D
    return sigma, rho_p * phi, eta, inertial, phi


# -- problem ------------------------------------------------------------------------
@dataclass
class MMSProblem:
    forms: gf.GranularForms
    domain: DomainMesh
    u_exact: ufl.core.expr.Expr
    p_exact: ufl.core.expr.Expr
    derived_exact: dict[str, ufl.core.expr.Expr]
    coulomb_edges: list[str] = field(default_factory=list)


def build(domain: DomainMesh, sol: Manufactured, angle_deg: float,
          kinds: dict[str, str], options: gf.FormOptions, friction_angle_deg: float = 25.0
          ) -> MMSProblem:
    """The forms of solver.forms with the manufactured sources (see the module docstring).

    kinds: edge name -> "dirichlet" | "inflow" | "traction" | "coulomb".
    """
    bcs = {}
    for name, kind in kinds.items():
        if kind == "coulomb":
            bcs[name] = CoulombWall(friction_angle_deg)
        elif kind in ("dirichlet", "traction"):
            bcs[name] = Opening(normal_stress=0.0)
        elif kind != "inflow":
            raise ValueError(f"unknown edge kind {kind!r}")
    forms = gf.build_problem(domain, sol.material(jop()), bcs, options=options,
                             axisymmetric=False)
    mesh = domain.mesh
    c = forms.constants
    x = ufl.SpatialCoordinate(mesh)
    u_e, p_e = sol.fields(x, angle_deg)
    sigma_e, rho_e, eta_e, inertial_e, phi_e = constitutive(c, u_e, p_e)

    d, rho_p, g = c["grain_diameter"], c["grain_density"], c["gravity"]
    g_abs = ufl.sqrt(ufl.dot(g, g))
    momentum_scale = 1 / (rho_p * g_abs * d * d)
    mass_scale = 1 / (rho_p * ufl.sqrt(g_abs * d) * d)
    f = c["inertia"] * rho_e * ufl.dot(ufl.grad(u_e), u_e) - ufl.div(sigma_e) - rho_e * g
    s = ufl.div(rho_e * u_e)

    v = forms.residual[0].arguments()[0]
    q = forms.residual[1].arguments()[0]
    metadata = {"quadrature_degree": options.quadrature_degree}
    dx = ufl.Measure("dx", domain=mesh, metadata=metadata)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=domain.facet_tags, metadata=metadata)
    n = ufl.FacetNormal(mesh)
    eps_u = c["eps_u_hat"] * ufl.sqrt(g_abs * d)
    p_floor = c["pressure_floor_hat"] * rho_p * g_abs * d

    momentum_source = ufl.inner(f, v) * dx
    for name, kind in kinds.items():
        tag = domain.boundaries[name]
        traction = ufl.dot(sigma_e, n)
        if kind == "traction":
            momentum_source += ufl.dot(traction, v) * ds(tag)
        elif kind == "coulomb":
            tan_delta = forms.boundary_constants[name]
            sigma_nn = ufl.dot(n, traction)
            compressive = 0.5 * (-sigma_nn + ufl.sqrt(sigma_nn**2 + p_floor**2))
            u_t = u_e - ufl.dot(u_e, n) * n
            b = (traction - sigma_nn * n
                 + tan_delta * compressive * u_t / ufl.sqrt(ufl.dot(u_t, u_t) + eps_u**2))
            momentum_source += ufl.dot(b, v) * ds(tag)
    residual = list(forms.residual)
    residual[0] = residual[0] - momentum_scale * momentum_source
    residual[1] = residual[1] - mass_scale * s * q * dx
    inflow = [domain.boundaries[name] for name, kind in kinds.items() if kind == "inflow"]
    if inflow:   # the inflow's mass flux is data: int rho_e u_e.n q (u_e.n < 0)
        residual[1] = residual[1] + mass_scale * rho_e * ufl.dot(u_e, n) * q * ds(tuple(inflow))
    forms.residual = residual

    # Dirichlet edges: u = interpolant of u_exact
    V = forms.velocity.function_space
    fdim = mesh.topology.dim - 1
    u_bc = fem.Function(V)
    u_bc.interpolate(fem.Expression(u_e, V.element.interpolation_points))
    facets = np.concatenate([domain.facet_tags.find(domain.boundaries[name])
                             for name, kind in kinds.items() if kind in ("dirichlet", "inflow")]
                            ).astype(np.int32)
    forms.bcs = [fem.dirichletbc(u_bc, fem.locate_dofs_topological(V, fdim, facets))]
    derived = {"inertial_number": inertial_e, "solid_fraction": phi_e, "viscosity": eta_e,
               "density": rho_e, "mass_source": s}
    return MMSProblem(forms, domain, u_e, p_e, derived,
                      [name for name, kind in kinds.items() if kind == "coulomb"])


def interpolate_exact(problem: MMSProblem, u_factor: float = 1.0, p_factor: float = 1.0) -> None:
    """Set the unknowns to (scaled) interpolants of the exact solution."""
    for f, expr, factor in ((problem.forms.velocity, problem.u_exact, u_factor),
                            (problem.forms.pressure, problem.p_exact, p_factor)):
        f.interpolate(fem.Expression(factor * expr, f.function_space.element.interpolation_points))


def _integral(mesh, expr, measure) -> float:
    return mesh.comm.allreduce(fem.assemble_scalar(fem.form(expr * measure)), op=MPI.SUM)


@dataclass
class Record:
    """One mesh of a convergence study."""

    h: float            # sqrt(area / cells)
    cells: int
    dofs: int
    iterations: int     # Newton iterations from the perturbed exact solution
    seconds: float      # Newton solve
    errors: dict[str, float]


def solve_and_measure(problem: MMSProblem, newton: NewtonOptions | None = None,
                      quadrature_degree: int = 8, perturbation: float = 0.05) -> Record:
    """Newton from a perturbed exact solution ((1 - perturbation) u_e, (1 + perturbation) p_e),
    then the relative errors u_L2, u_H1 (seminorm), p_L2 and, for each Coulomb edge E,
    un_E = ||u_h . n||_L2(E) / (U sqrt(L)) with U = ||u_e||_L2 / L."""
    forms, mesh = problem.forms, problem.domain.mesh
    interpolate_exact(problem, u_factor=1 - perturbation, p_factor=1 + perturbation)
    start = time.perf_counter()
    newton = newton or dataclasses.replace(NewtonOptions.from_solver(SolverOptions()),
                                           max_iterations=30)
    with SnesProblem(forms, newton) as snes:
        record = snes.solve()
    seconds = time.perf_counter() - start
    if not record.converged:
        raise RuntimeError(f"MMS Newton solve failed: {record.reason_text} after "
                           f"{record.iterations} iterations, residual {record.residual_norm:.3g}")
    md = {"quadrature_degree": quadrature_degree}
    dx = ufl.Measure("dx", domain=mesh, metadata=md)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=problem.domain.facet_tags, metadata=md)
    u, p, ue, pe = forms.velocity, forms.pressure, problem.u_exact, problem.p_exact
    eu, ep = u - ue, p - pe

    def norm(expr, measure):
        return math.sqrt(_integral(mesh, ufl.inner(expr, expr), measure))

    errors = {"u_L2": norm(eu, dx) / norm(ue, dx),
              "u_H1": norm(ufl.grad(eu), dx) / norm(ufl.grad(ue), dx),
              "p_L2": norm(ep, dx) / norm(pe, dx)}
    n = ufl.FacetNormal(mesh)
    side = math.sqrt(problem.domain.area())
    U = norm(ue, dx) / side
    for name in problem.coulomb_edges:
        tag = problem.domain.boundaries[name]
        errors[f"un_{name}"] = norm(ufl.dot(u, n), ds(tag)) / (U * math.sqrt(side))
    cells = mesh.topology.index_map(mesh.topology.dim).size_global
    h = math.sqrt(problem.domain.area() / cells)
    return Record(h, cells, forms.dofs, record.iterations, seconds, errors)


def exact_ranges(problem: MMSProblem, keys=("inertial_number", "solid_fraction", "viscosity")
                 ) -> dict[str, tuple[float, float]]:
    """(min, max) of derived fields of the exact solution (DG2 interpolant nodes)."""
    mesh = problem.domain.mesh
    Q = fem.functionspace(mesh, ("DG", 2))
    w = fem.Function(Q)
    ranges = {}
    for key in keys:
        w.interpolate(fem.Expression(problem.derived_exact[key], Q.element.interpolation_points))
        ranges[key] = (mesh.comm.allreduce(w.x.array.min(), op=MPI.MIN),
                       mesh.comm.allreduce(w.x.array.max(), op=MPI.MAX))
    return ranges


def exact_residual(problem: MMSProblem) -> tuple[float, float]:
    """(||R(u_e, p_e)||, ||R(I_h u_e, I_h p_e)||): the residual of the forms (with the
    sources) at the exact solution itself, ufl.replace'd into the forms, and at its
    interpolant, in the l2 norm over the dofs that are not Dirichlet-constrained.
    The first is quadrature error only if the weak form is consistent with the strong
    equations of the manufactured sources."""
    forms = problem.forms
    spaces = [f.function_space for f in forms.unknowns]
    constrained = np.concatenate([bc.dof_indices()[0] for bc in forms.bcs]).astype(np.int64)

    def norm(blocks) -> float:
        total = 0.0
        for i, (block, space) in enumerate(zip(blocks, spaces, strict=True)):
            vec = fem.assemble_vector(fem.form(block))
            vec.scatter_reverse(dolfinx.la.InsertMode.add)
            values = vec.array.copy()
            if i == 0:
                values[constrained] = 0.0
            owned = values[:space.dofmap.index_map.size_local * space.dofmap.index_map_bs]
            total += float(owned @ owned)
        return math.sqrt(problem.domain.comm.allreduce(total, op=MPI.SUM))

    exact = norm([ufl.replace(r, {forms.velocity: problem.u_exact,
                                  forms.pressure: problem.p_exact}) for r in forms.residual])
    interpolate_exact(problem)
    return exact, norm(forms.residual)


def rates(records: list[Record], key: str) -> list[float]:
    """Observed orders log(e_i/e_{i+1}) / log(h_i/h_{i+1}) between successive meshes."""
    return [math.log(r0.errors[key] / r1.errors[key]) / math.log(r0.h / r1.h)
            for r0, r1 in zip(records[:-1], records[1:], strict=False)]


def table(title: str, records: list[Record], length_unit: float = 1e-3) -> str:
    """Errors and observed rates, one row per mesh (h in units of length_unit)."""
    keys = list(records[0].errors)
    header = "  ".join(f"{k:>10s} rate" for k in keys)
    lines = [title, f"  {'h/d':>6s} {'cells':>6s} {'dofs':>6s} its  newton  {header}"]
    rate = {k: [math.nan, *rates(records, k)] for k in keys}
    for i, r in enumerate(records):
        cols = "  ".join(f"{r.errors[k]:10.3e} {rate[k][i]:4.2f}" for k in keys)
        lines.append(f"  {r.h / length_unit:6.3f} {r.cells:6d} {r.dofs:6d} {r.iterations:3d} "
                     f"{r.seconds:6.2f}s  {cols}")
    return "\n".join(lines)
