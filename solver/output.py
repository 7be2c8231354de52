"""A run's output folder, written so that a killed or failed run never looks complete.

Results are written into ``<dir>/.partial/`` and moved into ``<dir>`` only when the
run has converged, ``summary.json`` last. Starting a run first removes the previous
run's results from ``<dir>``; a failed run leaves only a ``summary.json`` whose
``status`` is ``"failed"`` (with the diagnosis). All file system work is done on
rank 0; the other ranks wait at barriers.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

SUMMARY = "summary.json"
PARTIAL = ".partial"
RESULT_PATTERNS = ("summary.json", "solution*", "profile_*.csv", "newton_log.csv")


class NonFiniteResult(ValueError):
    """A result holds NaN or Inf: it must not be written as if valid."""


def _rank0(comm: Any) -> bool:
    return comm is None or comm.rank == 0


def _barrier(comm: Any) -> None:
    if comm is not None:
        comm.Barrier()


class OutputFolder:
    """Stages a run's files and publishes them atomically on success."""

    def __init__(self, directory: str | Path, comm: Any = None) -> None:
        self.directory = Path(directory)
        self.staging = self.directory / PARTIAL
        self.comm = comm

    def prepare(self) -> None:
        """Remove the previous run's results and create an empty staging folder."""
        if _rank0(self.comm):
            self.directory.mkdir(parents=True, exist_ok=True)
            for pattern in RESULT_PATTERNS:
                for old in self.directory.glob(pattern):
                    shutil.rmtree(old) if old.is_dir() else old.unlink()
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging.mkdir()
        _barrier(self.comm)

    def path(self, name: str) -> Path:
        """Where a result file is staged."""
        return self.staging / name

    def publish(self, summary: dict[str, Any]) -> Path:
        """Move the staged files into place, then write summary.json."""
        _barrier(self.comm)
        if _rank0(self.comm):
            text = summary_text(summary)
            for item in sorted(self.staging.iterdir()):
                os.replace(item, self.directory / item.name)
            self.staging.rmdir()
            write_atomic(self.directory / SUMMARY, text)
        _barrier(self.comm)
        return self.directory / SUMMARY

    def fail(self, summary: dict[str, Any]) -> Path:
        """Discard staged results; keep only the failed summary (and the Newton log)."""
        _barrier(self.comm)
        if _rank0(self.comm):
            log = self.staging / "newton_log.csv"
            if log.exists():
                os.replace(log, self.directory / log.name)
            shutil.rmtree(self.staging, ignore_errors=True)
            write_atomic(self.directory / SUMMARY, summary_text(summary, allow_nan=True))
        _barrier(self.comm)
        return self.directory / SUMMARY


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
