"""SIGINT and SIGTERM: a command stops where that is safe, or is aborted after a grace time.

An exception raised by a signal handler lands at an arbitrary instruction: under MPI it
lets one rank leave a collective operation that the others are inside (a hang, seen), and
inside a PETSc callback petsc4py turns it into a failed Newton step. So commands that
solve (``run``, ``sweep``) only record the signal and stop at the next *safe point*
(``safe_point``), which every rank passes at the same place of the run (the progress
callbacks: every Newton iteration, every continuation stage, every message of the run),
exchanging the flag so that all ranks raise ``Interrupted`` together. Where no safe point
comes within ``GRACE_S`` (meshing, a long factorisation) a watchdog thread calls
``on_timeout`` (the command line removes the staging folders and calls MPI_Abort with
128 + the signal's number). Commands that do not solve stop at once (``immediate``).
Either way a ``critical`` block (the output folder's swap) is never cut short.

mpich's mpirun forwards SIGINT and SIGTERM to every rank. PETSc and gmsh install their
own SIGTERM handling (PETSc's calls MPI_Abort, gmsh's is the default action): they are
told not to (``solver.environment``, ``meshes.session``).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

GRACE_S = 10.0
"""Seconds from a stop signal to the abort when no safe point comes."""

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):
    """SIGINT or SIGTERM ended the command (a BaseException, like KeyboardInterrupt, so
    that no ``except Exception`` swallows it)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@dataclass
class _State:
    received: list[int] = field(default_factory=list)
    immediate: bool = True
    critical: int = 0
    deferred: int | None = None      # received inside a critical block, raised at its end
    on_timeout: Callable[[int], None] | None = None
    watchdog: threading.Timer | None = None


_state = _State()


def received() -> int | None:
    """The first stop signal this process received (None if none)."""
    return _state.received[0] if _state.received else None


def _handler(signum: int, frame: Any) -> None:
    first = not _state.received
    _state.received.append(signum)
    if first and _state.on_timeout is not None:
        _state.watchdog = threading.Timer(GRACE_S, _state.on_timeout, args=(signum,))
        _state.watchdog.daemon = True
        _state.watchdog.start()
    if _state.immediate and _state.critical == 0:
        raise Interrupted(signum)
    if _state.immediate:
        _state.deferred = _state.deferred or signum


@contextmanager
def stop_signals(immediate: bool, on_timeout: Callable[[int], None] | None) -> Iterator[None]:
    """SIGINT/SIGTERM handled inside the block: ``immediate`` raises Interrupted at once
    (outside ``critical`` blocks), else at the next ``safe_point``; ``on_timeout(signum)``
    runs GRACE_S after the first signal if the block has not ended."""
    previous = {s: signal.signal(s, _handler) for s in STOP_SIGNALS}
    _state.received.clear()
    _state.immediate, _state.on_timeout, _state.deferred = immediate, on_timeout, None
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if _state.watchdog is not None:
            _state.watchdog.cancel()
        _state.immediate, _state.on_timeout, _state.watchdog = True, None, None


def safe_point(comm: Any = None) -> None:
    """Raise Interrupted (on every rank of ``comm``, collectively) if any rank received a
    stop signal. Every rank of ``comm`` must call it at the same point."""
    signum = received() or 0
    if comm is not None and comm.size > 1:
        from mpi4py import MPI

        signum = comm.allreduce(signum, op=MPI.MAX)
    if signum:
        if not _state.received:
            _state.received.append(signum)
        raise Interrupted(signum)


@contextmanager
def critical() -> Iterator[None]:
    """Stop signals wait until the block is done; in ``immediate`` mode one that arrived
    meanwhile is raised at its end."""
    _state.critical += 1
    try:
        yield
    finally:
        _state.critical -= 1
    if _state.critical == 0 and _state.deferred is not None:
        signum, _state.deferred = _state.deferred, None
        raise Interrupted(signum)
