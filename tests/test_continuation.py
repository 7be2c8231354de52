"""The step controller (solver.continuation) on a scalar toy problem, without dolfinx.

The toy: x(lambda) = lambda^2 solves the problem at parameter value lambda; a "solve"
converges from x0 if |x0 - x(lambda)| <= radius, in 1 + round(|x0 - x| / radius * 8)
iterations; otherwise it fails. A fake clock ends solves past a deadline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from solver.continuation import StepPolicy, extrapolate, walk


@dataclass
class Record:
    converged: bool
    iterations: int
    reason_text: str


class Toy:
    def __init__(self, radius: float, deadline_stage: int | None = None) -> None:
        self.radius, self.deadline_stage = radius, deadline_stage
        self.x, self.value, self.timed_out = 0.0, 0.0, False
        self.trials: list[float] = []      # parameter values solved at
        self.starts: list[float] = []      # the state each solve started from
        self.converged: list[bool] = []

    def state(self) -> list[np.ndarray]:
        return [np.array([self.x])]

    def restore(self, state: list[np.ndarray]) -> None:
        self.x = float(state[0][0])

    def solve(self, stage: int, final: bool) -> Record:
        self.trials.append(self.value)
        self.starts.append(self.x)
        if self.deadline_stage is not None and len(self.trials) > self.deadline_stage:
            self.timed_out = True
            return Record(False, 3, "diverged: maximum iterations")
        exact = self.value ** 2
        distance = abs(self.x - exact)
        if distance > self.radius:
            self.x = math.nan                  # a failed solve leaves a diverged state
            self.converged.append(False)
            return Record(False, 25, "diverged: line search failed")
        self.x = exact
        self.converged.append(True)
        return Record(True, 1 + round(distance / self.radius * 8), "converged")


class Line:
    """Positions 0 ... end map linearly to lambda = start + position."""

    step_unit = ""

    def __init__(self, toy: Toy, start: float, end: float) -> None:
        self.toy, self.start, self.end = toy, start, end - start

    def move_to(self, position: float) -> None:
        self.toy.value = self.start + position

    def coordinate(self, position: float) -> float:
        return self.start + position

    def describe(self, position: float) -> str:
        return f"lambda = {self.start + position:.3g}"


def policy(**changes) -> StepPolicy:
    values = dict(first_step=0.5, max_step=1.0, min_step=1 / 64, grow=2.0, shrink=0.5,
                  easy_iterations=6, backoff=1.0, max_backoff=2.0, max_stages=100,
                  predictor=False, time_limit_s=60.0)
    values.update(changes)
    return StepPolicy(**values)


def test_reaches_the_end_and_restores_after_failures():
    toy = Toy(radius=0.6)
    outcome = walk(toy, Line(toy, 0.0, 4.0), policy())
    assert outcome.reached and outcome.message == "converged" and outcome.position == 4.0
    assert toy.x == pytest.approx(16.0) and toy.value == 4.0
    assert not all(toy.converged), "x = lambda^2 steepens: some steps must fail"
    for i, ok in enumerate(toy.converged[:-1]):
        if not ok:       # the next solve starts from the last converged state
            last = max(j for j in range(i) if toy.converged[j])
            assert toy.starts[i + 1] == pytest.approx(toy.trials[last] ** 2)


def test_easy_steps_grow_up_to_max_step():
    toy = Toy(radius=100.0)                  # every solve converges in a few iterations
    walk(toy, Line(toy, 0.0, 3.0), policy(first_step=0.25, max_step=1.0))
    # the first convergence (at the start) does not grow the step; the later ones double
    # it up to max_step; the last step is clipped at the end
    assert np.diff(toy.trials) == pytest.approx([0.25, 0.5, 1.0, 1.0, 0.25])


def test_the_end_is_approached_by_halving_the_remaining_way():
    """With halve_until, no step goes more than half of the remaining way while the end is
    farther than halve_until; from within it the next step goes to the end."""
    toy = Toy(radius=100.0)
    walk(toy, Line(toy, 0.0, 1.0), policy(first_step=0.25, max_step=1.0, halve_until=0.1))
    assert toy.trials == pytest.approx([0.0, 0.25, 0.625, 0.8125, 0.90625, 1.0])


def test_within_reach_of_the_end_each_position_tries_the_end_once():
    """Within halve_until of the end, the first trial from each converged position is the
    end itself; after it fails, the step control goes on from there with smaller steps,
    and no failed trial is tried again from the same position."""
    toy = Toy(radius=0.05)
    toy.x = 0.25
    walk(toy, Line(toy, 0.5, 1.0), policy(first_step=0.25, halve_until=0.3, min_step=1 / 256))
    assert toy.converged[-1] and toy.trials[-1] == 1.0
    position, tried = 0.5, set()
    for trial, ok in zip(toy.trials[1:], toy.converged[1:]):
        assert (position, trial) not in tried
        tried.add((position, trial))
        if ok:
            position = trial
    starts = [0.5] + [t for t, ok in zip(toy.trials[1:], toy.converged[1:]) if ok][:-1]
    for start in starts:
        later = [t for (p, t) in tried if p == start]
        if 1.0 - start <= 0.3 + 1e-12:
            assert 1.0 in later, start
    assert len(starts) > 2 and any(not ok for ok in toy.converged)


def test_failures_halve_the_step():
    toy = Toy(radius=0.3)
    toy.x = 1.0
    walk(toy, Line(toy, 1.0, 2.0), policy(first_step=0.5))
    # from lambda = 1 (x = 1) a step of 0.5 misses (2.25 - 1 > 0.3); halved to 0.25 it
    # misses again (1.5625 - 1 > 0.3); 0.125 converges (1.265625 - 1 < 0.3)
    assert toy.trials[:4] == pytest.approx([1.0, 1.5, 1.25, 1.125])
    assert toy.converged[:4] == [True, False, False, True]


def test_backs_off_when_nothing_has_converged():
    toy = Toy(radius=1.0)
    toy.x = 9.5                              # near the solution at lambda = 3 (x = 9)
    outcome = walk(toy, Line(toy, 4.0, 4.5), policy(backoff=1.0, max_backoff=2.0))
    assert toy.trials[:2] == [4.0, 3.0]      # 16 - 9.5 > 1: back off one unit to 3
    assert toy.converged[:2] == [False, True]
    assert outcome.reached and toy.x == pytest.approx(20.25)


def test_gives_up_past_the_largest_back_off():
    toy = Toy(radius=0.1)
    toy.x = 100.0
    outcome = walk(toy, Line(toy, 4.0, 5.0), policy(backoff=1.0, max_backoff=2.0))
    assert not outcome.reached and outcome.position is None
    assert toy.trials == [4.0, 3.0, 2.0]
    assert outcome.message.startswith("no convergence from the initial state up to lambda = 2")


def test_gives_up_below_the_minimum_step():
    toy = Toy(radius=0.01)
    toy.x = 1.0
    outcome = walk(toy, Line(toy, 1.0, 2.0), policy(min_step=1 / 8))
    assert not outcome.reached and outcome.position == 0.0
    assert outcome.message.startswith("continuation step below 0.125 at lambda = 1")
    assert "line search failed" in outcome.message
    assert toy.value == 1.0 and toy.x == pytest.approx(1.0)   # left at the last converged


def test_secant_predictor_is_linear_in_the_coordinate():
    history = [(1.0, [np.array([2.0])]), (2.0, [np.array([4.0])])]
    assert extrapolate(history, 3.0)[0][0] == pytest.approx(6.0)
    assert extrapolate([(1.0, [np.array([2.0])]), (1.0, [np.array([4.0])])], 3.0) is None
    with_predictor, without = Toy(radius=0.4), Toy(radius=0.4)
    for toy, predictor in ((with_predictor, True), (without, False)):
        toy.x = 1.0
        walk(toy, Line(toy, 1.0, 3.0), policy(first_step=0.25, max_step=0.25,
                                               predictor=predictor))
    # x = lambda^2: the secant through the last two points starts each step closer
    assert len(with_predictor.trials) < len(without.trials)
    # converged at lambda = 1 and 1.125 (1.25 failed); the step to 1.375 starts on the
    # secant through (1, 1) and (1.125, 1.265625)
    assert with_predictor.trials[:4] == pytest.approx([1.0, 1.25, 1.125, 1.375])
    slope = (1.125**2 - 1.0) / 0.125
    assert with_predictor.starts[3] == pytest.approx(1.125**2 + 0.25 * slope)


def test_anchor_is_the_first_point_of_the_predictor():
    toy = Toy(radius=1.0)
    toy.x = 0.0
    walk(toy, Line(toy, 1.0, 2.0), policy(first_step=1.0, predictor=True),
         anchor=(0.0, [np.array([-1.0])]))
    # anchor (0, -1) and the first converged (1, 1): the step to 2 starts at 3
    assert toy.starts[1] == pytest.approx(3.0)


def test_start_converged_takes_the_first_step_at_once():
    toy = Toy(radius=10.0)
    toy.x = 1.0
    walk(toy, Line(toy, 1.0, 2.0), policy(first_step=0.25), start_converged=True)
    assert toy.trials[0] == 1.25


def test_time_limit_ends_the_walk():
    toy = Toy(radius=10.0, deadline_stage=2)
    outcome = walk(toy, Line(toy, 0.0, 10.0), policy(first_step=0.1, max_step=0.1,
                                                     time_limit_s=5.0))
    assert not outcome.reached and len(toy.trials) == 3
    assert outcome.message.startswith("time limit of 5 s reached at lambda = 0.2")


def test_stops_after_max_stages():
    toy = Toy(radius=10.0)
    outcome = walk(toy, Line(toy, 0.0, 10.0), policy(first_step=0.1, max_step=0.1,
                                                     max_stages=4))
    assert not outcome.reached and outcome.message == "stopped after 4 stages"
    assert len(toy.trials) == 4 and outcome.position == pytest.approx(0.3)


def test_a_walk_can_end_early_at_the_final_tolerance():
    toy = Toy(radius=10.0)
    finals = []
    original = toy.solve

    def solve(stage, final):
        finals.append(final)
        return original(stage, final)
    toy.solve = solve
    outcome = walk(toy, Line(toy, 0.0, 10.0), policy(first_step=1.0, max_step=1.0),
                   on_converged=lambda position: position >= 3.0)
    assert outcome.reached and outcome.position == 3.0 and toy.value == 3.0
    assert toy.trials == [0.0, 1.0, 2.0, 3.0, 3.0]     # the last one again, final
    assert finals == [False, False, False, False, True]
