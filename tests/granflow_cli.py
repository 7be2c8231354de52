"""The `granflow` command line as the tests start it: one process, or ``mpirun -n ranks``.

The tests run ``python -m solver.cli`` with this interpreter (the project's venv), from the
project root; ``mpirun`` is the one beside the interpreter (the wheel's MPI).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from solver.case import Case

ROOT = Path(__file__).resolve().parents[1]
MPIRUN = str(Path(sys.executable).parent / "mpirun")


def command(*args: str, ranks: int = 1) -> list[str]:
    """`granflow <args>` as an argument list, under ``mpirun -n ranks`` when ranks > 1."""
    cli = [sys.executable, "-m", "solver.cli", *args]
    return [MPIRUN, "-n", str(ranks), *cli] if ranks > 1 else cli


def granflow(*args: str, ranks: int = 1, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run `granflow <args>` to its end, or fail after ``timeout`` seconds (a hung run);
    its output captured as text."""
    return subprocess.run(command(*args, ranks=ranks), capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def save_case(case: Case, path: Path) -> Path:
    """``case`` as a case file (its JSON, which is YAML) at ``path``."""
    path.write_text(json.dumps(case.model_dump(mode="json")))
    return path
