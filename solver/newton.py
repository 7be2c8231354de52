"""Newton with continuation in the regularisation (and in loads, if the forms carry a path).

The model is regularised by eps (shear rate) and eps_u (wall slip direction,
``solver.regularization``). The plug creeps at a shear rate of order eps, so accurate
solutions need a small eps, where Newton's basin is small. ``ContinuationSolver`` walks
eps_hat and eps_u_hat together, log-linearly, from large to small values
(``EpsSchedule``), each stage one Newton solve (``solver.snes.SnesProblem``) and the
steps controlled by ``solver.continuation.walk``.

The predictor of that walk is linear in eps: the plug creeps at a shear rate
proportional to eps, so the solution depends on eps almost linearly. Without it the old
creep, far too fast for the new eps, sits on the flat part of the regularised stress and
Newton crawls with a damped line search.

If the forms carry a ``LoadPath`` (``GranularForms.load_path``), the eps walk is done at
its start (t = 0) down to the path's ``eps_hat`` (or the final eps if larger), t is walked
to 1 there by the same controller (predictor linear in t), and the eps walk then
continues to its end at t = 1. Stages before the last are converged loosely
(``NewtonOptions.intermediate_step_tolerance``).
"""

from __future__ import annotations

import solver.environment  # noqa: F401  (MPI before dolfinx)

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from solver.conditions import LoadPath
from solver.continuation import StepPolicy, WalkOutcome, walk
from solver.forms import GranularForms
from solver.snes import IterationEvent, NewtonOptions, SnesProblem, StageRecord

if TYPE_CHECKING:
    from solver.case import SolverOptions


@dataclass(frozen=True, slots=True)
class EpsSchedule:
    """The regularisation walk from (start) to (end), log-linearly.

    eps_hat = eps / sqrt(|g|/d), eps_u_hat = eps_u / sqrt(|g| d). Positions and steps are
    measured in decades of the longer of the two walks; eps_u_hat moves in proportion.
    ``policy`` controls the steps (``solver.continuation``); the keys and defaults are the
    case schema's ``solver.continuation`` and ``solver.regularization`` (``from_solver``).
    """

    eps_hat: tuple[float, float]
    eps_u_hat: tuple[float, float]
    policy: StepPolicy

    @classmethod
    def from_solver(cls, s: SolverOptions) -> EpsSchedule:
        c, r = s.continuation, s.regularization
        policy = StepPolicy(first_step=c.step_decades, max_step=c.step_decades,
                            min_step=c.min_step_decades, grow=c.grow, shrink=c.shrink,
                            easy_iterations=c.easy_iterations, backoff=c.backoff_decades,
                            max_backoff=c.max_backoff_decades, max_stages=c.max_stages,
                            predictor=c.predictor, time_limit_s=s.time_limit_s)
        return cls((c.start, r.shear_rate_eps), (c.start, r.slip_eps), policy)

    @property
    def decades(self) -> float:
        return max(abs(math.log10(self.eps_hat[1] / self.eps_hat[0])),
                   abs(math.log10(self.eps_u_hat[1] / self.eps_u_hat[0])))

    def point(self, position: float) -> tuple[float, float]:
        """(eps_hat, eps_u_hat) after ``position`` decades (negative: above the start)."""
        total = self.decades

        def along(pair: tuple[float, float]) -> float:
            start, end = pair
            if total == 0:
                return start * 10.0 ** (-position)
            return start * (end / start) ** (position / total)
        return along(self.eps_hat), along(self.eps_u_hat)

    def leading(self, position: float) -> float:
        """The parameter the secant predictor is linear in: eps_hat, or eps_u_hat if fixed."""
        eps_hat, eps_u_hat = self.point(position)
        return eps_hat if self.eps_hat[0] != self.eps_hat[1] else eps_u_hat

    def starting_at(self, eps_hat: float, eps_u_hat: float) -> EpsSchedule:
        """This walk from (eps_hat, eps_u_hat) to the same end, without back-off."""
        return dataclasses.replace(self, eps_hat=(eps_hat, self.eps_hat[1]),
                                   eps_u_hat=(eps_u_hat, self.eps_u_hat[1]),
                                   policy=dataclasses.replace(self.policy, max_backoff=0.0))

    def shifted_start(self, decades: float) -> EpsSchedule:
        """This schedule with both eps starting ``decades`` lower (negative: higher)."""
        factor = 10.0 ** -decades
        return dataclasses.replace(self, eps_hat=(self.eps_hat[0] * factor, self.eps_hat[1]),
                                   eps_u_hat=(self.eps_u_hat[0] * factor, self.eps_u_hat[1]))

    def split_at(self, eps_hat: float) -> tuple[EpsSchedule, EpsSchedule]:
        """The walk cut where eps_hat is reached (strictly between its ends)."""
        e0, e1 = self.eps_hat
        position = self.decades * math.log10(e0 / eps_hat) / math.log10(e0 / e1)
        middle = self.point(position)
        first = dataclasses.replace(self, eps_hat=(e0, middle[0]),
                                    eps_u_hat=(self.eps_u_hat[0], middle[1]))
        second = dataclasses.replace(self, eps_hat=(middle[0], e1),
                                     eps_u_hat=(middle[1], self.eps_u_hat[1]),
                                     policy=dataclasses.replace(self.policy, max_backoff=0.0))
        return first, second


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


