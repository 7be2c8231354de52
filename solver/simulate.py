"""`granflow run`: a case solved by Newton with continuation, and its results written.

Order: mesh and boundary conditions (``solver.scenes``) -> forms (``solver.forms``) ->
initial guess (``solver.guess``) -> the plan of attempts (``solver.plan``) -> derived
quantities (``solver.quantities``) -> output (``solver.fields``, ``solver.output``).
Only rank 0 prints and writes the summary; every rank takes part in assembly, sampling
and VTK output. Every failure is written through ``OutputFolder.fail`` and raised as
``SolveFailed``.
"""

from __future__ import annotations

import solver.environment  # noqa: F401  (MPI before dolfinx)

import csv
import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from mpi4py import MPI

from solver.case import Case
from solver.fields import interpolate, output_spaces, sample, write_vtk
from solver.forms import FormOptions, GranularForms, build_problem
from solver.guess import initial_guess
from solver.newton import ContinuationSolver, EpsSchedule, SolveResult
from solver.output import OutputFolder, profile_points, write_profile
from solver.pipe_reference import SectionReference
from solver.plan import Attempt, PlanOutcome, WarmStart, first, plan, run_plan
from solver.progress import Progress
from solver.quantities import (
    RegularizationError,
    check_free_openings,
    chute_diagnosis,
    converged_summary,
    free_opening_pressures,
    mass_flows,
)
from solver.resources import check_resources
from solver.runs import chute_reference
from solver.scenes import (
    Scene,
    build_scene,
    free_top_floors,
    outlet_edge_floors,
    outlet_pressure_floor,
    shear_rate_resolution,
)
from solver.snes import IterationEvent, NewtonOptions

OUTPUT_FIELDS = ("solid_fraction", "inertial_number", "shear_rate", "viscosity", "friction",
                 "barker_gray", "ill_posed")


class SolveFailed(RuntimeError):
    """The run did not converge, or its solution is unusable (exit 3)."""

    def __init__(self, summary: dict[str, Any]) -> None:
        super().__init__(summary["reason"])
        self.summary = summary


@dataclass
class _Run:
    """What one run has built: scene, forms, solver, and the records of its solve."""

    case: Case
    scene: Scene
    forms: GranularForms
    solver: ContinuationSolver
    chute: SectionReference | None
    accurate_guess: bool            # the guess nearly solves the problem at the final eps
    guess_time_s: float
    events: list[IterationEvent] = field(default_factory=list)
    opening_pressures: dict[str, float] = field(default_factory=dict)   # of the last state
    regularization: RegularizationError | None = None   # the rate along the eps walk

    @property
    def rate_is_a_result(self) -> bool:
        """No flow rate is imposed: the discharge rate is what the run computes."""
        return self.scene.flow_rate is None

    def stop_when(self) -> Callable[[float], bool] | None:
        """The eps walk's early end: the rate's remaining change in eps below
        ``solver.accuracy`` (``RegularizationError``); None if no accuracy is asked or the
        rate is imposed."""
        accuracy = self.case.solver.accuracy
        if accuracy is None or not self.rate_is_a_result:
            return None

        def done(eps_hat: float) -> bool:
            history = self.regularization.history if self.regularization else []
            if not history or eps_hat > history[-1][0]:      # a new attempt's walk
                self.regularization = RegularizationError(accuracy)
            return self.regularization.add(eps_hat, mass_flows(self.forms, self.scene)[1])
        return done

    @property
    def fully_developed_chute(self) -> bool:
        return self.chute is not None and self.case.geometry.fully_developed


def run_case(case: Case, directory: Path, comm: MPI.Comm = MPI.COMM_WORLD,
             progress: Progress | None = None) -> dict[str, Any]:
    """Solve ``case`` and write its results into ``directory``; raise SolveFailed on failure."""
    return solve_case(case, directory, comm, progress)[0]


