"""Quantities derived from a converged solution, one function each, for summary.json.

Each takes the solved forms and the scene (mesh, boundary conditions, width factor) and
returns plain numbers; ``converged_summary`` collects those every run reports.
"""

from __future__ import annotations

import solver.environment  # noqa: F401  (MPI before dolfinx)

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from solver.case import Case
from solver.conditions import Opening
from solver.fields import sample
from solver.forms import GranularForms
from solver.pipe_reference import SectionReference
from solver.runs import reference_summary
from solver.scenes import Scene
from solver.wellposedness import SHEARED_INERTIAL_NUMBER, ill_posed_fraction, well_posed_intervals


def _assemble(forms: GranularForms, integrand: Any) -> float:
    return forms.mesh.comm.allreduce(fem.assemble_scalar(fem.form(integrand)))


def outflow(forms: GranularForms, scene: Scene, name: str) -> float:
    """Mass flux out through opening ``name`` [kg/(m s)] of the solved domain (negative where
    the grains enter): through an opening with its pressure imposed the flux the mass
    equation carries (``GranularForms.imposed_pressure_flux``), elsewhere int rho u.n."""
    bc = scene.boundary_conditions[name]
    if isinstance(bc, Opening) and bc.pressure_imposed:
        return forms.imposed_pressure_flux(name, scene.domain.facets(name))
    return forms.assemble_mass_flux(name)


def mass_flows(forms: GranularForms, scene: Scene) -> tuple[float, float]:
    """(in, out) through the openings, kg/(m s), whole width."""
    out = sum(outflow(forms, scene, n) for n in scene.outflow) * scene.width_factor
    inflow = -sum(outflow(forms, scene, n) for n in scene.inflow) * scene.width_factor
    return inflow, out


def outlet_integral(forms: GranularForms, scene: Scene) -> float:
    """int rho u.n over the outflow openings, whole width [kg/(m s)]: below the outflow of a
    free outlet by the dilation at p -> 0 that its first cells do not resolve."""
    return sum(forms.assemble_mass_flux(n) for n in scene.outflow) * scene.width_factor


def outflow_solid_fraction(forms: GranularForms, scene: Scene, mass_out: float,
                           grain_density: float) -> float:
    """Mean solid fraction on the outflow openings, int rho u.n (``outlet_integral``, whole
    width) / (rho_p int u.n): the discharge's bulk density over rho_p (a silo's orifice
    dilates below phi_max). Both integrals in the forms' measure (r-weighted in (r, z))."""
    n = ufl.FacetNormal(forms.mesh)
    weight = forms.coordinates.weight
    volume = scene.width_factor * sum(_assemble(forms, ufl.dot(forms.velocity, n) * weight
                                                * scene.domain.ds(name))
                                      for name in scene.outflow)
    return mass_out / (grain_density * volume) if volume != 0 else math.nan


def wall_normal_velocity(forms: GranularForms, scene: Scene) -> float:
    """RMS of u.n over the Coulomb walls (0 if there are none): the Nitsche penalty's
    leak through the walls."""
    if "wall" not in scene.domain.boundaries:
        return 0.0
    n = ufl.FacetNormal(forms.mesh)
    local = _assemble(forms, ufl.dot(forms.velocity, n) ** 2 * scene.domain.ds("wall"))
    return math.sqrt(local / scene.domain.length("wall"))


def pressure_min(forms: GranularForms) -> float:
    """Smallest nodal pressure [Pa]; below 0 the material is in tension there, held only
    by the pressure floor of the equation of state."""
    local = float(forms.pressure.x.array.min(initial=math.inf))
    return forms.mesh.comm.allreduce(local, op=MPI.MIN)


def well_posedness(forms: GranularForms, quadrature_degree: int) -> dict[str, Any]:
    """Where the local mu(I) law is ill-posed (``solver.wellposedness``), as areas.

    ``ill_posed_fraction``: the share of the sheared region (I > SHEARED_INERTIAL_NUMBER)
    where C >= 0 (None if nothing is sheared); ``well_posedness``: ``sheared_area`` and
    ``ill_posed_area`` of the solved domain [m^2], by quadrature of the 0/1 indicators
    (their edges are resolved to within a cell).
    """
    dx = ufl.Measure("dx", domain=forms.mesh, metadata={"quadrature_degree": quadrature_degree})
    sheared = ufl.conditional(ufl.gt(forms.derived["inertial_number"], SHEARED_INERTIAL_NUMBER),
                              1.0, 0.0)
    sheared_area = _assemble(forms, sheared * dx)
    ill_area = _assemble(forms, forms.derived["ill_posed"] * dx)
    return {"ill_posed_fraction": ill_area / sheared_area if sheared_area > 0 else None,
            "well_posedness": {"sheared_area": sheared_area, "ill_posed_area": ill_area,
                               "sheared_inertial_number": SHEARED_INERTIAL_NUMBER}}


