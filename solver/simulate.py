"""`granflow run`: a case solved by Newton with continuation, and its results written.

Order: mesh and boundary conditions (``solver.scenes``) -> forms (``solver.forms``) ->
initial guess -> continuation (``solver.newton``) -> output (``solver.fields``,
``solver.output``). Only rank 0 prints and writes the summary; every rank takes part in
assembly, sampling and VTK output.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import solver.environment  # noqa: F401  (MPI before dolfinx)
import numpy as np
from mpi4py import MPI

from solver.case import Case
from solver.fields import interpolate, output_spaces, sample, write_vtk
from solver.forms import FormOptions, GranularForms, Opening, build_problem
from solver.newton import (Continuation, ContinuationSolver, IterationEvent, NewtonOptions,
                           SolveResult, StageRecord)
from solver.output import OutputFolder, profile_points, write_profile
from solver.reference import ChuteReference
from solver.runs import chute_reference, reference_summary
from solver.guess import initial_guess
from solver.scenes import Scene, build_scene

OUTPUT_FIELDS = ("solid_fraction", "inertial_number", "shear_rate", "viscosity", "friction",
                 "barker_gray", "ill_posed")


class SolveFailed(RuntimeError):
    """Newton/continuation did not reach the final regularization (exit 3)."""

    def __init__(self, summary: dict[str, Any]) -> None:
        super().__init__(summary["reason"])
        self.summary = summary


@dataclass
class Progress:
    """Callbacks for the terminal (rank 0 only); all optional."""

    on_iteration: Callable[[IterationEvent], None] | None = None
    on_stage: Callable[[StageRecord], None] | None = None
    on_message: Callable[[str], None] | None = None


def form_options(case: Case) -> FormOptions:
    s = case.solver
    return FormOptions(element=s.element, quadrature_degree=s.quadrature_degree, nitsche_penalty=s.nitsche_penalty,
                       friction_threshold=s.friction_threshold,
                       inertia=s.inertia, eps_hat=s.continuation.start,
                       eps_u_hat=s.continuation.start,
                       pressure_floor_hat=s.regularization.pressure_floor,
                       pressure_stabilization=s.pressure_stabilization)


def newton_options(case: Case) -> NewtonOptions:
    n = case.solver.newton
    return NewtonOptions(line_search=n.linesearch, max_iterations=n.max_iterations,
                         atol=n.atol, rtol=n.rtol, step_tolerance=n.step_tolerance,
                         linear_solver=case.solver.linear_solver,
                         extra_options=dict(case.solver.petsc_options))


def continuation(case: Case) -> Continuation:
    c, r = case.solver.continuation, case.solver.regularization
    return Continuation(eps_hat=(c.start, r.shear_rate_eps), eps_u_hat=(c.start, r.slip_eps),
                        first_step=c.step_decades, max_step=c.step_decades,
                        min_step=c.min_step_decades, max_stages=c.max_stages,
                        predictor=c.predictor, time_limit_s=case.solver.time_limit_s)


PRESSURE_CARRYING_RETRY_SHIFTS = (-0.5, 0.5)
"""Decades by which the continuation start moves for a new walk from the case's own guess
when the first one ended in a state whose traction-free orifice carries pressure
(``check_free_openings``), or in a failure after such a state. Measured (silo of the case
mesh, H = 0.1 m, D = 15 d): from eps_hat = 1e-2 and 2e-2 the walk ends there; from 3e-3,
5e-3 and 3e-2 in the traction-free state (the same 9.96383 kg/(m s) from all three). At
H = 0.3 m (D = 20 d) the walk from 3.2e-2 stalls and that from 3.2e-3 ends with pressure
on the orifice again."""

DIRECT_MAX_ITERATIONS = 10
"""Newton iterations allowed at the final eps from an accurate guess: the regularised 1D
chute needs 5 (4 and one to confirm the update); one that needs many more is not close,
and the continuation is cheaper than carrying on."""


def mass_flows(forms: GranularForms, scene: Scene) -> tuple[float, float]:
    """(in, out) through the openings, kg/(m s), whole width."""
    flux = {name: forms.assemble_mass_flux(name) for name in scene.outflow + scene.inflow}
    out = sum(flux[n] for n in scene.outflow) * scene.width_factor
    inflow = -sum(flux[n] for n in scene.inflow) * scene.width_factor
    return inflow, out


def outflow_solid_fraction(forms: GranularForms, scene: Scene, mass_out: float,
                           grain_density: float) -> float:
    """Mean solid fraction of the outflow, mass flux ``mass_out`` (``mass_flows``, whole
    width) / (rho_p volume flux): the discharge's bulk density over rho_p (a silo's
    orifice dilates below phi_max)."""
    import ufl
    from dolfinx import fem

    n = ufl.FacetNormal(forms.mesh)
    volume = scene.width_factor * sum(forms.mesh.comm.allreduce(fem.assemble_scalar(fem.form(
        ufl.dot(forms.velocity, n) * scene.domain.ds(name)))) for name in scene.outflow)
    return mass_out / (grain_density * volume) if volume != 0 else math.nan


def _chute_check(case: Case, ref: ChuteReference, forms: GranularForms,
                 comm: MPI.Comm, points: int = 401) -> dict[str, Any]:
    """Fully developed chute vs the exact 1D solution, on sections at 1/4, 1/2, 3/4 length."""
    b, length = ref.half_width, case.geometry.length
    x = b * (1 - np.cos(np.linspace(0, np.pi / 2, points)))   # clustered at the wall
    if not case.geometry.symmetry:
        x = np.concatenate([-x[:0:-1], x])
    sections = []
    for y in (0.25 * length, 0.5 * length, 0.75 * length):
        u, p = sample([forms.velocity, forms.pressure],
                      np.column_stack([x, np.full_like(x, y)]), comm)
        sections.append((u[:, 1], p))
    speed_ref = ref.velocity(np.abs(x))

    def l2(f: np.ndarray) -> float:
        return float(np.sqrt(np.trapezoid(f**2, x)))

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


def _wall_velocity_normal(forms: GranularForms, scene: Scene) -> float:
    """max |u.n| over the Coulomb walls' facet midpoints, over ranks (0 if none)."""
    import ufl
    from dolfinx import fem

    if "wall" not in scene.domain.boundaries:
        return 0.0
    n = ufl.FacetNormal(forms.mesh)
    ds = scene.domain.ds("wall")
    local = fem.assemble_scalar(fem.form(ufl.dot(forms.velocity, n) ** 2 * ds))
    length = scene.domain.length("wall")
    return math.sqrt(forms.mesh.comm.allreduce(local) / length)


