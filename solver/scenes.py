"""From a case to a discrete problem: mesh, boundary conditions, flow constraint, guess.

The scenes of DESIGN.md §3:

* fully developed chute: both ends (inlet, outlet) carry one common unknown normal
  stress lambda, fixed by the imposed flow rate; the ends hold u_x = 0 (the shear
  stress on a section is not zero inside the band, so it may not be left free);
* developing chute: the top is loaded by ``top.surcharge`` (inflow allowed, u_x = 0),
  the outlet is flow-rate controlled (unknown normal stress lambda, u_x = 0);
* silo and hopper: traction-free orifice/outlet, loaded top; the discharge is a result;
* msh: the same conditions by boundary name.

Axisymmetric (``geometry.axisymmetric``): the same scenes in the (r, z) half plane, the
x = 0 line named "axis" (``solver.conditions.Axis``, u_r = 0); the forms' measure is
(r / d) dr dz, so the whole circle's flux is ``solver.coordinates.circle_factor`` = 2 pi d
times the solved domain's (``Scene.width_factor``; Mdot in kg/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI

import meshes
from solver.case import Case, Wall
from solver.conditions import (
    Axis,
    BoundaryCondition,
    CoulombWall,
    FlowRate,
    Grains,
    NoSlipWall,
    Opening,
    Symmetry,
)
from solver.coordinates import circle_factor
from solver.pipe_reference import SectionReference
from solver.regularization import FloorLayer


@dataclass
class Scene:
    domain: meshes.DomainMesh
    grains: Grains
    boundary_conditions: dict[str, BoundaryCondition]
    flow_rate: FlowRate | None
    width_factor: float              # whole width / solved width (2 with a symmetry line;
                                     # axisymmetric: whole circle / forms' flux, 2 pi d)
    outflow: tuple[str, ...]         # boundaries the grains leave through
    inflow: tuple[str, ...]          # boundaries the grains may enter through
    axisymmetric: bool               # (r, z) half plane

    @property
    def half_domain(self) -> bool:
        """The solved domain is half of the whole, mirrored about x = 0 to show it: a
        symmetry line's half, or the (r, z) half plane of a body of revolution."""
        return self.axisymmetric or "symmetry" in self.boundary_conditions

    @property
    def free_outlets(self) -> tuple[str, ...]:
        """Outflow openings the grains leave freely (``Opening.pressure_imposed``)."""
        return tuple(n for n in self.outflow
                     if getattr(self.boundary_conditions[n], "pressure_imposed", False))

    @property
    def free_tops(self) -> tuple[str, ...]:
        """Inflow openings the grains enter freely: loaded by a normal stress alone, no
        velocity held and no flow-rate multiplier (a silo's or hopper's top)."""
        return tuple(n for n in self.inflow
                     if isinstance(bc := self.boundary_conditions[n], Opening)
                     and not bc.flow_rate_multiplier and not bc.zero_velocity_components)


def grains(case: Case) -> Grains:
    return Grains(grain_diameter=case.material.grain_diameter,
                    grain_density=case.material.grain_density,
                    rheology=case.material.rheology.build(), gravity=tuple(case.gravity))


def wall_condition(wall: Wall) -> BoundaryCondition:
    if wall.no_slip:
        return NoSlipWall()
    return CoulombWall(friction_angle_deg=wall.friction_angle_deg)


def chute_refinement(case: Case, reference: SectionReference) -> tuple[float, tuple[float, ...]]:
    """Width meshed at wall_cell_size, and distances from the wall that carry a mesh line.

    What the 1D solution knows: the shear band (b - y_s) must lie inside the fine zone
    (an under-resolved band costs ~2e-4 in velocity), and a mesh line on the yield line
    lets the P2 velocity carry the kink of the profile there (the P1 pressure oscillates
    next to an unresolved kink).
    """
    m, b = case.mesh, 0.5 * case.geometry.width
    band = reference.band_width
    width = m.refinement_width or min(b, 1.25 * band + 4 * m.wall_cell_size)
    aligned = ()
    if m.align_to_yield_line and case.geometry.fully_developed and \
            2 * m.wall_cell_size < band < b - 2 * m.wall_cell_size:
        aligned = (band,)
    return width, aligned