FREE_OPENING_PRESSURE_TOLERANCE = 0.05
"""Largest median pressure on a traction-free opening, in units of rho_b |g| l (l its
length): above it a converged state is no traction-free solution (``check_free_openings``;
the measured medians: docs/decisions/pressure-carrying-states.md)."""


def free_opening_pressures(forms: GranularForms, scene: Scene) -> dict[str, float]:
    """Median of the nodal pressures [Pa] on each traction-free opening (a silo's orifice,
    a hopper's outlet); the median, unlike the mean, ignores the singular edges.

    sigma.n = 0 there needs p -> 0: above the pressure floor sigma = p (-I + 2 mu D/|gamma|)
    (paper eqs. mod3, eta2) annihilates n only if n is an eigenvector of 2 mu D / |gamma|
    with eigenvalue 1, i.e. only for mu >= 1/sqrt(2), beyond mu_2 of the usual rheologies.
    """
    space = forms.pressure.function_space
    owned = space.dofmap.index_map.size_local
    medians = {}
    for name, bc in scene.boundary_conditions.items():
        if not (isinstance(bc, Opening) and bc.traction_free):
            continue
        dofs = fem.locate_dofs_topological(space, forms.mesh.topology.dim - 1,
                                           scene.domain.facets(name))
        values = np.concatenate(forms.mesh.comm.allgather(
            forms.pressure.x.array[dofs[dofs < owned]]))
        medians[name] = float(np.median(values))
    return medians


def check_free_openings(case: Case, medians: dict[str, float], scene: Scene) -> str | None:
    """Why the solution is rejected, if a traction-free opening's median pressure exceeds
    FREE_OPENING_PRESSURE_TOLERANCE rho_b |g| l (None if none does): Newton can converge
    to such discrete states, which sigma.n = 0 does not allow (docs/silo/pressure_floor)."""
    rho_b = case.material.grain_density * case.material.rheology.phi_max
    for name, median in medians.items():
        scale = rho_b * case.gravity_magnitude * scene.domain.length(name)
        if median > FREE_OPENING_PRESSURE_TOLERANCE * scale:
            floor = case.solver.regularization.pressure_floor
            return (f"converged to a state whose traction-free {name} carries pressure "
                    f"(median {median:.3g} Pa = {median / scale:.2g} rho_b g l), which "
                    "sigma.n = 0 does not allow: refine the mesh along it or raise "
                    f"solver.regularization.pressure_floor (now {floor:g} rho_p g d)")
    return None


def chute_check(case: Case, ref: SectionReference, forms: GranularForms,
                points: int = 401) -> dict[str, Any]:
    """Fully developed chute vs the exact 1D solution, on sections at 1/4, 1/2, 3/4 length;
    an axisymmetric one (the pipe) with the L2 norms of the cross-section, weighted by r."""
    b, length = ref.half_width, case.geometry.length
    x = b * (1 - np.cos(np.linspace(0, np.pi / 2, points)))   # clustered at the wall
    if not case.geometry.symmetry:
        x = np.concatenate([-x[:0:-1], x])
    sections = []
    for y in (0.25 * length, 0.5 * length, 0.75 * length):
        u, p = sample([forms.velocity, forms.pressure],
                      np.column_stack([x, np.full_like(x, y)]), forms.mesh.comm)
        sections.append((u[:, 1], p))
    speed_ref = ref.velocity(np.abs(x))
    weight = x if case.geometry.axisymmetric else np.ones_like(x)

    def l2(f: np.ndarray) -> float:
        return float(np.sqrt(np.trapezoid(f**2 * weight, x)))

    u_mid, p_mid = sections[1]
    return {
        "velocity_l2_relative_error": l2(-u_mid - speed_ref) / l2(speed_ref),
        "pressure_relative_error": float(np.max(np.abs(p_mid - ref.pressure)) / ref.pressure),
        "slip_velocity": float(-u_mid[-1]),
        "slip_velocity_error": float(abs(-u_mid[-1] - ref.slip_velocity)
                                     / max(ref.slip_velocity, 1e-300)
                                     if ref.branch == "slip" else abs(u_mid[-1]) / speed_ref[0]),
        "variation_along_chute": float(max(l2(s[0] - u_mid) for s in sections) / l2(speed_ref)),
        "reference": reference_summary(ref),
    }


def chute_diagnosis(case: Case, ref: SectionReference | None) -> dict[str, Any] | None:
    """What the physics says about a failed chute: the 1D solution's inertial number at the
    wall and in the band, against the Barker-Gray well-posed range (solver.wellposedness)."""
    if ref is None:
        return None
    rheology = case.material.rheology.build()
    wall_I = float(ref.inertial_number(ref.half_width)[0])
    band = np.linspace(ref.half_width - ref.band_width, ref.half_width, 201)
    intervals = well_posed_intervals(rheology)
    ill = ill_posed_fraction(rheology, ref.inertial_number(band))
    posed = any(lo < wall_I < hi for lo, hi in intervals)
    text = (f"1D {ref.branch} branch: inertial number {wall_I:.3g} at the wall, "
            f"{'inside' if posed else 'outside'} the well-posed range "
            + ", ".join(f"({lo:.3g}, {hi:.3g})" for lo, hi in intervals))
    if math.isfinite(ill):
        text += f"; the law is ill-posed on {ill:.0%} of the shear band"
    return {"text": text, "wall_inertial_number_1d": wall_I, "well_posed_intervals": intervals,
            "ill_posed_band_fraction_1d": ill if math.isfinite(ill) else None}