FREE_OPENING_PRESSURE_TOLERANCE = 0.05
"""Largest median pressure on a traction-free opening, in units of rho_b |g| l (l its length)."""


def free_opening_pressures(forms: GranularForms, scene: Scene) -> dict[str, float]:
    """Median of the nodal pressures [Pa] on each traction-free opening (a silo's orifice,
    a hopper's outlet); the median, unlike the mean, ignores the singular edges.

    sigma.n = 0 there needs p -> 0: above the pressure floor sigma = p (-I + 2 mu D/|gamma|)
    (paper eqs. mod3, eta2), which annihilates n only if n is an eigenvector of 2 mu D /
    |gamma| with eigenvalue 1, i.e. only for mu >= 1/sqrt(2) (|gamma| >= sqrt(2) |D_nn|),
    beyond mu_2 of the usual rheologies. A converged discrete state whose orifice carries
    pressure is therefore not a traction-free solution (``check_free_openings``)."""
    from dolfinx import fem

    space = forms.pressure.function_space
    owned = space.dofmap.index_map.size_local
    medians = {}
    for name, bc in scene.boundary_conditions.items():
        if not isinstance(bc, Opening) or bc.normal_stress != 0 or bc.flow_rate_multiplier \
                or bc.zero_velocity_components:
            continue
        dofs = fem.locate_dofs_topological(space, forms.mesh.topology.dim - 1,
                                           scene.domain.facets(name))
        values = np.concatenate(forms.mesh.comm.allgather(
            forms.pressure.x.array[dofs[dofs < owned]]))
        medians[name] = float(np.median(values))
    return medians


