"""Initial guesses for Newton: what a case already knows about its solution."""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

from solver.case import Case
from solver.conditions import LoadPath, LoadSteps
from solver.forms import GranularForms
from solver.pipe_reference import PipeReference, SectionReference, regularised_pipe
from solver.reference import RegularisedChute, regularised_chute
from solver.regularization import Scales
from solver.rheology import RheologyError
from solver.scenes import Scene, hydraulic_radius, janssen_length, janssen_pressure


def initial_guess(case: Case, scene: Scene, forms: GranularForms,
                  ref: SectionReference | None) -> bool:
    """Set the unknowns to what the case knows of its solution; True if that guess is
    accurate (close to the solution at the final regularisation, where Newton is tried
    first: ``solver.simulate``).

    A fully developed chute (or pipe) starts from the regularised 1D solution at the final
    eps (``regularised_chute``, ``regularised_pipe``; accurate), or from the exact
    (eps = 0) 1D solution ``ref`` (``solver.runs.chute_reference``) if the regularised one
    cannot be built. A
    developing chute starts from the exact 1D solution; silos and hoppers from material
    at rest under Janssen's pressure.

    Where the case itself is hard to start from, the guess solves an easier problem and
    sets ``forms.load_path`` to walk back to the case (``solver.newton``): a developing
    chute starts loaded at the saturated (1D) pressure, where the exact 1D solution
    solves it (``developing_chute_load_path``); a silo or hopper starts with its orifice
    closed by the Janssen floor pressure (``orifice_load_path``)."""
    g = case.geometry
    rho_g = case.material.grain_density * case.gravity_magnitude
    phi_max = case.material.rheology.phi_max
    tan_wall = case.walls.tan_delta or case.material.rheology.build().G_jammed
    if g.kind == "chute":
        b = ref.half_width
        profile = regularised_guess(case, ref) if g.fully_developed else None
        speed = (profile or ref).velocity
        forms.velocity.interpolate(lambda x: np.vstack(
            [np.zeros_like(x[0]), -speed(np.minimum(np.abs(x[0]), b))]))
        path = None if g.fully_developed else developing_chute_load_path(case, forms, ref)
        p_1d = ref.pressure if profile is None else profile.pressure
        if g.fully_developed or path is not None:
            pressure = lambda x: np.full_like(x[0], p_1d)  # noqa: E731
        else:
            length = janssen_length(hydraulic_radius(g.width, g.axisymmetric), tan_wall)
            pressure = lambda x: janssen_pressure(  # noqa: E731
                g.length - x[1], ref.pressure, case.top.surcharge, length)
        forms.pressure.interpolate(pressure)
        if forms.multiplier is not None:
            end = p_1d if g.fully_developed or path is not None \
                else float(pressure(np.zeros((2, 1)))[0])
            forms.multiplier.x.array[:] = end
        forms.load_path = path
        return profile is not None
    height = g.height if g.kind in ("silo", "hopper") else float(
        scene.domain.mesh.comm.allreduce(scene.domain.mesh.geometry.x[:, 1].max(), op=MPI.MAX))
    radius = hydraulic_radius(g.width, g.axisymmetric) if g.kind in ("silo", "hopper") \
        else height
    saturated = rho_g * phi_max * radius / tan_wall
    length = janssen_length(radius, tan_wall)
    forms.velocity.x.array[:] = 0.0
    forms.pressure.interpolate(lambda x: janssen_pressure(height - x[1], saturated,
                                                          case.top.surcharge, length))
    floor = float(janssen_pressure(np.array([height]), saturated, case.top.surcharge, length)[0])
    forms.load_path = orifice_load_path(case, forms, floor)
    return False


