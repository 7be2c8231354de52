"""A run's output folder: stage, then swap, so that nothing a user had is lost.

A run writes into ``<dir>/.partial/`` (the staging folder); earlier results in ``<dir>``
stay untouched while it runs. Only a converged run swaps: the earlier results move
aside into ``<dir>/.previous/``, the staged files move in, ``summary.json`` is written
last and ``.previous`` is deleted (SIGINT/SIGTERM wait for the swap:
``solver.interrupts.critical``). A failed
run keeps the earlier converged results and writes its ``summary.json`` (status
``"failed"``, with the reason and the diagnosis) and ``newton_log.csv`` into
``<dir>/failed/``; in a folder without converged results they go into ``<dir>`` itself,
replacing any stale result files. A run ended by an exception or a signal leaves the
folder as it was (``discard_unfinished``); a killed process (SIGKILL) leaves its
staging folder, which the next run removes, and never a summary of its own: a swap cut
short is undone by the next ``prepare``. All file system work is done on rank 0; its
outcome is broadcast, so an error is raised on every rank.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from solver.case import InvalidInput
from solver.interrupts import critical

SUMMARY = "summary.json"
PARTIAL = ".partial"
PREVIOUS = ".previous"
FAILED = "failed"
NEWTON_LOG = "newton_log.csv"
RESULT_PATTERNS = (SUMMARY, "solution*", "profile_*.csv", NEWTON_LOG, "fields.png", FAILED)


class NonFiniteResult(ValueError):
    """A result holds NaN or Inf: it must not be written as if valid."""


def _rank0(comm: Any) -> bool:
    return comm is None or comm.rank == 0


def _barrier(comm: Any) -> None:
    if comm is not None:
        comm.Barrier()


def _on_rank0(comm: Any, work: Callable[[], None]) -> None:
    """Run ``work`` on rank 0 and raise its OSError, InvalidInput or NonFiniteResult on
    every rank (as the same type), so that no rank waits for one that failed."""
    error: tuple[type[Exception], tuple[Any, ...]] | None = None
    if _rank0(comm):
        try:
            work()
        except (InvalidInput, NonFiniteResult, OSError) as err:
            error = (type(err), (err.case_key, str(err)) if isinstance(err, InvalidInput)
                     else (str(err),))
    if comm is not None:
        error = comm.bcast(error, root=0)
    if error is not None:
        kind, args = error
        raise kind(*args)


def _remove(path: Path) -> None:
    shutil.rmtree(path) if path.is_dir() and not path.is_symlink() else path.unlink()


def _blocking_file(directory: Path) -> Path | None:
    """The nearest ancestor of ``directory`` that exists but is not a folder."""
    for parent in (directory, *directory.parents):
        if parent.exists():
            return None if parent.is_dir() else parent
    return None


class OutputFolder:
    """A run's folder: results staged, swapped in on success, failures written beside."""

    _unfinished: ClassVar[list[OutputFolder]] = []

    def __init__(self, directory: str | Path, comm: Any = None) -> None:
        self.directory = Path(directory)
        self.staging = self.directory / PARTIAL
        self.previous = self.directory / PREVIOUS
        self.comm = comm
        self.created = False        # made by this run (rank 0 knows)

    def prepare(self) -> None:
        """Create the folder and an empty staging folder; earlier results stay.
        InvalidInput (key ``output.dir``, on every rank) if the folder cannot be made."""
        _on_rank0(self.comm, self._create)
        OutputFolder._unfinished.append(self)

    def _create(self) -> None:
        try:
            self.created = not self.directory.exists()
            self.directory.mkdir(parents=True, exist_ok=True)
            self._recover()
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging.mkdir()
        except OSError as err:
            blocking = _blocking_file(self.directory)
            why = f"{blocking} is a file" if blocking else (err.strerror or str(err))
            raise InvalidInput("output.dir", f"cannot create the output folder "
                                             f"{self.directory}: {why}") from None

    def path(self, name: str) -> Path:
        """Where a result file is staged."""
        return self.staging / name

    def holds_converged_results(self) -> bool:
        """``<dir>/summary.json`` exists and says converged."""
        try:
            return json.loads((self.directory / SUMMARY).read_text()).get("status") == "converged"
        except (OSError, ValueError, AttributeError):
            return False

    def failure_summary(self) -> Path:
        """Where a failed run's summary goes: beside converged results, or in their place."""
        where = self.directory / FAILED if self.holds_converged_results() else self.directory
        return where / SUMMARY

    def publish(self, summary: dict[str, Any]) -> Path:
        """Swap the staged files in for the earlier results, summary.json last. A summary
        holding NaN or Inf is written as failed instead (NonFiniteResult on every rank)."""
        _barrier(self.comm)
        try:
            _on_rank0(self.comm, lambda: self._swap(summary_text(summary)))
        except NonFiniteResult as err:
            self.fail({**summary, "status": "failed", "reason": str(err)})
            raise
        self._finished()
        return self.directory / SUMMARY

    def _swap(self, text: str) -> None:
        with critical():
            shutil.rmtree(self.previous, ignore_errors=True)
            self.previous.mkdir()
            old = self.directory / SUMMARY
            if old.exists():           # first: no summary describes a half-swapped folder
                os.replace(old, self.previous / SUMMARY)
            for item in self._results():
                os.replace(item, self.previous / item.name)
            for item in sorted(self.staging.iterdir()):
                os.replace(item, self.directory / item.name)
            self.staging.rmdir()
            write_atomic(self.directory / SUMMARY, text)
            shutil.rmtree(self.previous)

    def _results(self) -> list[Path]:
        """Result files and folders in ``<dir>`` (RESULT_PATTERNS)."""
        return sorted({p for pattern in RESULT_PATTERNS for p in self.directory.glob(pattern)})

    def _recover(self) -> None:
        """Undo a swap cut short (SIGKILL): without a new summary the moved-aside results
        come back; with one, they are the old ones and go."""
        if not self.previous.is_dir():
            return
        if not (self.directory / SUMMARY).exists():
            for item in self.previous.iterdir():
                target = self.directory / item.name
                if target.exists():
                    _remove(target)
                os.replace(item, target)
        shutil.rmtree(self.previous)

    def fail(self, summary: dict[str, Any]) -> Path:
        """Discard the staged results; write the failed summary and the Newton log beside
        the earlier converged results (``<dir>/failed/``), or in ``<dir>`` without them."""
        _barrier(self.comm)
        _on_rank0(self.comm, lambda: self._write_failure(summary_text(summary, allow_nan=True)))
        self._finished()
        return self.failure_summary()

    def _write_failure(self, text: str) -> None:
        target = self.failure_summary().parent
        with critical():
            if target == self.directory:
                for item in self._results():
                    _remove(item)
            else:
                shutil.rmtree(target, ignore_errors=True)
                target.mkdir()
            log = self.path(NEWTON_LOG)
            if log.exists():
                os.replace(log, target / NEWTON_LOG)
            shutil.rmtree(self.staging, ignore_errors=True)
            write_atomic(target / SUMMARY, text)

    def discard(self) -> None:
        """Remove the staging folder, undo a swap cut short and remove the folder if this
        run made it and left it empty (this process only, no communication): the end of a
        run stopped by an exception or a signal."""
        shutil.rmtree(self.staging, ignore_errors=True)
        with contextlib.suppress(OSError):
            self._recover()
            if self.created:
                self.directory.rmdir()      # OSError (kept) unless empty
        self._finished()

    def _finished(self) -> None:
        if self in OutputFolder._unfinished:
            OutputFolder._unfinished.remove(self)

    @classmethod
    def discard_unfinished(cls) -> list[OutputFolder]:
        """``discard`` every folder of this process whose run has not ended; returns them."""
        folders = list(cls._unfinished)
        for folder in folders:
            folder.discard()
        return folders


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file and rename it into place."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _finite(value: Any, key: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise NonFiniteResult(f"summary value {key} is {value}")
    if isinstance(value, dict):
        for k, v in value.items():
            _finite(v, f"{key}.{k}" if key else k)
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _finite(v, f"{key}[{i}]")