def check_free_openings(case: Case, medians: dict[str, float], scene: Scene) -> str | None:
    """Why the solution is rejected, if a traction-free opening's median pressure exceeds
    FREE_OPENING_PRESSURE_TOLERANCE rho_b |g| l (None if none does). Newton can converge to
    such states: at pressure floors <= 0.5 rho_p g d (coarse silo, D = 20 d: 120-230 Pa
    along the orifice, a 15 % lower discharge rate), on a coarse orifice mesh, and at
    D = 15 d and at H = 3 W on the case mesh (3.5 % and 1.3 % lower; a new walk leaves the
    first, PRESSURE_CARRYING_RETRY_SHIFTS); medians 1.1, 0.23, 0.088 rho_b g l.
    Traction-free states (the converged runs of tools/silo_study.py and the tests): -0.073
    ... +0.017 rho_b g l, p < 0 along most of the orifice, held by the floor
    (docs/silo/pressure_floor)."""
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


def well_posedness(forms: GranularForms, quadrature_degree: int) -> dict[str, Any]:
    """Where the local mu(I) law is ill-posed (``solver.wellposedness``), as areas.

    summary.json keys: ``ill_posed_fraction``, the share of the sheared region where
    C >= 0 (None if nothing is sheared), and ``well_posedness``: ``sheared_area`` (where
    I > SHEARED_INERTIAL_NUMBER) and ``ill_posed_area``, of the solved domain [m^2], by
    quadrature of the 0/1 indicators (their edges are resolved to within a cell).
    """
    import ufl
    from dolfinx import fem

    from solver.wellposedness import SHEARED_INERTIAL_NUMBER

    dx = ufl.Measure("dx", domain=forms.mesh, metadata={"quadrature_degree": quadrature_degree})
    sheared = ufl.conditional(ufl.gt(forms.derived["inertial_number"], SHEARED_INERTIAL_NUMBER),
                              1.0, 0.0)
    comm = forms.mesh.comm
    sheared_area, ill_area = (comm.allreduce(fem.assemble_scalar(fem.form(f * dx)))
                              for f in (sheared, forms.derived["ill_posed"]))
    return {"ill_posed_fraction": ill_area / sheared_area if sheared_area > 0 else None,
            "well_posedness": {"sheared_area": sheared_area, "ill_posed_area": ill_area,
                               "sheared_inertial_number": SHEARED_INERTIAL_NUMBER}}


def linear_solve_time(solver: ContinuationSolver) -> float:
    """Wall time of one residual + Jacobian assembly + LU factorization + solve at the
    final state: the unit of ``cost_in_linear_solves`` (the steady solve's cost in it)."""
    snes, problem = solver.problem.solver, solver.problem
    x, b, A = problem.x, problem.b, problem.A
    ksp = snes.getKSP()
    update = x.duplicate()
    comm = solver.forms.mesh.comm
    comm.Barrier()
    start = time.perf_counter()
    snes.computeFunction(x, b)
    snes.computeJacobian(x, A, problem.P_mat or A)
    ksp.setOperators(A, problem.P_mat or A)
    ksp.setUp()
    ksp.solve(b, update)
    elapsed = time.perf_counter() - start
    update.destroy()
    return comm.allreduce(elapsed, op=MPI.MAX)


def failure_diagnosis(case: Case, ref: ChuteReference | None) -> dict[str, Any] | None:
    """What the physics says about a failed chute: the 1D solution's inertial number at the
    wall and in the band, against the Barker-Gray well-posed range (solver.wellposedness)."""
    if ref is None:
        return None
    from solver.wellposedness import ill_posed_fraction, well_posed_intervals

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


def _write_log(path: Path, events: list[IterationEvent]) -> None:
    with path.open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(["stage", "eps_hat", "eps_u_hat", "iteration", "residual_norm"])
        for e in events:
            writer.writerow([e.stage, e.eps_hat, e.eps_u_hat, e.iteration, e.residual_norm])


def newton_summary(result: SolveResult) -> dict[str, Any]:
    return {"stages": [{"stage": s.stage, "eps_hat": s.eps_hat, "eps_u_hat": s.eps_u_hat,
                        "load": s.load, "converged": s.converged, "iterations": s.iterations,
                        "linear_iterations": s.linear_iterations,
                        "reason": s.reason_text} for s in result.stages],
            "iterations_per_stage": result.iterations_per_stage,
            "linear_iterations_total": result.linear_solves,
            "jacobian_assemblies": result.jacobian_assemblies,
            "residual_evaluations": result.residual_evaluations,
            "final_eps_hat": result.final_eps_hat, "final_eps_u_hat": result.final_eps_u_hat,
            "solve_time_s": result.wall_time_s, "message": result.message}