class _EpsParameter:
    """Positions in decades along an ``EpsSchedule`` (``solver.continuation.Parameter``)."""

    step_unit = " decades"

    def __init__(self, forms: GranularForms, schedule: EpsSchedule) -> None:
        self.forms, self.schedule, self.end = forms, schedule, schedule.decades

    def move_to(self, position: float) -> None:
        self.forms.set_regularization(*self.schedule.point(position))

    def coordinate(self, position: float) -> float:
        return self.schedule.leading(position)

    def describe(self, position: float) -> str:
        return f"eps_hat = {self.schedule.point(position)[0]:.3g}"


class _LoadParameter:
    """t in [0, 1] along a ``LoadPath`` (``solver.continuation.Parameter``)."""

    step_unit, end = "", 1.0

    def __init__(self, path: LoadPath) -> None:
        self.path, self.current = path, 0.0

    def move_to(self, position: float) -> None:
        self.path.set(position)
        self.current = position

    def coordinate(self, position: float) -> float:
        return position

    def describe(self, position: float) -> str:
        values = ", ".join(f"{v:.4g}" for v in self.path.values(position))
        return f"{self.path.label} = {values}"


class _Stages:
    """The walk's ``Problem``: each solve one SNES solve, recorded and counted."""

    def __init__(self, snes: SnesProblem, stages: list[StageRecord], counts: list[int],
                 on_stage: Callable[[StageRecord], None] | None,
                 load: _LoadParameter | None = None) -> None:
        self.snes, self.stages, self.counts = snes, stages, counts
        self.on_stage, self.load = on_stage, load
        self.first_stage = len(stages)

    @property
    def timed_out(self) -> bool:
        return self.snes.timed_out

    def state(self) -> list:
        return self.snes.forms.state()

    def restore(self, state: list) -> None:
        self.snes.forms.restore(state)

    def solve(self, stage: int, final: bool) -> StageRecord:
        self.snes.final = final
        record = self.snes.solve(self.first_stage + stage)
        if self.load is not None:
            record.load = self.load.current
        linear, residuals = self.snes.work()
        self.counts[0] += linear
        self.counts[1] += residuals
        self.stages.append(record)
        if self.on_stage is not None:
            self.on_stage(record)
        return record


@dataclass(slots=True)
class Checkpoint:
    """A converged state of a walk: its regularisation and the unknowns' arrays."""

    eps_hat: float
    eps_u_hat: float
    state: list


