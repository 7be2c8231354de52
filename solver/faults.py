"""How a granflow command ends, on one rank or many: one exit code, one message, no hang.

Exit codes (DESIGN.md §5): 0 converged (or valid), 2 invalid input, 3 no convergence,
128 + n stopped by signal n (130 SIGINT, 143 SIGTERM), 1 an internal error (a bug: the
message comes with its traceback).

``run_command`` runs a command under ``solver.interrupts.stop_signals``, turns whatever
ended it into an ``Outcome``, removes the staging folders of unfinished runs
(``OutputFolder.discard_unfinished``) and then lets the ranks agree: each posts a
non-blocking barrier on a communicator of its own. Once all have arrived they exchange
their outcomes; the first failure (lowest rank) is the command's, printed once by rank 0,
and every rank exits with its code. A rank whose command failed waits at most
``AGREEMENT_TIMEOUT_S`` for the others: a failure on one rank only (an exception inside a
collective operation) leaves the others waiting in a collective that never completes, so
that rank prints its own message and calls ``MPI_Abort`` with its code, which mpich's
mpirun returns (checked: ``MPI_Abort(comm, 3)`` -> exit 3). A rank that succeeded waits
without a bound: the others either agree or abort.
"""

from __future__ import annotations

import signal
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from solver.case import CaseError
from solver.interrupts import Interrupted, received, stop_signals
from solver.output import NonFiniteResult, OutputFolder

EXIT_OK, EXIT_INTERNAL, EXIT_INVALID, EXIT_FAILED = 0, 1, 2, 3
AGREEMENT_TIMEOUT_S = 5.0
"""How long a failed rank waits for the others before it aborts them all."""


@dataclass(frozen=True)
class Outcome:
    """How a command ended: exit code, the message for the user (printed once, rank 0)
    and, for internal errors, the traceback."""

    code: int
    message: str | None = None
    detail: str | None = None


def interrupted(signum: int, folders: list[Any], finished: bool = False) -> Outcome:
    """Exit 128 + signum, saying what the run leaves."""
    name = signal.Signals(signum).name
    if finished:
        return Outcome(128 + signum, f"interrupted by {name} after the run had finished: its "
                                     "results are complete")
    kept = [str(f.directory) for f in folders if f.holds_converged_results()]
    where = f"; the earlier results in {', '.join(kept)} are kept" if kept else ""
    return Outcome(128 + signum, f"interrupted by {name}: the run stopped and its unfinished "
                                 f"files are removed{where}")


def classify(error: BaseException, source: str, keys: Mapping[str, str]) -> Outcome:
    """The outcome of a command ended by ``error`` (before the staging is discarded).
    ``source`` (the case file or run folder) heads an InvalidInput line; ``keys`` renames
    its key (``output.dir`` -> ``--out``). An exception after a stop signal is part of the
    interruption."""
    signum = error.signum if isinstance(error, Interrupted) else received()
    if signum:
        return Outcome(128 + signum)
    if isinstance(error, CaseError):
        return Outcome(EXIT_INVALID, "\n".join(f"error {line}" for line in error.problems))
    key = getattr(error, "case_key", None)
    if isinstance(key, str):
        return Outcome(EXIT_INVALID, f"error {source}: {keys.get(key, key)}: {error}")
    if isinstance(error, NonFiniteResult):
        return Outcome(EXIT_FAILED, f"failed {source}: {error}")
    return Outcome(EXIT_INTERNAL, f"internal error {source}: {type(error).__name__}: {error}",
                   "".join(traceback.format_exception(error)))


def run_command(comm: Any, command: Callable[[], Outcome], source: str,
                keys: Mapping[str, str], say: Callable[[str], None],
                at_safe_points: bool) -> int:
    """Run ``command`` on every rank of ``comm`` and return the exit code all ranks agree
    on; ``say`` prints a message (to stderr). ``at_safe_points``: the command passes
    ``solver.interrupts.safe_point`` (see there), else a signal stops it at once."""
    agreement = comm.Dup()

    def abort(signum: int) -> None:      # the watchdog: no safe point came in time
        outcome = interrupted(signum, OutputFolder.discard_unfinished())
        say(f"rank {comm.rank}: {outcome.message} (no safe point within the grace time)")
        comm.Abort(outcome.code)

    try:
        with stop_signals(immediate=not at_safe_points, on_timeout=abort):
            outcome = _outcome(command, source, keys)
            return _agree(agreement, outcome, say)
    finally:
        agreement.Free()


def _outcome(command: Callable[[], Outcome], source: str, keys: Mapping[str, str]) -> Outcome:
    """Run ``command``; on failure discard the unfinished runs' staging folders."""
    try:
        outcome = command()
    except BaseException as error:     # noqa: BLE001  (every ending is an outcome)
        outcome = classify(error, source, keys)
    signum = received()
    if outcome.code == EXIT_OK:
        return outcome if signum is None else interrupted(signum, [], finished=True)
    folders = OutputFolder.discard_unfinished()
    return interrupted(outcome.code - 128, folders) if outcome.code > 128 else outcome


def _agree(comm: Any, outcome: Outcome, say: Callable[[str], None]) -> int:
    """The agreed exit code (see the module docstring); rank 0 prints the message."""
    if comm.size > 1:
        request = comm.Ibarrier()
        limit = AGREEMENT_TIMEOUT_S if outcome.code != EXIT_OK else float("inf")
        try:
            arrived = _wait(request, limit)
        except Interrupted as stop:
            outcome, arrived = interrupted(stop.signum, OutputFolder.discard_unfinished()), False
        if not arrived:
            _say(outcome, say, prefix=f"rank {comm.rank}: ")
            comm.Abort(outcome.code or EXIT_INTERNAL)
        outcome = next((o for o in comm.allgather(outcome) if o.code != EXIT_OK), outcome)
    if comm.rank == 0:
        _say(outcome, say)
    return outcome.code


def _wait(request: Any, limit: float) -> bool:
    """Poll ``request`` until it completes (True) or ``limit`` seconds pass (False)."""
    deadline = time.monotonic() + limit
    while not request.Test():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def _say(outcome: Outcome, say: Callable[[str], None], prefix: str = "") -> None:
    if outcome.detail:
        say(outcome.detail.rstrip())
    if outcome.message:
        say(prefix + outcome.message)