@dataclass
class WarmStart:
    """A solution handed to the next run of a sweep: the previous run's converged state
    ``solver.continuation.warm_start_decades`` above the final eps (or at the final eps
    if its walk was shorter), where the next run starts its walk.

    Started from the final (smallest-eps) state instead, Newton fails even after a small
    change of load: at eps_hat = 1e-6 the plug's creep responds stiffly (silo, surcharge
    50 -> 80 Pa: no convergence in 25 iterations), and at a larger eps that state's creep
    is far too slow (initial residual 10x the cold start's)."""

    velocity: Any            # fem.Functions on the previous run's mesh
    pressure: Any
    multiplier: float | None
    regularization: tuple[float, float]      # (eps_hat, eps_u_hat) of that state
    domain: dict[str, Any]   # the previous case's geometry and mesh sections

    @classmethod
    def of(cls, case: Case, forms: GranularForms, solver: ContinuationSolver) -> WarmStart:
        from dolfinx import fem

        eps_hat, eps_u_hat, state = solver.checkpoint or (*forms.regularization, forms.state())
        velocity, pressure = (fem.Function(f.function_space)
                              for f in (forms.velocity, forms.pressure))
        velocity.x.array[:], pressure.x.array[:] = state[0], state[1]
        multiplier = None if forms.multiplier is None else float(state[2][0])
        return cls(velocity, pressure, multiplier, (eps_hat, eps_u_hat), _domain_keys(case))

    def fits(self, case: Case) -> bool:
        """Same geometry and mesh. Across a change of geometry the previous solution is no
        use: with the orifice edges moved (silo, D = 20 -> 15 mm) Newton from it fails."""
        return self.domain == _domain_keys(case)

    def apply(self, forms: GranularForms, comm: MPI.Comm) -> float:
        """Set u and p of ``forms`` to this solution at every node its domain covers (the
        case's own guess stays elsewhere, e.g. where a wider domain reaches past it);
        returns the covered fraction of the nodes."""
        covered, total = 0, 0
        for new, old in ((forms.velocity, self.velocity), (forms.pressure, self.pressure)):
            space = new.function_space
            mine = space.tabulate_dof_coordinates()[:, :2]
            counts = comm.allgather(len(mine))
            offset = sum(counts[:comm.rank])
            values = sample([old], np.concatenate(comm.allgather(mine)), comm)[0]
            values = values[offset:offset + len(mine)].reshape(len(mine), -1)
            inside = np.all(np.isfinite(values), axis=1)
            array = new.x.array.reshape(len(mine), -1)
            array[inside] = values[inside]
            covered += comm.allreduce(int(inside.sum()))
            total += comm.allreduce(len(mine))
        if self.multiplier is not None and forms.multiplier is not None:
            forms.multiplier.x.array[:] = self.multiplier
        return covered / total


def _domain_keys(case: Case) -> dict[str, Any]:
    return case.model_dump(mode="json", include={"geometry", "mesh"})


def run_case(case: Case, directory: Path, comm: MPI.Comm = MPI.COMM_WORLD,
             progress: Progress | None = None) -> dict[str, Any]:
    """Solve ``case`` and write its results into ``directory``; raise SolveFailed on failure."""
    return solve_case(case, directory, comm, progress)[0]