class ContinuationSolver:
    """Newton (``SnesProblem``) walked along an ``EpsSchedule`` (and a load path).

    After a converged ``solve`` the forms hold the solution at the final eps
    (``converged_state``); ``checkpoint`` is the first converged state at most
    ``checkpoint_decades`` above the end of the last eps walk, where a sweep's next run
    starts.
    """

    def __init__(self, forms: GranularForms, newton: NewtonOptions,
                 schedule: EpsSchedule) -> None:
        self.forms, self.newton, self.schedule = forms, newton, schedule
        self.snes = SnesProblem(forms, newton)
        self.checkpoint: Checkpoint | None = None
        self.converged_state: Checkpoint | None = None

    @property
    def timed_out(self) -> bool:
        """The last ``solve`` stopped at its time limit (no fall-back should follow)."""
        return self.snes.timed_out

    def solve_once(self, stage: int = 0) -> StageRecord:
        """One Newton solve at the forms' current regularisation, from the current state."""
        return self.snes.solve(stage)

    def solve(self, on_iteration: Callable[[IterationEvent], None] | None = None,
              on_stage: Callable[[StageRecord], None] | None = None,
              initial_state_is_limit: bool = False,
              start_at: tuple[float, float] | None = None,
              checkpoint_decades: float | None = None,
              max_iterations: int | None = None,
              stop_when: Callable[[float], bool] | None = None) -> SolveResult:
        """Walk the schedule (and the forms' load path) from the current state.

        initial_state_is_limit: the current state solves the unregularised (eps = 0)
        problem, e.g. an interpolated exact 1D solution; it anchors the secant predictor
        of the first step. start_at: (eps_hat, eps_u_hat) where the walk starts instead,
        without back-off (a state that nearly solves the problem there). checkpoint_decades:
        keep ``checkpoint`` (see the class docstring). max_iterations: Newton iterations
        per stage in this walk, if fewer than NewtonOptions' (an attempt that should
        converge quickly or not at all). stop_when(eps_hat): after each converged stage of
        the last eps walk, True ends it there (the accuracy asked for is reached).
        """
        snes, self.checkpoint, self.converged_state = self.snes, None, None
        schedule = self.schedule if start_at is None else self.schedule.starting_at(*start_at)
        start = time.perf_counter()
        snes.deadline, snes.timed_out = start + schedule.policy.time_limit_s, False
        snes.max_iterations = min(max_iterations or self.newton.max_iterations,
                                  self.newton.max_iterations)
        snes.on_iteration = on_iteration
        jacobians_before = snes.jacobian_assemblies
        stages: list[StageRecord] = []
        counts = [0, 0]
        outcome = self._walks(schedule, stages, counts, on_stage, initial_state_is_limit,
                              checkpoint_decades, stop_when)
        eps_hat, eps_u_hat = self.forms.regularization
        if outcome.reached:
            self.converged_state = Checkpoint(eps_hat, eps_u_hat, self.forms.state())
        failure = outcome.last_failure
        return SolveResult(
            converged=outcome.reached, final_eps_hat=eps_hat, final_eps_u_hat=eps_u_hat,
            stages=stages, total_iterations=sum(s.iterations for s in stages),
            jacobian_assemblies=snes.jacobian_assemblies - jacobians_before,
            linear_solves=counts[0], residual_evaluations=counts[1],
            wall_time_s=time.perf_counter() - start,
            failure_reason=None if failure is None else failure.reason, message=outcome.message)

    def _walks(self, schedule: EpsSchedule, stages: list[StageRecord], counts: list[int],
               on_stage: Callable[[StageRecord], None] | None, anchored: bool,
               checkpoint_decades: float | None,
               stop_when: Callable[[float], bool] | None) -> WalkOutcome:
        """The eps walk, split around the load path's walk if the forms carry one."""
        path = self.forms.load_path
        eps_walks = [schedule] if path is None else _split_for_load(schedule, path)
        if path is not None:
            path.set(0.0)
        anchor = (0.0, self.forms.state()) if anchored else None
        last_failure = None
        for index, eps_walk in enumerate(eps_walks):
            keep = None if checkpoint_decades is None or (path is not None and index == 0) \
                else eps_walk.decades - checkpoint_decades
            last = index == len(eps_walks) - 1
            outcome = self._walk_eps(eps_walk, stages, counts, on_stage, anchor, keep,
                                     stop_when if last else None)
            anchor = None
            last_failure = outcome.last_failure or last_failure
            if outcome.reached and index == 0 and path is not None:
                outcome = self._walk_load(path, stages, counts, on_stage)
                last_failure = outcome.last_failure or last_failure
            if not outcome.reached:
                break
        return dataclasses.replace(outcome, last_failure=last_failure)

    def _walk_eps(self, schedule: EpsSchedule, stages: list[StageRecord], counts: list[int],
                  on_stage: Callable[[StageRecord], None] | None, anchor: tuple | None,
                  checkpoint_from: float | None,
                  stop_when: Callable[[float], bool] | None) -> WalkOutcome:
        parameter = _EpsParameter(self.forms, schedule)

        def keep(position: float) -> bool:
            if self.checkpoint is None and checkpoint_from is not None \
                    and position >= checkpoint_from:
                self.checkpoint = Checkpoint(*schedule.point(position), self.forms.state())
            return stop_when is not None and stop_when(schedule.point(position)[0])
        return walk(_Stages(self.snes, stages, counts, on_stage), parameter, schedule.policy,
                    anchor=anchor, on_converged=keep)

    def _walk_load(self, path: LoadPath, stages: list[StageRecord], counts: list[int],
                   on_stage: Callable[[StageRecord], None] | None) -> WalkOutcome:
        parameter = _LoadParameter(path)
        policy = dataclasses.replace(
            self.schedule.policy, first_step=path.steps.first_step, max_step=path.steps.max_step,
            min_step=path.steps.min_step, max_stages=path.steps.max_stages, backoff=0.0,
            max_backoff=0.0, halve_until=path.halve_until())
        return walk(_Stages(self.snes, stages, counts, on_stage, parameter), parameter, policy,
                    start_converged=True)

    def close(self) -> None:
        """Destroy the PETSc objects and remove this problem's options."""
        self.snes.close()

    def __enter__(self) -> ContinuationSolver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _split_for_load(schedule: EpsSchedule, path: LoadPath) -> list[EpsSchedule]:
    """The eps walk cut where eps_hat reaches ``path.eps_hat`` (the load is walked there):
    a single stage at ``path.eps_hat`` first if that is not below the start (the walk then
    starts there, eps_u in proportion), the whole walk (load walked at its end) if
    ``path.eps_hat`` is None or below the final eps."""
    e0, e1 = schedule.eps_hat
    if path.eps_hat is not None and path.eps_hat >= e0:     # load first, at its eps
        u0 = schedule.eps_u_hat[0] * path.eps_hat / e0
        walk = schedule.starting_at(path.eps_hat, u0)
        return [dataclasses.replace(walk, eps_hat=(path.eps_hat, path.eps_hat),
                                    eps_u_hat=(u0, u0)), walk]
    if path.eps_hat is None or not e1 < path.eps_hat < e0:
        return [schedule]
    return list(schedule.split_at(path.eps_hat))
