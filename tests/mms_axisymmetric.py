"""Manufactured solutions of the axisymmetric system in (r, z) (helpers of
tests/test_mms_axisymmetric.py and studies/mms_axisymmetric.py).

The domain is the meridian half plane of a truncated cone: the axis r = 0 ("axis"),
the bottom z = 0 for r <= R0 ("outlet"), a wall inclined at ``angle_deg`` from the
vertical, r = R0 + z tan(angle) ("wall"), and the top z = L ("inlet"); unstructured gmsh
triangles. With the apex of the wall's cone at z_a = -R0 / tan(angle) and X = (r, z - z_a)
(tangent to the wall), a = r/L, b = z/L, the exact velocity is

    u = U ( -f X / L + B curl(psi) ),   f = 1 + A1 sin(pi b) cos(pi a^2 / 2),
    psi = a^2 (a_w^2 - a^2) h(b),   a_w = R0/L + b tan(angle),   h = 1 + A2 b,

curl(psi) = (-(1/a) dpsi/db, (1/a) dpsi/da) the Stokes stream function's velocity
(solenoidal in cylindrical coordinates). Both parts are tangential to the wall
(X is; psi = 0 on it) and have u_r = 0 on the axis; u_r = r F_r(r^2, z), u_z and p are
even in r, so the fields are smooth in 3D and the hoop rate u_r / r = F_r is written
without division. The flow goes down and slips along the wall; div u != 0 (the f X
part), and the whole (apex) part dilates everywhere, so |gamma_dot| > 0. The pressure

    p = P0 (1 - 0.2 b + 0.15 a^2 + 0.1 sin(pi b) cos(pi a^2 / 2)) > 0.

The sources follow from the *strong* equations in cylindrical coordinates, written
here component by component and independently of solver/forms.py and
solver/coordinates.py:

    f_r = rho (u_r d_r u_r + u_z d_z u_r) - (d_r s_rr + d_z s_rz + (s_rr - s_tt)/r) - rho g_r
    f_z = rho (u_r d_r u_z + u_z d_z u_z) - (d_r s_rz + d_z s_zz + s_rz / r) - rho g_z
    s   = d_r (rho u_r) + rho u_r / r + d_z (rho u_z)                  (= div(rho u))
    s_ij = -p delta_ij + 2 eta D_ij,  D_rr = d_r u_r, D_zz = d_z u_z, D_tt = u_r / r,
    D_rz = (d_z u_r + d_r u_z) / 2,  |gamma_dot|^2 = 2 (D_rr^2 + D_zz^2 + D_tt^2 + 2 D_rz^2)

with the constitutive law of tests/mms.py (DESIGN.md §1, the forms' regularisations) and
the cap I / (1 + (I / I_max)^8)^(1/8) on the inertial number that phi and G see
(solver.regularization): at this solution's largest I, 0.43, the cap changes phi by
6e-6, which without it here stops the velocity L2 error at 1e-7 (measured: rate 0.75
from h = L/64 to L/128).
Every integral of the weak form is 2 pi int r dr dz; the sources are weighted by r / d,
the forms' convention (solver/coordinates.py), and scaled by the forms' block scales.
The axis gets no source: its boundary term has the weight r = 0. Edge kinds as in
tests/mms.py ("dirichlet", "inflow", "traction", "coulomb"); the axis is an ``Axis``.
"""

from __future__ import annotations

import dolfinx_solver  # noqa: F401  (MPI before dolfinx)

import math
import time
from dataclasses import dataclass

import gmsh
import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from meshes import BOUNDARY_IDS, DomainMesh
from meshes.session import build_on_root
from solver import forms as gf
from solver.conditions import Axis, CoulombWall, Grains, Opening
from solver.snes import SnesProblem

import mms

EDGES = ("outlet", "wall", "inlet", "axis")   # bottom, inclined wall, top, r = 0