def regularised_guess(case: Case, reference: SectionReference
                      ) -> RegularisedChute | None:
    """The fully developed chute's (or pipe's) regularised 1D solution at the case's final
    eps, eps_u and pressure floor, scaled to SI as ``solver.forms`` does (eps_hat
    sqrt(g/d), eps_u_hat sqrt(g d), p_floor_hat rho_p g d); None if it cannot be built."""
    scales = Scales(case.material.grain_diameter, case.material.grain_density,
                    case.gravity_magnitude)
    r = case.solver.regularization
    solve = regularised_pipe if isinstance(reference, PipeReference) else regularised_chute
    try:
        return solve(
            reference, eps=r.shear_rate_eps * scales.shear_rate,
            eps_u=r.slip_eps * scales.velocity, pressure_floor=r.pressure_floor * scales.stress,
            inertial_number_cap=r.inertial_number_cap)
    except (RheologyError, ValueError):
        return None


def orifice_load_path(case: Case, forms: GranularForms, floor_pressure: float
                      ) -> LoadPath | None:
    """Silos and hoppers: open the traction-free orifice gradually ("gate opening").

    The orifice (or outlet) starts loaded by the Janssen pressure at the floor, so that
    the material at rest under Janssen's pressure (the guess) nearly solves the problem;
    its normal stress (the pressure there: a free outlet) is then walked to 0 at
    ``solver.load_continuation.opening_eps_hat``, and the regularisation afterwards.
    Started directly with a free
    orifice, Newton meets the singular orifice edges (Coulomb floor against a free
    boundary) and the vanishing pressure along the orifice with a state at rest, and
    stalls at every eps.

    The state changes fastest as the stress goes to 0: over the silo matrix, steps
    straight to 0 from a quarter, an eighth, a sixteenth of the start failed after ~25
    iterations each (a quarter of all its iterations), while steps that halve the stress
    converge in ~5. With ``opening_last_step_floors`` K, no step goes more than half of
    the remaining way while the stress is above K outlet pressure floors
    (``LoadPath.last_step``); then it is set to 0. Not the default: halving meets folds
    that a long step passes (docs/decisions/opening.md, "The end of the opening").
    """
    name = next((n for n in ("orifice", "outlet") if n in forms.boundary_constants), None)
    if name is None or floor_pressure <= 0:
        return None
    opening = case.solver.load_continuation
    outlet_floor = float(forms.constants["pressure_floor_hat"].value) * forms.scales.stress
    return LoadPath(constants=[forms.boundary_constants[name]], start=[floor_pressure],
                    end=[0.0], steps=LoadSteps.from_case(case), label=f"{name} stress",
                    eps_hat=opening.opening_eps_hat,
                    last_step=None if opening.opening_last_step_floors is None
                    else opening.opening_last_step_floors * outlet_floor)


def developing_chute_load_path(case: Case, forms: GranularForms,
                               ref: SectionReference,
                               tolerance: float = 1e-3) -> LoadPath | None:
    """Continuation in the top's surcharge, from the 1D pressure p_sat to the case's value.

    Loaded at p_sat, the developing chute is fully developed from the top down: the exact
    1D solution solves it, for every eps. Started directly at a small surcharge instead,
    the regularised problem at intermediate eps (1e-2 .. 1e-3 sqrt(g/d)) has its plug
    creeping at I ~ d eps sqrt(rho_p / p) ~ 1e-2 near the lightly loaded top, inside the
    range where the mu(I) law is ill-posed (I < 0.019, solver.wellposedness), and Newton
    stalls there. At the final eps the plug is rigid, and the surcharge can be walked down
    from p_sat. None when the surcharge is already within ``tolerance`` of p_sat (or the
    chute has no "inlet" opening with a surcharge constant).
    """
    inlet = forms.boundary_constants.get("inlet")
    target = case.top.surcharge
    if inlet is None or abs(target - ref.pressure) <= tolerance * ref.pressure:
        return None
    return LoadPath(constants=[inlet], start=[ref.pressure], end=[target],
                    steps=LoadSteps.from_case(case), label="surcharge",
                    eps_hat=case.solver.load_continuation.surcharge_eps_hat)