def solve_case(case: Case, directory: Path, comm: MPI.Comm = MPI.COMM_WORLD,
               progress: Progress | None = None, warm_start: WarmStart | None = None
               ) -> tuple[dict[str, Any], WarmStart]:
    """``run_case``, optionally started from a previous run's solution (``WarmStart``),
    from which the last ``solver.continuation.warm_start_decades`` of the regularisation
    walk are tried first; if that fails, the case's own guess and the full continuation
    follow. Returns the summary and this run's solution (for the next run).

    ``warm_start`` is not used (summary ``warm_start.skipped`` says why) by a fully
    developed chute, whose own guess, the regularised 1D solution, is better, nor across a
    change of geometry or mesh (``WarmStart.fits``). A guess that ``initial_guess`` flags
    accurate (that one) is tried at the final eps first, by the same fall-back rule."""
    progress = progress or Progress()
    start = time.perf_counter()
    folder = OutputFolder(directory, comm)
    folder.prepare()
    say = progress.on_message or (lambda text: None)
    chute = chute_reference(case) if case.geometry.kind == "chute" else None
    scene = build_scene(case, comm, chute)
    say(f"mesh: {scene.domain.num_cells()} cells; boundaries {sorted(scene.boundary_conditions)}")
    forms = build_problem(scene.domain, scene.material, scene.boundary_conditions,
                          scene.flow_rate, form_options(case))
    guess_start = time.perf_counter()
    accurate = initial_guess(case, scene, forms, chute)
    guess_time = time.perf_counter() - guess_start
    exact_guess = chute is not None and case.geometry.fully_developed
    events: list[IterationEvent] = []

    def on_iteration(event: IterationEvent) -> None:
        events.append(event)
        if progress.on_iteration:
            progress.on_iteration(event)

    say(f"dofs: {forms.dofs} on {comm.size} rank(s)")
    solver = ContinuationSolver(forms, newton_options(case), continuation(case))
    warm: dict[str, Any] = {"used": False}
    if warm_start is not None and exact_guess:
        warm["skipped"] = "the 1D guess is better"
    elif warm_start is not None and not warm_start.fits(case):
        warm["skipped"] = "geometry or mesh changed"
    use_warm_start = warm_start is not None and "skipped" not in warm
    checkpoint = case.solver.continuation.warm_start_decades
    try:
        result = None
        first_try: dict[str, Any] | None = None     # solve() arguments of a shortcut attempt
        own_guess, own_path = forms.state(), forms.load_path
        if use_warm_start:
            warm["covered_fraction"] = warm_start.apply(forms, comm)
            forms.load_path = None
            say(f"warm start from the previous solution at eps_hat = "
                f"{warm_start.regularization[0]:.3g}")
            first_try = {"start_at": warm_start.regularization}
        elif accurate:      # the guess nearly solves the problem at the final eps: start there
            schedule = solver.continuation
            first_try = {"start_at": schedule.point(schedule.decades),
                         "max_iterations": DIRECT_MAX_ITERATIONS}
        if first_try is not None:
            result = solver.solve(on_iteration=on_iteration, on_stage=progress.on_stage,
                                  checkpoint_decades=checkpoint, **first_try)
            if use_warm_start:
                warm.update(used=True, converged=result.converged)
            if not result.converged:
                say(f"the shortcut failed ({result.message}): the case's own guess and the "
                    "full continuation")
                forms.restore(own_guess)
                forms.load_path = own_path
        if result is None or not (result.converged or solver.timed_out):
            walk = solver.solve(on_iteration=on_iteration, on_stage=progress.on_stage,
                                initial_state_is_limit=exact_guess,
                                checkpoint_decades=checkpoint)
            result = walk if result is None else result.then(walk)
        schedule, new_walks = solver.continuation, 0
        opening_pressures: dict[str, float] = {}

        def rejection() -> str | None:
            """Why the converged state is no traction-free solution (None if it is)."""
            nonlocal opening_pressures
            opening_pressures = free_opening_pressures(forms, scene)
            return check_free_openings(case, opening_pressures, scene)

        spurious = rejection() if result.converged else None
        retry = spurious is not None
        for shift in PRESSURE_CARRYING_RETRY_SHIFTS:
            if not retry or solver.timed_out:
                break
            new_walks += 1
            solver.continuation = schedule.shifted_start(shift)
            say(f"the orifice carries pressure: again from the case's own guess, continuation "
                f"from eps_hat = {solver.continuation.eps_hat[0]:.3g}")
            forms.restore(own_guess)
            forms.load_path = own_path
            result = result.then(solver.solve(on_iteration=on_iteration,
                                              on_stage=progress.on_stage,
                                              checkpoint_decades=checkpoint))
            spurious = rejection() if result.converged else None
            retry = not result.converged or spurious is not None   # failed or again: the next
        one_solve = linear_solve_time(solver) if result.converged else math.nan
        solution = WarmStart.of(case, forms, solver) if result.converged else None
    finally:
        solver.close()
    base = {"newton_iterations": result.total_iterations, "dofs": forms.dofs,
            "ranks": comm.size, "initial_guess_time_s": guess_time,
            "newton": newton_summary(result), "warm_start": warm,
            "new_walks_after_pressure_on_orifice": new_walks}
    if result.converged:
        base["linear_solve_time_s"] = one_solve
        base["cost_in_linear_solves"] = result.wall_time_s / one_solve
    if comm.rank == 0:
        _write_log(folder.path("newton_log.csv"), events)
    finite = all(comm.allreduce(bool(np.all(np.isfinite(f.x.array)))) for f in forms.unknowns)
    if not (result.converged and finite):
        opening_pressures, spurious = {}, None
    base["free_opening_pressure"] = opening_pressures
    if not result.converged or not finite or spurious:
        reached = result.stages[-1] if result.stages else None
        reason = spurious or (result.message if finite else "the solution holds NaN or Inf")
        summary = {"status": "failed", "reason": reason, **base,
                   "stage_reached": None if reached is None else
                   {"stage": reached.stage, "eps_hat": reached.eps_hat,
                    "snes_reason": reached.reason_text},
                   "diagnosis": failure_diagnosis(case, chute),
                   "wall_time_s": time.perf_counter() - start,
                   "parameters": case.model_dump(mode="json")}
        folder.fail(summary)
        raise SolveFailed(summary)
    inflow, outflow = mass_flows(forms, scene)
    summary: dict[str, Any] = {
        "status": "converged", "solver": "fem", **base,
        "mass_flow_rate": outflow, "mass_flow_in": inflow,
        "mass_balance_relative_error": abs(inflow - outflow) / max(abs(outflow), 1e-300),
        "outflow_solid_fraction": outflow_solid_fraction(forms, scene, outflow,
                                                         case.material.grain_density),
        "wall_normal_velocity_rms": _wall_velocity_normal(forms, scene),
        "pressure_min": comm.allreduce(float(forms.pressure.x.array.min(initial=math.inf)),
                                       op=MPI.MIN),
    }
    summary.update(well_posedness(forms, case.solver.quadrature_degree))
    if forms.multiplier is not None:
        summary["end_normal_stress"] = float(forms.multiplier.x.array[0])
    if exact_guess:
        summary["chute_vs_1d"] = _chute_check(case, chute, forms, comm)
    _write_results(case, forms, folder, comm)
    summary["wall_time_s"] = time.perf_counter() - start
    summary["parameters"] = case.model_dump(mode="json")
    folder.publish(summary if comm.rank == 0 else {})
    return summary, solution