def truncated_cone(comm: MPI.Comm, bottom_radius: float, height: float, angle_deg: float,
                   cell_size: float) -> DomainMesh:
    """The (r, z) trapezoid of the module docstring, gmsh triangles of size ``cell_size``."""
    top_radius = bottom_radius + height * math.tan(math.radians(angle_deg))
    corners = [(0.0, 0.0), (bottom_radius, 0.0), (top_radius, height), (0.0, height)]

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


@dataclass(frozen=True)
class ManufacturedRZ:
    """Sizes of the (r, z) manufactured solution (SI). Defaults: d = 1 mm, L = R0 = 20 d,
    P0 = 20 rho_p g d, U such that the apex flow's dilation rate U/L gives I about 0.06
    at P0 (the whole field: I 0.17 ... 0.43)."""

    grain_diameter: float = 1e-3
    grain_density: float = 2500.0
    gravity: float = 9.81
    height_in_d: float = 20.0
    bottom_radius_in_d: float = 20.0
    angle_deg: float = 30.0
    pressure_in_rho_g_d: float = 20.0
    inertial_number: float = 0.06
    A1: float = 0.2
    A2: float = 0.3
    B: float = 0.3

    @property
    def height(self) -> float:
        return self.height_in_d * self.grain_diameter

    @property
    def bottom_radius(self) -> float:
        return self.bottom_radius_in_d * self.grain_diameter

    @property
    def P0(self) -> float:
        return self.pressure_in_rho_g_d * self.grain_density * self.gravity * self.grain_diameter

    @property
    def U(self) -> float:
        rate = self.inertial_number * math.sqrt(self.P0 / self.grain_density) / self.grain_diameter
        return rate * self.height

    def fields(self, x) -> tuple:
        """(u_r, u_z, F_r = u_r / r, p) as UFL of the spatial coordinate x = (r, z)."""
        L, U, pi = self.height, self.U, math.pi
        tan = math.tan(math.radians(self.angle_deg))
        a, b = x[0] / L, x[1] / L
        a_w = self.bottom_radius / L + b * tan
        b_apex = -self.bottom_radius / (L * tan)
        f = 1 + self.A1 * ufl.sin(pi * b) * ufl.cos(pi * a * a / 2)
        h, dh = 1 + self.A2 * b, self.A2
        # psi = a^2 (a_w^2 - a^2) h: u_r = -(1/a) dpsi/db, u_z = (1/a) dpsi/da
        stream_r_over_a = -((a_w * a_w - a * a) * dh + 2 * a_w * tan * h)
        stream_z = 2 * h * (a_w * a_w - 2 * a * a)
        F_r = U / L * (-f + self.B * stream_r_over_a)          # u_r / r
        u_z = U * (-f * (b - b_apex) + self.B * stream_z)
        p = self.P0 * (1 - 0.2 * b + 0.15 * a * a + 0.1 * ufl.sin(pi * b) * ufl.cos(pi * a * a / 2))
        return x[0] * F_r, u_z, F_r, p

    def material(self, rheology) -> Grains:
        return Grains(grain_diameter=self.grain_diameter, grain_density=self.grain_density,
                      rheology=rheology, gravity=(0.0, -self.gravity))