def build_mesh(case: Case, comm: MPI.Comm,
               reference: SectionReference | None = None) -> meshes.DomainMesh:
    """The case's mesh; an axisymmetric built-in geometry is its half domain with the
    symmetry line named "axis" (``meshes.with_axis``)."""
    domain = _built_mesh(case, comm, reference)
    g = case.geometry
    return meshes.with_axis(domain) if g.axisymmetric and g.kind != "msh" else domain


def _built_mesh(case: Case, comm: MPI.Comm,
                reference: SectionReference | None) -> meshes.DomainMesh:
    g, m = case.geometry, case.mesh
    sizes = {"cell_size": m.cell_size, "wall_cell_size": m.wall_cell_size}
    if g.kind == "chute":
        width, aligned = chute_refinement(case, reference) if reference else (None, ())
        return meshes.chute(comm, g.width, g.length, symmetry=g.symmetry, **sizes,
                            structured=m.structured, refinement_width=width,
                            aligned_distances=aligned)
    if g.kind == "silo":
        return meshes.silo(comm, g.width, g.height, g.orifice_width, symmetry=g.symmetry, **sizes)
    if g.kind == "hopper":
        return meshes.hopper(comm, g.width, g.height, g.outlet_width, g.half_angle_deg,
                             symmetry=g.symmetry, **sizes)
    return meshes.from_msh(comm, g.file, g.boundaries)


def build_scene(case: Case, comm: MPI.Comm, reference: SectionReference | None = None) -> Scene:
    """Mesh and conditions of ``case``; a chute's 1D ``reference`` guides its mesh."""
    domain = build_mesh(case, comm, reference)
    names = set(domain.boundaries)
    surcharge = case.top.surcharge
    conditions: dict[str, BoundaryCondition] = {"wall": wall_condition(case.walls)}
    flow_rate = None
    g = case.geometry
    symmetric = "symmetry" in names
    width_factor = circle_factor(case.material.grain_diameter) if g.axisymmetric \
        else 2.0 if symmetric else 1.0
    if g.kind == "chute" or (g.kind == "msh" and case.flow is not None):
        mdot = case.flow.mass_flow_rate / width_factor
        developed = g.kind == "chute" and g.fully_developed
        conditions["inlet"] = Opening(normal_stress=0.0 if developed else surcharge,
                                      flow_rate_multiplier=developed,
                                      zero_velocity_components=(0,))
        conditions["outlet"] = Opening(flow_rate_multiplier=True, zero_velocity_components=(0,))
        flow_rate = FlowRate(boundary="outlet", mass_flow_rate=mdot)
    else:
        floor = case.floor if case.floor is not None else case.walls
        top = Opening(normal_stress=surcharge, pressure_imposed=case.top.pressure_imposed,
                      inflow_at_rest=case.top.inflow_density == "at_rest")
        for name, condition in (("floor", wall_condition(floor)),
                                ("orifice", Opening(pressure_imposed=True)),
                                ("outlet", Opening(pressure_imposed=True)),
                                ("top", top), ("inlet", top)):
            if name in names:
                conditions[name] = condition
    if symmetric:
        conditions["symmetry"] = Symmetry(component=0)
    if "axis" in names:
        conditions["axis"] = Axis()
    conditions = {k: v for k, v in conditions.items() if k in names}
    outflow = tuple(k for k in ("outlet", "orifice") if k in conditions)
    inflow = tuple(k for k in ("inlet", "top") if k in conditions)
    return Scene(domain, grains(case), conditions, flow_rate, width_factor, outflow, inflow,
                 g.axisymmetric)


def outlet_pressure_floor(case: Case, scene: Scene) -> float:
    """The pressure floor [rho_p |g| d] of a scene with free outlets: at least
    ``solver.regularization.outlet_floor`` times rho_b |g| h, h the outlets' mean cell size
    along them, rho_b = rho_p phi_max: the pressure over about one cell above the outlet,
    over which the floor spreads the dilation at p -> 0 (``solver.regularization``); it
    vanishes with h. The case's ``pressure_floor`` where there is no free outlet."""
    floor = case.solver.regularization.pressure_floor
    if not scene.free_outlets:
        return floor
    h = max(scene.domain.mean_facet_length(n) for n in scene.free_outlets)
    return max(floor, _cell_floor(case, case.solver.regularization.outlet_floor, h))