def summary_text(summary: dict[str, Any], allow_nan: bool = False) -> str:
    """JSON of a summary; a converged summary must hold finite numbers only."""
    if not allow_nan:
        _finite(summary, "")
    return json.dumps(summary, indent=2, default=_json_default, allow_nan=allow_nan) + "\n"


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


PROFILE_COLUMNS = ("x", "y", "u_x", "u_y", "pressure", "solid_fraction")


def write_profile(path: Path, columns: dict[str, np.ndarray]) -> None:
    """profile_<name>.csv: the DESIGN.md columns first, then any others; all finite."""
    names = list(PROFILE_COLUMNS) + [k for k in columns if k not in PROFILE_COLUMNS]
    missing = [k for k in PROFILE_COLUMNS if k not in columns]
    if missing:
        raise ValueError(f"profile lacks columns {missing}")
    data = np.column_stack([np.asarray(columns[k], dtype=float) for k in names])
    if not np.all(np.isfinite(data)):
        raise NonFiniteResult(f"profile {path.name} holds NaN or Inf")
    with path.open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(names)
        writer.writerows([[repr(float(v)) for v in row] for row in data])


def read_profile(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a profile CSV by name."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.atleast_1d(data[name]) for name in data.dtype.names}


def profile_points(start: tuple[float, float], end: tuple[float, float], points: int) -> np.ndarray:
    """Equally spaced sample points (points x 2) from start to end."""
    t = np.linspace(0.0, 1.0, points)[:, None]
    return (1 - t) * np.asarray(start, dtype=float) + t * np.asarray(end, dtype=float)
