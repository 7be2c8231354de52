"""One step controller for every one-parameter walk (regularisation, loads).

A walk moves a parameter from position 0 to ``end`` (decades of eps, or t in [0, 1] of
a load path) through a sequence of solves, each started from the last converged state:

* each step starts from a secant predictor, linear in the parameter's ``coordinate``,
  through the last two converged states (an ``anchor`` may stand in for the first);
* while the end is more than ``halve_until`` away (None: never), a step goes at most half
  of the remaining way; once within it, the next step goes to the end, once from each
  position (a load path whose state changes fastest at its end, with folds close to it
  that a step over them avoids);
* a failed step is undone (the last converged state restored) and retried with the step
  it took times ``shrink``; a step that took at most ``easy_iterations`` grows the next one by
  ``grow``, up to ``max_step``; below ``min_step`` the walk gives up;
* if nothing has converged yet, the start backs off by ``backoff`` (to negative
  positions: a larger eps), at most ``max_backoff``;
* a solve that reports its time limit ends the walk.

Nothing here knows about finite elements: a ``Problem`` solves at the current parameter
and keeps its state as a list of arrays; a ``Parameter`` maps positions to values. The
controller is unit-tested on a scalar problem (tests/test_continuation.py).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

State = list[np.ndarray]


class Outcome(Protocol):
    """What a solve reports: whether it converged, its work, and why it stopped."""

    converged: bool
    iterations: int
    reason_text: str


class Problem(Protocol):
    """A nonlinear problem solved at the parameter's current value."""

    @property
    def timed_out(self) -> bool: ...

    def state(self) -> State: ...

    def restore(self, state: State) -> None: ...

    def solve(self, stage: int, final: bool) -> Outcome:
        """Solve from the current state (``final``: the walk's last position)."""
        ...


class Parameter(Protocol):
    """Positions 0 ... ``end`` of a walk and the values they stand for."""

    end: float
    step_unit: str            # " decades", or "" for a load path's t

    def move_to(self, position: float) -> None: ...

    def coordinate(self, position: float) -> float:
        """The value the secant predictor is linear in."""
        ...

    def describe(self, position: float) -> str:
        """e.g. "eps_hat = 0.001", for messages."""
        ...


@dataclass(frozen=True, slots=True)
class StepPolicy:
    """Step control of a walk (positions in the parameter's own units)."""

    first_step: float
    max_step: float
    min_step: float
    grow: float
    shrink: float
    easy_iterations: int
    backoff: float
    max_backoff: float
    max_stages: int
    predictor: bool
    time_limit_s: float
    halve_until: float | None = None


@dataclass(frozen=True, slots=True)
class WalkOutcome:
    """Where a walk ended: ``reached`` the end or not, why, at which position."""

    reached: bool
    message: str
    position: float | None          # last converged position (None: none converged)
    last_failure: Outcome | None    # the last failed solve, if any


def extrapolate(history: list[tuple[float, State]], target: float) -> State | None:
    """Secant predictor: the state at coordinate ``target`` from the last two converged
    (coordinate, state) pairs; None if they share a coordinate."""
    (c1, x1), (c2, x2) = history
    if c1 == c2:
        return None
    weight = (target - c2) / (c2 - c1)
    return [b + weight * (b - a) for a, b in zip(x1, x2, strict=True)]


class _Walk:
    """The mutable state of one walk (see ``walk``)."""

    def __init__(self, problem: Problem, parameter: Parameter, policy: StepPolicy) -> None:
        self.problem, self.parameter, self.policy = problem, parameter, policy
        self.position: float | None = None
        self.step = policy.first_step
        self.history: list[tuple[float, State]] = []
        self.anchor: list[tuple[float, State]] = []
        self.last_failure: Outcome | None = None
        self.jumped_from: float | None = None     # where the last step to the end started

    def trial_after_success(self) -> float:
        remaining, near = self.parameter.end - self.position, self.policy.halve_until
        if near is not None and remaining > near:
            return self.position + min(self.step, remaining / 2)
        if near is not None and self.jumped_from != self.position:
            self.jumped_from = self.position
            return self.parameter.end
        return min(self.parameter.end, self.position + self.step)

    def converged(self, trial: float, outcome: Outcome) -> None:
        policy = self.policy
        if self.position is not None and outcome.iterations <= policy.easy_iterations:
            self.step = min(self.step * policy.grow, policy.max_step)
        self.position = trial
        self.history = [*self.history[-1:], (self.parameter.coordinate(trial),
                                             self.problem.state())]

    def failed(self, trial: float, outcome: Outcome) -> tuple[float | None, str]:
        """The next trial position after a failure, or None and the reason to stop."""
        policy, describe = self.policy, self.parameter.describe
        self.last_failure = outcome
        if self.problem.timed_out:
            return None, f"time limit of {policy.time_limit_s:.3g} s reached at {describe(trial)}"
        if self.position is None:                       # nothing converged yet: back off
            self.history = list(self.anchor)
            trial -= policy.backoff
            if trial < -policy.max_backoff:
                return None, (f"no convergence from the initial state up to "
                              f"{describe(trial + policy.backoff)} ({outcome.reason_text})")
            return trial, ""
        self.step = (trial - self.position) * policy.shrink
        if self.step < policy.min_step:
            return None, (f"continuation step below {policy.min_step:.3g}"
                          f"{self.parameter.step_unit} at {describe(self.position)} "
                          f"({outcome.reason_text})")
        return self.trial_after_success(), ""


def walk(problem: Problem, parameter: Parameter, policy: StepPolicy, *,
         start_converged: bool = False, anchor: tuple[float, State] | None = None,
         on_converged: Callable[[float], bool | None] | None = None) -> WalkOutcome:
    """Walk ``parameter`` from 0 to its end (see the module docstring).

    start_converged: the current state solves the problem at position 0 (a load path
    started where its first load is solved); the first solve is then one step on.
    anchor: a (coordinate, state) pair that solves the problem at another coordinate
    (e.g. the eps = 0 limit), the first point of the secant predictor.
    on_converged(position): called after every converged solve; True ends the walk there
    as if its end were reached (after one more solve at the final tolerance).
    """
    run = _Walk(problem, parameter, policy)
    run.anchor = [anchor] if anchor is not None else []
    run.history = list(run.anchor)
    trial = 0.0
    if start_converged:
        run.position = 0.0
        run.history = [(parameter.coordinate(0.0), problem.state())]
        trial = run.trial_after_success()
    message = f"stopped after {policy.max_stages} stages"
    reached = False
    last: Outcome | None = None
    for stage in range(policy.max_stages):
        saved = problem.state()
        parameter.move_to(trial)
        if policy.predictor and len(run.history) == 2:
            predicted = extrapolate(run.history, parameter.coordinate(trial))
            if predicted is not None:
                problem.restore(predicted)
        outcome = problem.solve(stage, final=trial >= parameter.end)
        last = outcome
        if outcome.converged:
            run.converged(trial, outcome)
            done = on_converged is not None and on_converged(trial)
            if done and trial < parameter.end:
                last = outcome = problem.solve(stage + 1, final=True)   # the final tolerance
                done = outcome.converged
            if trial >= parameter.end or done:
                reached, message = True, "converged"
                break
            trial = run.trial_after_success()
            continue
        problem.restore(saved)
        trial, stop = run.failed(trial, outcome)
        if trial is None:
            message = stop
            break
    if run.position is not None:
        parameter.move_to(run.position)
    if not reached and last is not None and not last.converged \
            and last.reason_text not in message:
        message += f" (last stage: {last.reason_text})"
    return WalkOutcome(reached, message, run.position, run.last_failure)