def constitutive_rz(c: dict[str, fem.Constant], u_r, u_z, F_r, p) -> dict:
    """The law (tests/mms.py's, DESIGN.md §1) in cylindrical components: the stresses
    s_rr, s_zz, s_tt, s_rz and rho, eta, I, phi of the exact fields."""
    d, rho_p, g = c["grain_diameter"], c["grain_density"], c["gravity"]
    g_abs = ufl.sqrt(ufl.dot(g, g))
    eps = c["eps_hat"] * ufl.sqrt(g_abs / d)
    p_floor = c["pressure_floor_hat"] * rho_p * g_abs * d
    D_rr, D_zz, D_tt = u_r.dx(0), u_z.dx(1), F_r
    D_rz = 0.5 * (u_r.dx(1) + u_z.dx(0))
    shear_eps = ufl.sqrt(2 * (D_rr**2 + D_zz**2 + D_tt**2 + 2 * D_rz**2) + eps**2)
    p_plus = 0.5 * (p + ufl.sqrt(p**2 + p_floor**2))
    inertial = d * shear_eps * ufl.sqrt(rho_p / p_plus)
    capped = inertial / (1 + (inertial / c["inertial_number_cap"]) ** 8) ** 0.125
    phi = c["phi_max"] - (c["phi_max"] - c["phi_min"]) * capped
    friction = c["mu_s"] + (c["mu_2"] - c["mu_s"]) * capped / (c["I0"] + capped)
    eta = p_plus * friction / shear_eps
    return {"s_rr": -p + 2 * eta * D_rr, "s_zz": -p + 2 * eta * D_zz,
            "s_tt": -p + 2 * eta * D_tt, "s_rz": 2 * eta * D_rz, "density": rho_p * phi,
            "viscosity": eta, "inertial_number": inertial, "solid_fraction": phi}


def strong_sources(c: dict[str, fem.Constant], x, u_r, u_z, F_r, law: dict) -> tuple:
    """(f_r, f_z, s) of the strong cylindrical equations (module docstring)."""
    r, rho, g = x[0], law["density"], c["gravity"]
    s_rr, s_zz, s_tt, s_rz = law["s_rr"], law["s_zz"], law["s_tt"], law["s_rz"]
    inertia = c["inertia"] * rho
    f_r = inertia * (u_r * u_r.dx(0) + u_z * u_r.dx(1)) \
        - (s_rr.dx(0) + s_rz.dx(1) + (s_rr - s_tt) / r) - rho * g[0]
    f_z = inertia * (u_r * u_z.dx(0) + u_z * u_z.dx(1)) \
        - (s_rz.dx(0) + s_zz.dx(1) + s_rz / r) - rho * g[1]
    mass = (rho * u_r).dx(0) + rho * F_r + (rho * u_z).dx(1)
    return f_r, f_z, mass


@dataclass
class ProblemRZ:
    forms: gf.GranularForms
    domain: DomainMesh
    u_exact: ufl.core.expr.Expr        # (u_r, u_z)
    hoop_exact: ufl.core.expr.Expr     # u_r / r
    p_exact: ufl.core.expr.Expr
    derived_exact: dict
    coulomb_edges: list[str]


def _conditions(kinds: dict[str, str], friction_angle_deg: float) -> dict:
    """The forms' boundary conditions of the edge kinds (tests/mms.py), the axis an Axis."""
    bcs = {"axis": Axis()}
    for name, kind in kinds.items():
        if kind == "coulomb":
            bcs[name] = CoulombWall(friction_angle_deg)
        elif kind in ("dirichlet", "traction"):
            bcs[name] = Opening(normal_stress=0.0)
        elif kind != "inflow":
            raise ValueError(f"unknown edge kind {kind!r}")
    return bcs


def _boundary_source(kinds: dict[str, str], domain: DomainMesh, forms: gf.GranularForms,
                     law: dict, u_e, n, v, ds: ufl.Measure, weight):
    """int (sigma_e n) . v r/d ds on traction edges; on Coulomb edges the tangential
    traction the exact solution leaves over (tests/mms.py), r/d weighted."""
    c = forms.constants
    d, rho_p, g = c["grain_diameter"], c["grain_density"], c["gravity"]
    g_abs = ufl.sqrt(ufl.dot(g, g))
    eps_u = c["eps_u_hat"] * ufl.sqrt(g_abs * d)
    p_floor = c["pressure_floor_hat"] * rho_p * g_abs * d
    traction = ufl.as_vector((law["s_rr"] * n[0] + law["s_rz"] * n[1],
                              law["s_rz"] * n[0] + law["s_zz"] * n[1]))
    source = 0
    for name, kind in kinds.items():
        tag = domain.boundaries[name]
        if kind == "traction":
            source += ufl.dot(traction, v) * weight * ds(tag)
        elif kind == "coulomb":
            sigma_nn = ufl.dot(n, traction)
            compressive = 0.5 * (-sigma_nn + ufl.sqrt(sigma_nn**2 + p_floor**2))
            u_t = u_e - ufl.dot(u_e, n) * n
            b = (traction - sigma_nn * n + forms.boundary_constants[name] * compressive * u_t
                 / ufl.sqrt(ufl.dot(u_t, u_t) + eps_u**2))
            source += ufl.dot(b, v) * weight * ds(tag)
    return source