def solve_case(case: Case, directory: Path, comm: MPI.Comm = MPI.COMM_WORLD,
               progress: Progress | None = None, warm_start: WarmStart | None = None
               ) -> tuple[dict[str, Any], WarmStart]:
    """``run_case``, optionally started from a previous run's solution (``WarmStart``):
    the plan of ``solver.plan`` tries it first (or an accurate guess), then the case's own
    guess. Returns the summary and this run's solution (for the next run of a sweep).

    ``warm_start`` is not used (summary ``warm_start.skipped`` says why) by a fully
    developed chute, whose own guess, the regularised 1D solution, is better, nor across a
    change of geometry or mesh (``WarmStart.fits``)."""
    progress = progress or Progress()
    say = progress.on_message or (lambda text: None)
    start = time.perf_counter()
    resources = check_resources(case, comm)     # InvalidInput above mesh.max_cells
    folder = OutputFolder(directory, comm)
    folder.prepare()
    say(resources.describe(case.mesh.max_cells))
    run = _set_up(case, comm, progress, say)
    try:
        warm: dict[str, Any] = {"used": False}
        outcome = _solve(run, warm_start, warm, progress, say)
        converged = outcome.outcomes[-1] != "failed"
        one_solve = run.solver.snes.time_one_linear_solve() if converged else math.nan
        solution = WarmStart.of(case, run.forms, run.solver) if converged else None
    finally:
        run.solver.close()
    finite = all(comm.allreduce(bool(np.all(np.isfinite(f.x.array))))
                 for f in run.forms.unknowns)
    base = _solve_summary(run, outcome, warm, one_solve, converged and finite)
    if comm.rank == 0:
        _write_log(folder.path("newton_log.csv"), run.events)
    reason = None if outcome.accepted and finite else \
        "the solution holds NaN or Inf" if not finite else \
        outcome.rejection or outcome.result.message
    fields = _output_fields(run.forms) if reason is None else []
    reason = reason or _non_finite(fields, comm)
    if reason is not None:
        _fail(run, folder, base, outcome.result, reason, start)
    summary = {"status": "converged", "solver": "fem", **base,
               **converged_summary(case, run.forms, run.scene,
                                   run.chute if run.fully_developed_chute else None)}
    summary.update(_error_estimate(run, summary["mass_flow_rate"], one_solve, progress))
    _write_results(case, fields, folder, comm)
    if case.output.vtk and case.output.pictures:    # fields.png beside solution.pvd
        from postprocess.pictures import draw_staged  # matplotlib: only to draw
        say(draw_staged(folder.path("solution.pvd"), run.scene.half_domain, comm))
    summary["wall_time_s"] = time.perf_counter() - start
    summary["parameters"] = case.model_dump(mode="json")
    folder.publish(summary if comm.rank == 0 else {})
    return summary, solution


MESH_SAFETY = 3.0
"""Safety factor of a two-grid error estimate with an assumed order (Roache's grid
convergence index): the silo's rate converges at an observed order of 1.4 from the case
mesh on, but the coarser mesh of the pair is not in that range yet
(docs/silo/error_estimate.md)."""