def _write_results(case: Case, forms: GranularForms, folder: OutputFolder, comm: MPI.Comm) -> None:
    """solution.pvd with every named field at P2 nodes, and the profile CSVs."""
    scalar, vector = output_spaces(forms.mesh, 2)
    fields = [interpolate(forms.velocity, vector, "velocity"),
              interpolate(forms.pressure, scalar, "pressure")]
    fields += [interpolate(forms.derived[name], scalar, name) for name in OUTPUT_FIELDS]
    for f in fields:
        if not comm.allreduce(bool(np.all(np.isfinite(f.x.array)))):
            raise SolveFailed({"status": "failed", "reason": f"field {f.name} holds NaN or Inf"})
    if case.output.vtk:
        write_vtk(folder.path("solution.pvd"), fields)
    for line in case.output.profiles:
        pts = profile_points(line.start, line.end, line.points)
        values = sample(fields, pts, comm)
        columns = {"x": pts[:, 0], "y": pts[:, 1], "u_x": values[0][:, 0], "u_y": values[0][:, 1],
                   "pressure": values[1]}
        columns.update({name: v for name, v in zip(OUTPUT_FIELDS, values[2:], strict=True)})
        if comm.rank == 0:
            inside = np.isfinite(columns["pressure"])
            write_profile(folder.path(f"profile_{line.name}.csv"),
                          {k: v[inside] for k, v in columns.items()})