def build(domain: DomainMesh, sol: ManufacturedRZ, kinds: dict[str, str],
          options: gf.FormOptions, friction_angle_deg: float = 25.0) -> ProblemRZ:
    """The axisymmetric forms of solver.forms with the manufactured sources; ``kinds``:
    edge name -> "dirichlet" | "inflow" | "traction" | "coulomb" (the axis is implied)."""
    forms = gf.build_problem(domain, sol.material(mms.jop()),
                             _conditions(kinds, friction_angle_deg), options=options,
                             axisymmetric=True)
    mesh, c = domain.mesh, forms.constants
    x = ufl.SpatialCoordinate(mesh)
    u_r, u_z, F_r, p_e = sol.fields(x)
    u_e = ufl.as_vector((u_r, u_z))
    law = constitutive_rz(c, u_r, u_z, F_r, p_e)
    f_r, f_z, s = strong_sources(c, x, u_r, u_z, F_r, law)
    d, rho_p, g = c["grain_diameter"], c["grain_density"], c["gravity"]
    g_abs = ufl.sqrt(ufl.dot(g, g))
    momentum_scale = 1 / (rho_p * g_abs * d * d)
    mass_scale = 1 / (rho_p * ufl.sqrt(g_abs * d) * d)
    weight = x[0] / d                     # the forms' r dr dz, in units of d
    v = forms.residual[0].arguments()[0]
    q = forms.residual[1].arguments()[0]
    md = {"quadrature_degree": options.quadrature_degree}
    dx = ufl.Measure("dx", domain=mesh, metadata=md)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=domain.facet_tags, metadata=md)
    n = ufl.FacetNormal(mesh)
    momentum = (f_r * v[0] + f_z * v[1]) * weight * dx \
        + _boundary_source(kinds, domain, forms, law, u_e, n, v, ds, weight)
    residual = list(forms.residual)
    residual[0] = residual[0] - momentum_scale * momentum
    residual[1] = residual[1] - mass_scale * s * q * weight * dx
    inflow = tuple(domain.boundaries[k] for k, kind in kinds.items() if kind == "inflow")
    if inflow:   # the inflow's mass flux is data: int rho_e u_e.n q r/d ds
        residual[1] = residual[1] + mass_scale * law["density"] * ufl.dot(u_e, n) * q \
            * weight * ds(inflow)
    forms.residual = residual
    forms.bcs = forms.bcs + _dirichlet(forms, domain, kinds, u_e)
    return ProblemRZ(forms, domain, u_e, F_r, p_e, law | {"mass_source": s},
                     [k for k, kind in kinds.items() if kind == "coulomb"])


def _dirichlet(forms: gf.GranularForms, domain: DomainMesh, kinds: dict[str, str], u_e
               ) -> list[fem.DirichletBC]:
    """u = interpolant of u_exact on the Dirichlet and inflow edges."""
    V = forms.velocity.function_space
    u_bc = fem.Function(V)
    u_bc.interpolate(fem.Expression(u_e, V.element.interpolation_points))
    facets = np.concatenate([domain.facets(k) for k, kind in kinds.items()
                             if kind in ("dirichlet", "inflow")]).astype(np.int32)
    dofs = fem.locate_dofs_topological(V, domain.mesh.topology.dim - 1, facets)
    return [fem.dirichletbc(u_bc, dofs)]