def _error_estimate(run: _Run, rate: float, one_solve: float, progress: Progress
                    ) -> dict[str, Any]:
    """summary.json ``mass_flow_rate_error_estimate`` of a computed discharge rate: Roache's
    grid convergence index of the mesh pair h, 2h (both cell sizes x 2, walked to the same
    final eps), MESH_SAFETY |Q_h - Q_2h| / (2^p - 1) with the order p = 1 that the outlet's
    floor ~ h allows, plus the regularisation's remaining change (``RegularizationError``).
    Empty where the rate is imposed or ``solver.error_estimate`` is off; None with the
    reason if the coarse solve fails."""
    if not run.rate_is_a_result or not run.case.solver.error_estimate:
        return {}
    if progress.on_message:
        progress.on_message("error estimate: the same case on a mesh twice as coarse")
    data = run.case.model_dump(mode="json")
    data["mesh"].update(cell_size=2 * run.case.mesh.cell_size,
                        wall_cell_size=2 * run.case.mesh.wall_cell_size)
    eps_hat, eps_u_hat = run.forms.regularization       # the coarse walk ends where this did
    data["solver"].update(accuracy=None, error_estimate=False)
    data["solver"]["regularization"].update(shear_rate_eps=eps_hat, slip_eps=eps_u_hat)
    quiet = Progress(on_iteration=progress.on_iteration)     # the safe points, no stage lines
    coarse = _set_up(Case.model_validate(data), run.forms.mesh.comm, quiet, lambda text: None)
    try:
        outcome = _solve(coarse, None, {"used": False}, quiet, lambda text: None)
    finally:
        coarse.solver.close()
    regularization = run.regularization.remaining() if run.regularization else None
    info: dict[str, Any] = {"coarse_dofs": coarse.forms.dofs, "regularization": regularization,
                            "cost_in_linear_solves": outcome.result.wall_time_s / one_solve}
    if not outcome.accepted:
        info["reason"] = f"the coarse solve failed: {outcome.result.message}"
        return {"mass_flow_rate_error_estimate": None, "error_estimate": info}
    coarse_rate = mass_flows(coarse.forms, coarse.scene)[1]
    info.update(coarse_mass_flow_rate=coarse_rate, mesh=MESH_SAFETY * abs(rate - coarse_rate))
    return {"mass_flow_rate_error_estimate": info["mesh"] + (regularization or 0.0),
            "error_estimate": info}


def _set_up(case: Case, comm: MPI.Comm, progress: Progress, say) -> _Run:
    """Mesh, forms, guess and solver of ``case``."""
    chute = chute_reference(case) if case.geometry.kind == "chute" else None
    scene = build_scene(case, comm, chute)
    say(f"mesh: {scene.domain.num_cells()} cells; boundaries {sorted(scene.boundary_conditions)}")
    forms = build_forms(case, scene)
    guess_start = time.perf_counter()
    accurate = initial_guess(case, scene, forms, chute)
    guess_time = time.perf_counter() - guess_start
    say(f"dofs: {forms.dofs} on {comm.size} rank(s)")
    solver = ContinuationSolver(forms, NewtonOptions.from_solver(case.solver),
                                EpsSchedule.from_solver(case.solver))
    return _Run(case, scene, forms, solver, chute, accurate, guess_time)


def build_forms(case: Case, scene: Scene) -> GranularForms:
    """The forms of ``case`` on its scene, with the case's solver options, the scene's
    pressure floor (``solver.scenes.outlet_pressure_floor``, ``free_top_floors``,
    ``outlet_edge_floors``) and its shear rate's cell term (``shear_rate_resolution``)."""
    floor = outlet_pressure_floor(case, scene)
    layers = free_top_floors(case, scene, floor) + outlet_edge_floors(case, scene, floor)
    options = dataclasses.replace(FormOptions.from_solver(case.solver), pressure_floor_hat=floor,
                                  floor_layers=layers,
                                  shear_rate_resolution=shear_rate_resolution(case, scene))
    return build_problem(scene.domain, scene.grains, scene.boundary_conditions,
                         scene.flow_rate, options=options, axisymmetric=scene.axisymmetric)


def _shortcut(run: _Run, warm_start: WarmStart | None, warm: dict[str, Any], say
              ) -> Attempt | None:
    """The first attempt, if the run has a shortcut: a sweep's previous solution, or an
    accurate guess tried at the final eps (``solver.plan``)."""
    case, forms, solver = run.case, run.forms, run.solver
    if warm_start is not None and run.fully_developed_chute:
        warm["skipped"] = "the 1D guess is better"
    elif warm_start is not None and not warm_start.fits(case):
        warm["skipped"] = "geometry or mesh changed"
    elif warm_start is not None:
        def start() -> None:
            warm["covered_fraction"] = warm_start.apply(forms, forms.mesh.comm)
            forms.load_path = None
            warm["used"] = True
        return Attempt("shortcut", first, start,
                       {"start_at": warm_start.regularization, "stop_when": run.stop_when(),
                        "checkpoint_decades": case.solver.continuation.warm_start_decades},
                       announce=f"warm start from the previous solution at eps_hat = "
                                f"{warm_start.regularization[0]:.3g}")
    if run.accurate_guess:
        schedule = solver.schedule
        return Attempt("shortcut", first, solve={
            "start_at": schedule.point(schedule.decades),
            "max_iterations": case.solver.newton.direct_max_iterations,
            "checkpoint_decades": case.solver.continuation.warm_start_decades})
    return None