def free_top_floors(case: Case, scene: Scene, scene_floor: float) -> tuple[FloorLayer, ...]:
    """The floor next to each free top: ``solver.regularization.top_floor`` times
    rho_b |g| h_top, h_top the top's mean cell size, in a layer about h_top thick: the
    outlet's rule (``outlet_pressure_floor``) on the top's own cells, for the reason
    ``FloorLayer`` gives. Only layers above ``scene_floor`` (the scene's own floor
    [rho_p |g| d]) are kept."""
    kappa = case.solver.regularization.top_floor
    layers = []
    for name in scene.free_tops:
        h = scene.domain.mean_facet_length(name)
        if (floor_hat := _cell_floor(case, kappa, h)) > scene_floor:
            layers.append(FloorLayer(name, floor_hat, h))
    return tuple(layers)


def outlet_edge_floors(case: Case, scene: Scene, scene_floor: float
                       ) -> tuple[FloorLayer, ...]:
    """The floor at each free outlet's edges with the scene's floor (the wall beside a
    silo's orifice, collinear with it): ``solver.regularization.edge_floor`` times
    rho_b |g| l, l = ``edge_floor_length`` grain diameters, decaying over l, for the reason
    ``FloorLayer`` gives. The floor carries the bin's load up to the orifice's edge, where
    p jumps to 0; a hopper's converging walls carry a stress that falls towards their
    outlet (the radial stress field, sigma ~ distance from the apex), and there the layer
    made hoppers fail at half-angles outside the tuning matrix, in the opening and in the
    eps walk (docs/decisions/orifice.md, "The edge floor at the floor only"). Only layers
    above ``scene_floor`` [rho_p |g| d] are kept."""
    r, d = case.solver.regularization, case.material.grain_diameter
    length = r.edge_floor_length * d
    floor_hat = _cell_floor(case, r.edge_floor, length)
    if floor_hat <= scene_floor or "floor" not in scene.boundary_conditions:
        return ()
    return tuple(FloorLayer(name, floor_hat, length, corners_with=("floor",))
                 for name in scene.free_outlets)


def shear_rate_resolution(case: Case, scene: Scene) -> float:
    """kappa_h of the shear rate's cell term (``solver.forms._resolved_shear_rate``):
    ``solver.regularization.shear_rate_resolution`` in a scene with a free outlet, 0
    elsewhere. A free-outlet scene (silo, hopper, .msh) walks eps down from a guess at
    rest through its creeping zones, whose edges the term keeps resolved; a chute starts
    from its 1D solution at the final eps, where the term would only add its O(h)
    smoothing of the plug's edge (5e-3 of the velocity of a vertical chute at W = 50 d,
    against 1e-5 without; docs/decisions/shear-rate-resolution.md)."""
    return case.solver.regularization.shear_rate_resolution if scene.free_outlets else 0.0


def _cell_floor(case: Case, kappa: float, h: float) -> float:
    """kappa rho_b |g| h, the pressure over a cell of size h, in units of rho_p |g| d
    (rho_b = rho_p phi_max): kappa phi_max h / d."""
    m = case.material
    return kappa * m.rheology.phi_max * h / m.grain_diameter


def janssen_pressure(depth: np.ndarray, saturated: float, surcharge: float,
                     length: float) -> np.ndarray:
    """p(z) = p_sat (1 - e^(-z/l)) + s e^(-z/l): Janssen's saturation with depth z."""
    decay = np.exp(-np.maximum(depth, 0.0) / length)
    return saturated * (1 - decay) + surcharge * decay


def janssen_length(hydraulic_radius: float, tan_delta: float) -> float:
    """l = R_h / (K tan(delta)) with K = 1 (the model's stress is isotropic in a steady
    plug), R_h the section's area over its wetted perimeter (``hydraulic_radius``)."""
    return hydraulic_radius / tan_delta if tan_delta > 0 else math.inf


def hydraulic_radius(width: float, axisymmetric: bool) -> float:
    """Area over wetted perimeter of a section of width W: W/2 for a slot between two
    walls (per unit depth), W/4 for a round one (pi R^2 / (2 pi R) = R/2). Janssen's
    saturated pressure is rho_b g R_h / tan(delta)."""
    return 0.25 * width if axisymmetric else 0.5 * width
