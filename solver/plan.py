"""The solves a run tries, in order, and when each is tried.

``solve_case`` (``solver.simulate``) builds a plan: a list of ``Attempt``s, each a start
(the unknowns and the load path it starts from), the arguments of
``ContinuationSolver.solve`` and a rule ``when`` on the outcomes of the attempts run so
far. ``run_plan`` runs the attempts whose rule holds until one converges to a state the
acceptance hook takes, or the time limit ends the run. Outcomes: "failed" (no
convergence), "rejected" (converged, refused by the hook), "accepted".

The plan of a run (``plan``):

1. a shortcut, if there is one: the previous run's state of a sweep (``WarmStart``) at
   its regularisation, or an accurate guess (the regularised 1D chute) at the final eps
   with a few iterations (``solver.newton.direct_max_iterations``);
2. the full walk from the case's own guess, if there was no shortcut or it failed.

``summary.json`` ``attempts`` counts the attempts run (1 is the goal: a shortcut that
fails costs one more).
"""

from __future__ import annotations

import solver.environment  # noqa: F401  (MPI before dolfinx)

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from mpi4py import MPI

from solver.case import Case
from solver.fields import sample
from solver.forms import GranularForms
from solver.newton import Checkpoint, ContinuationSolver, SolveResult

Outcomes = list[str]


@dataclass
class Attempt:
    """One solve of a plan: where it starts, how it walks, when it is tried."""

    label: str
    when: Callable[[Outcomes], bool]
    start: Callable[[], None] = lambda: None
    solve: dict[str, Any] = field(default_factory=dict)   # ContinuationSolver.solve kwargs
    announce: str = ""                                     # said before it runs


@dataclass
class PlanOutcome:
    """All attempts' work, the last one's result, and what the acceptance hook said."""

    result: SolveResult
    outcomes: Outcomes
    rejection: str | None
    labels: list[str]

    @property
    def accepted(self) -> bool:
        return bool(self.outcomes) and self.outcomes[-1] == "accepted"


def run_plan(solver: ContinuationSolver, attempts: list[Attempt],
             accept: Callable[[], str | None], say: Callable[[str], None],
             **callbacks: Any) -> PlanOutcome:
    """Run the attempts whose ``when`` holds (module docstring); ``accept`` returns why a
    converged state is refused, or None. ``callbacks``: on_iteration, on_stage."""
    result: SolveResult | None = None
    outcomes: Outcomes = []
    labels: list[str] = []
    rejection: str | None = None
    for attempt in attempts:
        if not attempt.when(outcomes) or (result is not None and solver.timed_out):
            continue
        if attempt.announce:
            say(attempt.announce)
        attempt.start()
        step = solver.solve(**attempt.solve, **callbacks)
        result = step if result is None else result.then(step)
        labels.append(attempt.label)
        rejection = accept() if step.converged else None
        outcomes.append("failed" if not step.converged else
                        "rejected" if rejection is not None else "accepted")
        if outcomes[-1] == "accepted":
            break
        if outcomes[-1] == "failed" and attempt.label == "shortcut":
            say(f"the shortcut failed ({step.message}): the case's own guess and the full "
                "continuation")
    return PlanOutcome(result, outcomes, rejection, labels)


def first(outcomes: Outcomes) -> bool:
    return not outcomes


def after_failure(outcomes: Outcomes) -> bool:
    return not outcomes or outcomes[-1] == "failed"


def plan(case: Case, forms: GranularForms, shortcut: Attempt | None, anchored: bool,
         stop_when: Callable[[float], bool] | None = None) -> list[Attempt]:
    """The attempts of a run (module docstring). The walk starts from the case's own guess
    and load path as they are now; ``anchored``: that guess solves the eps = 0 problem
    (the exact 1D chute) and anchors the predictor; ``stop_when``: the walk's early end
    (``ContinuationSolver.solve``)."""
    own_guess, own_path = forms.state(), forms.load_path

    def own_start() -> None:
        forms.restore(own_guess)
        forms.load_path = own_path
    walk = Attempt("walk", after_failure, own_start if shortcut else (lambda: None),
                   {"initial_state_is_limit": anchored, "stop_when": stop_when,
                    "checkpoint_decades": case.solver.continuation.warm_start_decades})
    return [shortcut, walk] if shortcut is not None else [walk]


@dataclass
class WarmStart:
    """A solution handed to the next run of a sweep: the previous run's converged state
    ``solver.continuation.warm_start_decades`` above the final eps (or at the final eps
    if its walk was shorter), where the next run starts its walk.

    Started from the final (smallest-eps) state instead, Newton fails even after a small
    change of load (docs/decisions/warm-start.md)."""

    velocity: Any            # fem.Functions on the previous run's mesh
    pressure: Any
    multiplier: float | None
    regularization: tuple[float, float]      # (eps_hat, eps_u_hat) of that state
    domain: dict[str, Any]   # the previous case's geometry and mesh sections

    @classmethod
    def of(cls, case: Case, forms: GranularForms, solver: ContinuationSolver) -> WarmStart:
        from dolfinx import fem

        kept = solver.checkpoint or Checkpoint(*forms.regularization, forms.state())
        velocity, pressure = (fem.Function(f.function_space)
                              for f in (forms.velocity, forms.pressure))
        velocity.x.array[:], pressure.x.array[:] = kept.state[0], kept.state[1]
        multiplier = None if forms.multiplier is None else float(kept.state[2][0])
        return cls(velocity, pressure, multiplier, (kept.eps_hat, kept.eps_u_hat),
                   domain_keys(case))

    def fits(self, case: Case) -> bool:
        """Same geometry and mesh. Across a change of geometry the previous solution is no
        use: with the orifice edges moved (silo, D = 20 -> 15 mm) Newton from it fails."""
        return self.domain == domain_keys(case)

    def apply(self, forms: GranularForms, comm: MPI.Comm) -> float:
        """Set u and p of ``forms`` to this solution at every node its domain covers (the
        case's own guess stays elsewhere, e.g. where a wider domain reaches past it);
        returns the covered fraction of the nodes."""
        covered, total = 0, 0
        for new, old in ((forms.velocity, self.velocity), (forms.pressure, self.pressure)):
            mine = new.function_space.tabulate_dof_coordinates()[:, :2]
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


def domain_keys(case: Case) -> dict[str, Any]:
    """The case's geometry and mesh sections: what a warm start must share."""
    return case.model_dump(mode="json", include={"geometry", "mesh"})