def _solve(run: _Run, warm_start: WarmStart | None, warm: dict[str, Any],
           progress: Progress, say) -> PlanOutcome:
    """Run the plan; the acceptance hook refuses states whose traction-free openings carry
    pressure (``solver.quantities.check_free_openings``)."""
    def on_iteration(event: IterationEvent) -> None:
        run.events.append(event)
        if progress.on_iteration:
            progress.on_iteration(event)

    def accept() -> str | None:
        run.opening_pressures = free_opening_pressures(run.forms, run.scene)
        return check_free_openings(run.case, run.opening_pressures, run.scene)
    shortcut = _shortcut(run, warm_start, warm, say)
    attempts = plan(run.case, run.forms, shortcut, run.fully_developed_chute, run.stop_when())
    outcome = run_plan(run.solver, attempts, accept, say, on_iteration=on_iteration,
                       on_stage=progress.on_stage)
    if shortcut is not None and warm.get("used"):
        warm["converged"] = outcome.outcomes[0] != "failed"
    return outcome


def _solve_summary(run: _Run, outcome: PlanOutcome, warm: dict[str, Any],
                   one_solve: float, usable: bool) -> dict[str, Any]:
    """summary.json keys of the solve itself, converged or not (``usable``: the last
    attempt converged to finite unknowns, accepted or rejected)."""
    result = outcome.result
    base = {"newton_iterations": result.total_iterations, "dofs": run.forms.dofs,
            "ranks": run.forms.mesh.comm.size, "initial_guess_time_s": run.guess_time_s,
            "attempts": len(outcome.labels), "newton": newton_summary(result),
            "warm_start": warm, "free_opening_pressure": run.opening_pressures if usable else {}}
    if run.regularization is not None:
        base["regularization"] = run.regularization.summary()
    if math.isfinite(one_solve):
        base["linear_solve_time_s"] = one_solve
        base["cost_in_linear_solves"] = result.wall_time_s / one_solve
    return base


def _fail(run: _Run, folder: OutputFolder, base: dict[str, Any], result: SolveResult,
          reason: str, start: float) -> None:
    """Write the failed summary (with the diagnosis) and raise SolveFailed."""
    reached = result.stages[-1] if result.stages else None
    summary = {"status": "failed", "reason": reason, **base,
               "stage_reached": None if reached is None else
               {"stage": reached.stage, "eps_hat": reached.eps_hat,
                "snes_reason": reached.reason_text},
               "diagnosis": chute_diagnosis(run.case, run.chute),
               "wall_time_s": time.perf_counter() - start,
               "parameters": run.case.model_dump(mode="json")}
    folder.fail(summary)
    raise SolveFailed(summary)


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


def _output_fields(forms: GranularForms) -> list:
    """Every named field at P2 nodes (velocity, pressure, OUTPUT_FIELDS)."""
    scalar, vector = output_spaces(forms.mesh, 2)
    fields = [interpolate(forms.velocity, vector, "velocity"),
              interpolate(forms.pressure, scalar, "pressure")]
    return fields + [interpolate(forms.derived[name], scalar, name) for name in OUTPUT_FIELDS]


def _non_finite(fields: list, comm: MPI.Comm) -> str | None:
    """Why the output fields cannot be written (a NaN or Inf), or None."""
    for f in fields:
        if not comm.allreduce(bool(np.all(np.isfinite(f.x.array)))):
            return f"field {f.name} holds NaN or Inf"
    return None


def _write_results(case: Case, fields: list, folder: OutputFolder, comm: MPI.Comm) -> None:
    """solution.pvd with every named field at P2 nodes, and the profile CSVs."""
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
