"""Newton (PETSc SNES) with continuation in the regularisation.

The model is regularised by eps (shear rate, |gamma_dot|_eps = sqrt(2D:D + eps^2)) and
eps_u (wall slip direction u_t / sqrt(|u_t|^2 + eps_u^2)). The plug creeps at a shear
rate of order eps, so accurate solutions need a small eps, where Newton's basin is
small. ``ContinuationSolver`` walks eps_hat and eps_u_hat together, log-linearly, from
large to small values (default: half a decade per step):

* each step starts from a secant predictor, linear in eps, through the last two
  converged states (optionally through the initial state as the eps = 0 limit);
* a failed step is undone (last converged state restored) and retried with half the
  step; an easy step (few iterations) doubles the next one, up to ``max_step``;
* if the very first solve fails, the start backs off to a larger eps;
* stages before the last are converged loosely (``intermediate_step_tolerance``);
* if the forms carry a ``LoadPath`` (``GranularForms.load_path``), the eps walk is done
  at its start (t = 0) down to the path's ``eps_hat`` (or the final eps if larger), t is
  walked to 1 there (same step control, secant predictor linear in t), and the eps walk
  then continues to its end at t = 1.

Every Newton solve is SNES newtonls with a line search (bt), LU by MUMPS or, with
``linear_solver="iterative"``, FGMRES preconditioned by a Schur-complement fieldsplit
(velocity | pressure and the flow-rate multiplier, ``ITERATIVE_OPTIONS``, built from
``GranularForms.preconditioner``); the
convergence test is ours (see ``NewtonOptions``). Each problem has its own PETSc
options prefix, cleaned up by ``close()``.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import dolfinx.fem.petsc
import numpy as np
from petsc4py import PETSc

from solver.forms import GranularForms

SNES_REASONS = {
    2: "converged: residual below atol", 3: "converged: residual below rtol",
    4: "converged: scaled Newton update negligible (step tolerance or round-off floor)",
    5: "converged: iteration count",
    -1: "diverged: function domain", -2: "diverged: too many function evaluations",
    -3: "diverged: linear solve failed", -4: "diverged: residual is NaN or Inf",
    -5: "diverged: maximum iterations", -6: "diverged: line search failed",
    -7: "diverged: inner solve", -8: "diverged: local minimum",
    -9: "diverged: residual grew (dtol)",
    -10: "diverged: Jacobian domain", -11: "diverged: trust region delta",
}

_prefix_counter = itertools.count()

DIRECT_OPTIONS: dict[str, object] = {"ksp_type": "preonly", "pc_type": "lu",
                                     "pc_factor_mat_solver_type": "mumps"}
# Krylov recipe for large problems (docs/iterative-solver.md): FGMRES on the whole Jacobian,
# preconditioned by the full Schur factorisation of [[A_uu, A_up], [A_pu, A_pp]] with the
# split "u" (velocity) | "p" (pressure and, on fully developed chutes, the end-stress
# multiplier). The blocks are the Jacobian's (diag/off_diag_use_amat); the inner solves are
# built from the preconditioning matrix ``GranularForms.preconditioner``: A_uu with the
# secant wall friction by one algebraic-multigrid cycle (Richardson/SOR smoothing, rigid-body near
# null space), the Schur complement by its 11 block ("a11"), A_pp plus the 1/(2 eta)-weighted
# pressure mass matrix, factorised (it has a ninth of the dofs).
ITERATIVE_OPTIONS: dict[str, object] = {
    "ksp_type": "fgmres", "ksp_rtol": 1e-8, "ksp_atol": 1e-14, "ksp_max_it": 400,
    "ksp_gmres_restart": 200,
    "pc_type": "fieldsplit", "pc_fieldsplit_type": "schur",
    "pc_fieldsplit_schur_fact_type": "full", "pc_fieldsplit_schur_precondition": "a11",
    "pc_fieldsplit_diag_use_amat": True, "pc_fieldsplit_off_diag_use_amat": True,
    "fieldsplit_u_ksp_type": "preonly", "fieldsplit_u_pc_type": "gamg",
    "fieldsplit_u_pc_gamg_threshold": 0.02, "fieldsplit_u_mg_levels_ksp_type": "richardson",
    "fieldsplit_u_mg_levels_pc_type": "sor",
    "fieldsplit_p_ksp_type": "preonly", "fieldsplit_p_pc_type": "lu",
    "fieldsplit_p_pc_factor_mat_solver_type": "mumps",
}


@dataclass(slots=True)
class NewtonOptions:
    """One Newton solve: SNES newtonls + line search, KSP preonly + LU (MUMPS).

    Convergence: the dimensionless residual of ``solver.forms`` (blocks scaled by
    rho_p g d^2 and rho_p sqrt(g d) d) below atol or below rtol times the first one; or,
    once the residual is below step_test_residual, a Newton update that changes no
    unknown by more than step_tolerance times its scale (sqrt(g d) for u, rho_p g d for
    p and lambda), or by less than floor_tolerance when the residual no longer drops by
    5x per iteration (the round-off floor). The update tests are needed: at small eps
    the residual stalls at a round-off floor that grows like 1/eps (the plug viscosity ~ p mu_s / eps multiplies
    round-off in D(u): 1e-9 at eps_hat = 1e-3, 7e-7 at 1e-6 on the chute) and so does the
    update's (1e-10 and 2e-7), while Newton converges quadratically down to them; after
    an update below step_tolerance the iterate is exact to O(step^2). step_test_residual
    keeps a damped step far from the solution from passing the update tests, and the
    line search refuses steps below min_lambda times the Newton step.
    """

    line_search: str = "bt"          # bt | l2 | basic | cp
    max_iterations: int = 25
    atol: float = 1e-9
    rtol: float = 1e-12
    step_tolerance: float = 1e-7
    intermediate_step_tolerance: float = 1e-4   # on continuation stages before the last
    floor_tolerance: float = 1e-5
    step_test_residual: float = 1e-4
    min_lambda: float = 1e-6
    mumps_workspace_percent: int = 100
    linear_solver: str = "mumps"     # mumps (LU) | iterative (ITERATIVE_OPTIONS)
    extra_options: dict[str, object] = field(default_factory=dict)

    def petsc_options(self) -> dict[str, object]:
        linear = ITERATIVE_OPTIONS if self.linear_solver == "iterative" else DIRECT_OPTIONS
        return {"snes_type": "newtonls", "snes_linesearch_type": self.line_search,
                "snes_linesearch_minlambda": self.min_lambda,
                "snes_max_it": self.max_iterations, "snes_atol": self.atol,
                "snes_rtol": self.rtol, **linear,
                "mat_mumps_icntl_14": self.mumps_workspace_percent,
                **self.extra_options}


@dataclass(slots=True)
class Continuation:
    """Schedule of the regularisation, walked from (start) to (end) log-linearly.

    eps_hat = eps / sqrt(|g|/d), eps_u_hat = eps_u / sqrt(|g| d). Positions and steps are
    measured in decades of the longer of the two walks; eps_u_hat moves in proportion.
    If the very first solve fails, the start backs off by ``backoff`` decades (larger
    eps), at most ``max_backoff`` decades.
    """

    eps_hat: tuple[float, float] = (1e-2, 1e-6)
    eps_u_hat: tuple[float, float] = (1e-2, 1e-5)
    first_step: float = 0.5          # decades
    max_step: float = 0.5
    min_step: float = 1.0 / 32
    grow: float = 2.0
    shrink: float = 0.5
    easy_iterations: int = 6         # a step with at most this many iterations grows the next
    backoff: float = 1.0
    max_backoff: float = 2.0
    max_stages: int = 40
    time_limit_s: float = math.inf   # wall time of the whole walk; checked every iteration
    predictor: bool = True           # secant predictor, linear in eps (see ContinuationSolver)

    @property
    def decades(self) -> float:
        return max(abs(math.log10(self.eps_hat[1] / self.eps_hat[0])),
                   abs(math.log10(self.eps_u_hat[1] / self.eps_u_hat[0])))

    def point(self, position: float) -> tuple[float, float]:
        """(eps_hat, eps_u_hat) after ``position`` decades (negative: above the start)."""
        total = self.decades

        def walk(pair: tuple[float, float]) -> float:
            start, end = pair
            if total == 0:
                return start * 10.0 ** (-position)
            return start * (end / start) ** (position / total)
        return walk(self.eps_hat), walk(self.eps_u_hat)

    def shifted_start(self, decades: float) -> Continuation:
        """This schedule with both eps starting ``decades`` lower (negative: higher)."""
        factor = 10.0 ** -decades
        return dataclasses.replace(self, eps_hat=(self.eps_hat[0] * factor, self.eps_hat[1]),
                                   eps_u_hat=(self.eps_u_hat[0] * factor, self.eps_u_hat[1]))

    def leading(self, position: float) -> float:
        """The parameter the secant predictor is linear in: eps_hat, or eps_u_hat if fixed."""
        eps_hat, eps_u_hat = self.point(position)
        return eps_hat if self.eps_hat[0] != self.eps_hat[1] else eps_u_hat


@dataclass(slots=True)
class IterationEvent:
    """One Newton iterate, as reported to the progress callback."""

    stage: int
    eps_hat: float
    eps_u_hat: float
    iteration: int
    residual_norm: float


@dataclass(slots=True)
class StageRecord:
    """One Newton solve at a fixed regularisation (failed attempts are kept too)."""

    stage: int
    eps_hat: float
    eps_u_hat: float
    converged: bool
    reason: int
    iterations: int
    residual_norm: float
    load: float | None = None   # position t in [0, 1] of the load path (None: eps walk)
    linear_iterations: list[int] = field(default_factory=list)   # KSP iterations per Newton step

    @property
    def reason_text(self) -> str:
        return SNES_REASONS.get(self.reason, f"SNES reason {self.reason}")


@dataclass(slots=True)
class SolveResult:
    """Outcome of a continuation run."""

    converged: bool
    final_eps_hat: float
    final_eps_u_hat: float
    stages: list[StageRecord]
    total_iterations: int
    jacobian_assemblies: int
    linear_solves: int
    residual_evaluations: int
    wall_time_s: float
    failure_reason: int | None = None   # SNES reason of the last failed solve, if any
    message: str = ""

    @property
    def stages_converged(self) -> int:
        return sum(s.converged for s in self.stages)

    @property
    def stage_reached(self) -> int:
        """Index of the last converged stage (-1: none)."""
        return max((s.stage for s in self.stages if s.converged), default=-1)

    @property
    def iterations_per_stage(self) -> list[int]:
        return [s.iterations for s in self.stages]

    def then(self, later: SolveResult) -> SolveResult:
        """This attempt followed by ``later`` (e.g. a failed warm start, then the walk):
        the outcome of ``later``, the work of both."""
        offset = len(self.stages)
        stages = self.stages + [dataclasses.replace(s, stage=s.stage + offset)
                                for s in later.stages]
        return dataclasses.replace(
            later, stages=stages, total_iterations=self.total_iterations + later.total_iterations,
            jacobian_assemblies=self.jacobian_assemblies + later.jacobian_assemblies,
            linear_solves=self.linear_solves + later.linear_solves,
            residual_evaluations=self.residual_evaluations + later.residual_evaluations,
            wall_time_s=self.wall_time_s + later.wall_time_s,
            failure_reason=(self.failure_reason if later.failure_reason is None
                            else later.failure_reason))


class ContinuationSolver:
    """Owns the NonlinearProblem (and its unique PETSc prefix) of a GranularForms.

    Predictor: the plug creeps at a shear rate proportional to eps, so the solution
    depends on eps almost linearly; each continuation step starts from the secant
    extrapolation (linear in eps) of the last two converged states instead of the last
    one. Without it the old creep, far too fast for the new eps, sits on the flat part
    of the regularised stress and Newton crawls with a damped line search.
    """

    def __init__(self, forms: GranularForms, newton: NewtonOptions | None = None,
                 continuation: Continuation | None = None) -> None:
        self.forms = forms
        self.newton = newton or NewtonOptions()
        self.continuation = continuation or Continuation()
        self.prefix = f"granflow_{next(_prefix_counter)}_"
        iterative = self.newton.linear_solver == "iterative"
        self.problem = dolfinx.fem.petsc.NonlinearProblem(
            forms.residual, forms.unknowns, bcs=forms.bcs, kind="mpi",
            P=forms.preconditioner if iterative else None,
            petsc_options_prefix=self.prefix, petsc_options=self.newton.petsc_options())
        self._near_null: list[PETSc.Vec] = []
        if self.newton.petsc_options().get("pc_type") == "fieldsplit":
            self._split_fields()
        self.jacobian_assemblies = 0
        self._linear_iterations: list[int] = []
        self._wrap_jacobian()
        self._weights = self._unknown_weights()
        self._work = self._weights.duplicate()
        self._first_norm = self._last_norm = 0.0
        self._final = True
        self._deadline, self._timed_out = math.inf, False
        self._max_iterations = self.newton.max_iterations
        self.checkpoint: tuple[float, float, list] | None = None
        self._checkpoint_from: float | None = None
        self.problem.solver.setConvergenceTest(self._converged)
        self._on_iteration: Callable[[IterationEvent], None] | None = None
        self._current: tuple[int, float, float] = (0, *forms.regularization)
        self.problem.solver.setMonitor(self._monitor)

    def _wrap_jacobian(self) -> None:
        """Count Jacobian assemblies (= LU factorisations with ksp preonly + lu)."""
        snes = self.problem.solver
        J, P, (assemble, args, kargs) = snes.getJacobian()
        self._jacobian = (assemble, J, P, args, kargs)

        def counted(snes_, x, J_, P_, *a, **k):
            self.jacobian_assemblies += 1
            return assemble(snes_, x, J_, P_, *a, **k)
        snes.setJacobian(counted, J, P, args=args, kargs=kargs)

    def _split_fields(self) -> None:
        """Name the fields of the monolithic ("mpi") Jacobian for PCFIELDSPLIT: "u" the
        velocity dofs, "p" the rest (pressure, multiplier). Each rank owns a contiguous
        range [u, p, lambda] of the vector (dolfinx block layout). The velocity field carries
        the rigid-body modes as its near null space (for GAMG). dolfinx removes the
        options it was given once the SNES has read them; the fieldsplit sub-solvers read
        theirs later, at their set-up, so they are put back under this prefix (``close()``
        removes them)."""
        x = self.problem.x
        start = x.getOwnershipRange()[0]
        offsets = x.getAttr("_blocks")[0]
        u_is = PETSc.IS().createStride(offsets[1] - offsets[0], start + offsets[0], 1,
                                       comm=x.comm)
        p_is = PETSc.IS().createStride(offsets[-1] - offsets[1], start + offsets[1], 1,
                                       comm=x.comm)
        self._near_null = self._rigid_body_modes(u_is.getLocalSize(), u_is.getSize())
        u_is.compose("nearnullspace", PETSc.NullSpace().create(vectors=self._near_null,
                                                               comm=x.comm))
        options = PETSc.Options()
        for key, value in self.newton.petsc_options().items():
            options[f"{self.prefix}{key}"] = value
        pc = self.problem.solver.getKSP().getPC()
        pc.setFieldSplitIS(("u", u_is), ("p", p_is))
        self.problem.solver.setFromOptions()

    def _rigid_body_modes(self, local: int, size: int) -> list[PETSc.Vec]:
        """Orthonormal translations and rotation of the velocity's owned dofs (x, y
        interleaved, as in the "u" split)."""
        V = self.forms.velocity.function_space
        xy = V.tabulate_dof_coordinates()[:V.dofmap.index_map.size_local, :2]
        modes = [np.column_stack([np.ones(len(xy)), np.zeros(len(xy))]),
                 np.column_stack([np.zeros(len(xy)), np.ones(len(xy))]),
                 np.column_stack([-xy[:, 1], xy[:, 0]])]
        vectors = []
        for mode in modes:
            vec = PETSc.Vec().createMPI((local, size), comm=V.mesh.comm)
            vec.setArray(mode.ravel())
            for other in vectors:
                vec.axpy(-vec.dot(other), other)
            vec.normalize()
            vectors.append(vec)
        return vectors

    def _unknown_weights(self) -> PETSc.Vec:
        """1/scale of each unknown, laid out like the SNES solution vector."""
        weights = []
        for f, scale in zip(self.forms.unknowns, self.forms.unknown_scales(), strict=True):
            w = dolfinx.fem.Function(f.function_space)
            w.x.array[:] = 1.0 / scale
            weights.append(w)
        vec = self.problem.x.duplicate()
        dolfinx.fem.petsc.assign(weights, vec)
        return vec

    def _converged(self, snes: PETSc.SNES, iteration: int, norms: tuple[float, float, float]
                   ) -> int:
        """Residual tests, then the scaled update test (see NewtonOptions)."""
        _, _, residual_norm = norms
        options = self.newton
        if not math.isfinite(residual_norm):
            return PETSc.SNES.ConvergedReason.DIVERGED_FUNCTION_NANORINF
        if time.perf_counter() > self._deadline:
            self._timed_out = True
            return PETSc.SNES.ConvergedReason.DIVERGED_MAX_IT
        if iteration == 0:
            self._first_norm = self._last_norm = residual_norm
            return (PETSc.SNES.ConvergedReason.CONVERGED_FNORM_ABS
                    if residual_norm <= options.atol else PETSc.SNES.ConvergedReason.ITERATING)
        if residual_norm <= options.atol:
            return PETSc.SNES.ConvergedReason.CONVERGED_FNORM_ABS
        if residual_norm <= options.rtol * self._first_norm:
            return PETSc.SNES.ConvergedReason.CONVERGED_FNORM_RELATIVE
        self._work.pointwiseMult(snes.getSolutionUpdate(), self._weights)
        update = self._work.norm(PETSc.NormType.NORM_INFINITY)
        stalled = residual_norm > 0.2 * self._last_norm    # far from quadratic decrease
        self._last_norm = residual_norm
        tolerance = options.step_tolerance if self._final else options.intermediate_step_tolerance
        if residual_norm <= options.step_test_residual and (
                update <= tolerance
                or (stalled and update <= options.floor_tolerance)):
            return PETSc.SNES.ConvergedReason.CONVERGED_SNORM_RELATIVE
        if iteration >= self._max_iterations:
            return PETSc.SNES.ConvergedReason.DIVERGED_MAX_IT
        return PETSc.SNES.ConvergedReason.ITERATING

    @property
    def timed_out(self) -> bool:
        """The last ``solve`` stopped at its time limit (no fall-back should follow)."""
        return self._timed_out

    def _monitor(self, snes: PETSc.SNES, iteration: int, residual_norm: float) -> None:
        if iteration > 0:
            self._linear_iterations.append(snes.getKSP().getIterationNumber())
        if self._on_iteration is not None:
            stage, eps_hat, eps_u_hat = self._current
            self._on_iteration(IterationEvent(stage, eps_hat, eps_u_hat, iteration,
                                              float(residual_norm)))

    def solve_once(self, stage: int = 0) -> StageRecord:
        """One Newton solve at the forms' current regularisation, from the current state."""
        eps_hat, eps_u_hat = self.forms.regularization
        self._current = (stage, eps_hat, eps_u_hat)
        snes = self.problem.solver
        self._linear_iterations = []
        self.problem.solve()
        reason = snes.getConvergedReason()
        norm = float(snes.getFunctionNorm())
        if reason == PETSc.SNES.ConvergedReason.CONVERGED_SNORM_RELATIVE and not (
                norm <= self.newton.step_test_residual):
            # newtonls's own step test (snes_stol) fired on a negligible step from a state
            # that does not solve the problem (a singular Jacobian): not a convergence
            reason = PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH
        return StageRecord(stage, eps_hat, eps_u_hat, reason > 0, reason,
                           snes.getIterationNumber(), norm,
                           linear_iterations=list(self._linear_iterations))

    def solve(self, on_iteration: Callable[[IterationEvent], None] | None = None,
              on_stage: Callable[[StageRecord], None] | None = None,
              initial_state_is_limit: bool = False,
              start_at: tuple[float, float] | None = None,
              checkpoint_decades: float | None = None,
              max_iterations: int | None = None) -> SolveResult:
        """Walk the continuation schedule from the current state of the unknowns.

        initial_state_is_limit: the current state solves the unregularised (eps = 0)
        problem, e.g. an interpolated exact 1D solution; it then anchors the secant
        predictor of the first continuation step.
        start_at: (eps_hat, eps_u_hat) where the walk starts instead, without back-off,
        for a state that nearly solves the problem there (a sweep's previous solution at
        the same eps); the caller falls back to the full walk if it fails.
        checkpoint_decades: keep, as ``self.checkpoint`` = (eps_hat, eps_u_hat, state),
        the first converged state at most this many decades above the end of the last
        eps walk (at the full load): where the next run of a sweep starts (``start_at``).
        max_iterations: Newton iterations per stage in this walk, if fewer than
        NewtonOptions' (an attempt from a guess that should converge quickly or not at all).
        """
        self._on_iteration = on_iteration
        self.checkpoint = None
        schedule = self.continuation
        if start_at is not None:
            schedule = dataclasses.replace(schedule, eps_hat=(start_at[0], schedule.eps_hat[1]),
                                           eps_u_hat=(start_at[1], schedule.eps_u_hat[1]),
                                           max_backoff=0.0)
        start = time.perf_counter()
        self._deadline, self._timed_out = start + schedule.time_limit_s, False
        self._max_iterations = min(max_iterations or self.newton.max_iterations,
                                   self.newton.max_iterations)
        jacobians_before = self.jacobian_assemblies
        stages: list[StageRecord] = []
        load_path = self.forms.load_path
        walks = [schedule]
        if load_path is not None:
            load_path.set(0.0)
            walks = self._split_for_load(schedule, load_path)
        counts = [0, 0]
        self._checkpoint_from = None if checkpoint_decades is None or load_path is not None \
            else walks[0].decades - checkpoint_decades
        target_reached, message, last_failure = self._walk_eps(
            walks[0], stages, on_stage, initial_state_is_limit, counts)
        if target_reached and load_path is not None:
            target_reached, message, failure = self._walk_load(load_path, stages, on_stage,
                                                               counts)
            last_failure = failure if failure is not None else last_failure
            if target_reached and len(walks) == 2:
                self._checkpoint_from = None if checkpoint_decades is None \
                    else walks[1].decades - checkpoint_decades
                target_reached, message, failure = self._walk_eps(
                    walks[1], stages, on_stage, False, counts)
                last_failure = failure if failure is not None else last_failure
        linear_solves, residual_evaluations = counts
        eps_hat, eps_u_hat = self.forms.regularization
        return SolveResult(
            converged=target_reached, final_eps_hat=eps_hat, final_eps_u_hat=eps_u_hat,
            stages=stages, total_iterations=sum(s.iterations for s in stages),
            jacobian_assemblies=self.jacobian_assemblies - jacobians_before,
            linear_solves=linear_solves, residual_evaluations=residual_evaluations,
            wall_time_s=time.perf_counter() - start, failure_reason=last_failure,
            message=message)

    def _walk_eps(self, schedule: Continuation, stages: list[StageRecord],
                  on_stage: Callable[[StageRecord], None] | None,
                  initial_state_is_limit: bool, counts: list[int]
                  ) -> tuple[bool, str, int | None]:
        """Walk the regularisation along ``schedule`` (stages numbered after ``stages``);
        returns (target reached, message, SNES reason of the last failure)."""
        snes = self.problem.solver
        first_stage = len(stages)
        decades = schedule.decades
        position: float | None = None          # decades walked at the last converged state
        trial, step = 0.0, schedule.first_step
        last_failure: int | None = None
        message = f"stopped after {schedule.max_stages} stages"
        target_reached = False
        history: list[tuple[float, list]] = []  # (leading parameter, state) of the last two
        if initial_state_is_limit:
            history.append((0.0, self.forms.state()))
        for stage in range(first_stage, first_stage + schedule.max_stages):
            saved = self.forms.state()
            self.forms.set_regularization(*schedule.point(trial))
            self._final = trial >= decades
            if schedule.predictor and len(history) == 2:
                self._extrapolate(history, schedule.leading(trial))
            record = self.solve_once(stage)
            counts[0] += snes.getLinearSolveIterations()
            counts[1] += snes.getFunctionEvaluations()
            stages.append(record)
            if on_stage is not None:
                on_stage(record)
            if record.converged:
                if position is not None and record.iterations <= schedule.easy_iterations:
                    step = min(step * schedule.grow, schedule.max_step)
                position = trial
                history = [*history[-1:], (schedule.leading(trial), self.forms.state())]
                if self.checkpoint is None and self._checkpoint_from is not None \
                        and position >= self._checkpoint_from:
                    self.checkpoint = (*schedule.point(position), history[-1][1])
                if position >= decades:
                    target_reached, message = True, "converged"
                    break
                trial = min(decades, position + step)
                continue
            last_failure = record.reason
            self.forms.restore(saved)
            if self._timed_out:
                message = (f"time limit of {schedule.time_limit_s:.0f} s reached at eps_hat = "
                           f"{schedule.point(trial)[0]:.3g}")
                break
            if position is None:                 # nothing converged yet: larger eps
                history = history[:1] if initial_state_is_limit else []
                trial -= schedule.backoff
                if trial < -schedule.max_backoff:
                    message = (f"no convergence from the initial state up to eps_hat = "
                               f"{schedule.point(trial + schedule.backoff)[0]:.3g} "
                               f"({record.reason_text})")
                    break
                continue
            step = min(step, decades - position) * schedule.shrink
            if step < schedule.min_step:
                message = (f"continuation step below {schedule.min_step:.3g} decades at "
                           f"eps_hat = {schedule.point(position)[0]:.3g} ({record.reason_text})")
                break
            trial = min(decades, position + step)
        if not target_reached and len(stages) > first_stage and not stages[-1].converged \
                and stages[-1].reason_text not in message:
            message += f" (last stage: {stages[-1].reason_text})"
        if position is not None:
            self.forms.set_regularization(*schedule.point(position))
        return target_reached, message, last_failure

    def _split_for_load(self, schedule: Continuation, path) -> list[Continuation]:
        """The eps walk cut where eps_hat reaches ``path.eps_hat`` (the load is walked there):
        a single stage at the start if ``path.eps_hat`` is not below it, the whole walk
        (load walked at its end) if ``path.eps_hat`` is None or below the final eps."""
        e0, e1 = schedule.eps_hat
        if path.eps_hat is not None and path.eps_hat >= e0:     # load first, at the start eps
            u0 = schedule.eps_u_hat[0]
            return [dataclasses.replace(schedule, eps_hat=(e0, e0), eps_u_hat=(u0, u0)),
                    dataclasses.replace(schedule, max_backoff=0.0)]
        if path.eps_hat is None or not e1 < path.eps_hat < e0:
            return [schedule]
        position = schedule.decades * math.log10(e0 / path.eps_hat) / math.log10(e0 / e1)
        eps_hat, eps_u_hat = schedule.point(position)
        first = dataclasses.replace(schedule, eps_hat=(e0, eps_hat),
                                    eps_u_hat=(schedule.eps_u_hat[0], eps_u_hat))
        second = dataclasses.replace(schedule, eps_hat=(eps_hat, e1),
                                     eps_u_hat=(eps_u_hat, schedule.eps_u_hat[1]),
                                     max_backoff=0.0)
        return [first, second]

    def _walk_load(self, path, stages: list[StageRecord],
                   on_stage: Callable[[StageRecord], None] | None, counts: list[int]
                   ) -> tuple[bool, str, int | None]:
        """Walk the load path t = 0 -> 1 at the current regularisation (stages numbered
        after ``stages``)."""
        snes = self.problem.solver
        schedule = self.continuation
        first_stage = len(stages)
        t, step = 0.0, path.first_step
        history: list[tuple[float, list]] = [(0.0, self.forms.state())]
        failure: int | None = None
        for k in range(path.max_stages):
            trial = min(1.0, t + step)
            saved = self.forms.state()
            path.set(trial)
            self._final = trial >= 1.0
            if schedule.predictor and len(history) == 2:
                self._extrapolate(history, trial)
            record = self.solve_once(first_stage + k)
            record.load = trial
            counts[0] += snes.getLinearSolveIterations()
            counts[1] += snes.getFunctionEvaluations()
            stages.append(record)
            if on_stage is not None:
                on_stage(record)
            if record.converged:
                if record.iterations <= schedule.easy_iterations:
                    step = min(step * schedule.grow, path.max_step)
                t = trial
                history = [*history[-1:], (t, self.forms.state())]
                if t >= 1.0:
                    return True, "converged", failure
                continue
            failure = record.reason
            self.forms.restore(saved)
            path.set(t)
            if self._timed_out:
                return False, (f"time limit of {schedule.time_limit_s:.0f} s reached on the "
                               f"{path.label} path at {path.values(t)}"), failure
            step = min(step, 1.0 - t) * schedule.shrink
            if step < path.min_step:
                return False, (f"{path.label} continuation step below {path.min_step:.3g} at "
                               f"{path.label} = {path.values(t)} ({record.reason_text})"), failure
        return False, f"{path.label} path: stopped after {path.max_stages} stages", failure

    def _extrapolate(self, history: list[tuple[float, list]], target: float) -> None:
        """Secant predictor: state at ``target`` from the last two converged states."""
        (e1, x1), (e2, x2) = history
        if e1 == e2:
            return
        weight = (target - e2) / (e2 - e1)
        self.forms.restore([b + weight * (b - a) for a, b in zip(x1, x2, strict=True)])

    def close(self) -> None:
        """Destroy the PETSc objects and remove any option left under this prefix."""
        options = PETSc.Options()
        for key in list(options.getAll()):
            if key.startswith(self.prefix):
                options.delValue(key)
        snes = self.problem.solver           # drop the callbacks that hold on to self
        assemble, J, P, args, kargs = self._jacobian
        snes.setJacobian(assemble, J, P, args=args, kargs=kargs)
        snes.setConvergenceTest("default")
        snes.cancelMonitor()
        for vec in (self._weights, self._work, *self._near_null):
            vec.destroy()
        del self.problem, self._jacobian

    def __enter__(self) -> ContinuationSolver:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