def converged_summary(case: Case, forms: GranularForms, scene: Scene,
                      chute: SectionReference | None) -> dict[str, Any]:
    """The derived quantities of every converged run (summary.json keys)."""
    inflow, out = mass_flows(forms, scene)
    at_outlet = outlet_integral(forms, scene)
    summary: dict[str, Any] = {
        "mass_flow_rate": out, "mass_flow_in": inflow,
        "mass_flow_rate_unit": "kg/s" if scene.axisymmetric else "kg/(m s)",
        "mass_balance_relative_error": abs(inflow - out) / max(abs(out), 1e-300),
        "outlet_integral": at_outlet,
        "outflow_solid_fraction": outflow_solid_fraction(forms, scene, at_outlet,
                                                         case.material.grain_density),
        "wall_normal_velocity_rms": wall_normal_velocity(forms, scene),
        "pressure_min": pressure_min(forms),
        **well_posedness(forms, case.solver.quadrature_degree)}
    if forms.multiplier is not None:
        summary["end_normal_stress"] = float(forms.multiplier.x.array[0])
    if chute is not None:
        summary["chute_vs_1d"] = chute_check(case, chute, forms)
    return summary


EXTREMUM_SPAN = math.log(10.0 ** 0.5)
"""ln of the eps ratio over which ``RegularizationError`` counts the changes at an extremum:
the walk's first step, half a decade."""


@dataclass
class RegularizationError:
    """The discharge rate's dependence on eps along a walk, and when it is small enough.

    The rate of a regularised solution approaches its eps = 0 limit like Q(eps) = Q_0 +
    C eps^a (docs/decisions/regularization-stop.md). From the last three
    stages the exponent a = ln((Q_1 - Q_2) / (Q_2 - Q_3)) / ln(eps_1 / eps_2), clipped to
    [0.25, 1], gives the remaining change |Q_3 - Q_0| ~ |Q_2 - Q_3| / ((eps_2/eps_3)^a - 1).
    The estimate is never below the last change itself: the stages right after the orifice
    opens are not yet in the asymptotic range, and a rate that seems to converge faster than
    eps^1 there, or that has just turned (the sign of the change flipped: an extremum in
    eps), is still moving by about its last changes, counted over at least the walk's half
    decade (EXTREMUM_SPAN): after failed steps the last stages may lie a few hundredths of a
    decade apart, and their small changes say nothing of how far the rate still moves.
    The change before the last bounds the estimate too: under a law no faster than eps^1 a
    change |Q_1 - Q_2| between eps_1 and eps_2 leaves at least |Q_1 - Q_2| eps_3 / (eps_1 -
    eps_2) to come below eps_3, so one small change, where the rate passes an extremum
    between two stages, is not taken for convergence.
    ``add`` says when the estimate is below ``accuracy`` times the rate."""

    accuracy: float
    history: list[tuple[float, float]] = field(default_factory=list)   # (eps_hat, rate)

    def add(self, eps_hat: float, rate: float) -> bool:
        self.history.append((eps_hat, rate))
        error = self.remaining()
        return error is not None and error <= self.accuracy * abs(rate)

    def remaining(self) -> float | None:
        """The estimated |Q(eps_last) - Q(0)| (None before two stages)."""
        if len(self.history) < 2:
            return None
        (e2, q2), (e3, q3) = self.history[-2:]
        change = abs(q2 - q3)
        if len(self.history) < 3 or e2 <= e3:
            return change
        e1, q1 = self.history[-3]
        if e1 <= e2:
            return change
        if (q1 - q2) * (q2 - q3) <= 0:           # an extremum in eps: not yet converged
            return max(change, abs(q1 - q2)) * max(1.0, EXTREMUM_SPAN / math.log(e1 / e3))
        a = min(1.0, max(0.25, math.log(abs(q1 - q2) / max(change, 1e-300)) / math.log(e1 / e2)))
        previous = abs(q1 - q2) * e3 / (e1 - e2)
        return max(change, change / ((e2 / e3) ** a - 1), previous)

    def summary(self) -> dict[str, Any]:
        """summary.json ``regularization``: the walk's rates and where it stopped."""
        return {"accuracy": self.accuracy, "eps_hat": [e for e, _ in self.history],
                "mass_flow_rate": [q for _, q in self.history],
                "remaining_error_estimate": self.remaining()}