def interpolate_exact(problem: ProblemRZ, u_factor: float = 1.0, p_factor: float = 1.0) -> None:
    for f, expr, factor in ((problem.forms.velocity, problem.u_exact, u_factor),
                            (problem.forms.pressure, problem.p_exact, p_factor)):
        f.interpolate(fem.Expression(factor * expr, f.function_space.element.interpolation_points))


def errors(problem: ProblemRZ, quadrature_degree: int = 8) -> dict[str, float]:
    """Relative errors in the norms of the 3D body (r-weighted): u_L2; u_H1, the seminorm
    with the hoop part (u_r / r)^2; p_L2; and, per Coulomb edge E, un_E = ||u_h . n||_E /
    (U sqrt(|E|)), U = ||u_e|| / sqrt(volume) (r-weighted too)."""
    forms, mesh = problem.forms, problem.domain.mesh
    r = ufl.SpatialCoordinate(mesh)[0]
    md = {"quadrature_degree": quadrature_degree}
    dx = ufl.Measure("dx", domain=mesh, metadata=md)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=problem.domain.facet_tags, metadata=md)
    u, p, ue = forms.velocity, forms.pressure, problem.u_exact

    def norm(expr, measure) -> float:
        local = fem.assemble_scalar(fem.form(ufl.inner(expr, expr) * r * measure))
        return math.sqrt(mesh.comm.allreduce(local, op=MPI.SUM))

    def h1(w, hoop) -> float:
        return math.hypot(norm(ufl.grad(w), dx), norm(hoop, dx))

    out = {"u_L2": norm(u - ue, dx) / norm(ue, dx),
           "u_H1": h1(u - ue, u[0] / r - problem.hoop_exact) / h1(ue, problem.hoop_exact),
           "p_L2": norm(p - problem.p_exact, dx) / norm(problem.p_exact, dx)}
    n = ufl.FacetNormal(mesh)
    volume = norm(ufl.as_ufl(1.0), dx) ** 2
    speed = norm(ue, dx) / math.sqrt(volume)
    for name in problem.coulomb_edges:
        tag = problem.domain.boundaries[name]
        area = norm(ufl.as_ufl(1.0), ds(tag)) ** 2
        out[f"un_{name}"] = norm(ufl.dot(u, n), ds(tag)) / (speed * math.sqrt(area))
    return out


def solve_and_measure(problem: ProblemRZ, newton, perturbation: float = 0.05) -> mms.Record:
    """Newton from ((1 - perturbation) u_e, (1 + perturbation) p_e), then ``errors``."""
    interpolate_exact(problem, 1 - perturbation, 1 + perturbation)
    start = time.perf_counter()
    with SnesProblem(problem.forms, newton) as snes:
        record = snes.solve()
    seconds = time.perf_counter() - start
    if not record.converged:
        raise RuntimeError(f"axisymmetric MMS Newton failed: {record.reason_text} after "
                           f"{record.iterations} iterations, residual {record.residual_norm:.3g}")
    domain = problem.domain
    cells = domain.num_cells()
    return mms.Record(math.sqrt(domain.area() / cells), cells, problem.forms.dofs,
                      record.iterations, seconds, errors(problem))


def exact_ranges(problem: ProblemRZ, keys=("inertial_number", "solid_fraction", "viscosity")
                 ) -> dict[str, tuple[float, float]]:
    """(min, max) of derived fields of the exact solution at DG2 nodes (the axis included)."""
    mesh = problem.domain.mesh
    Q = fem.functionspace(mesh, ("DG", 2))
    w = fem.Function(Q)
    ranges = {}
    for key in keys:
        w.interpolate(fem.Expression(problem.derived_exact[key], Q.element.interpolation_points))
        ranges[key] = (mesh.comm.allreduce(w.x.array.min(), op=MPI.MIN),
                       mesh.comm.allreduce(w.x.array.max(), op=MPI.MAX))
    return ranges
