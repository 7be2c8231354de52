"""`granflow sweep`: a series of runs of one case with some keys changed, one CSV of the
summaries.

``--set key.path=v1,v2,...`` (repeatable) names a case key and its values (numbers, or
YAML: booleans, strings); several ``--set`` give their Cartesian product, the
last key varying fastest. Every run writes its usual folder ``<out>/<NN>_<key=value...>/``
and starts from the previous converged solution (``solver.simulate.WarmStart``): it is
tried at the final regularisation first, the case's own guess and continuation follow
if that fails. A failed run is a row with ``status = failed`` (the sweep goes on from the
last converged solution); ``<out>/sweep.csv`` is written once all runs are done.
"""

from __future__ import annotations

import csv
import io
import itertools
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from solver.case import Case, CaseError, validate_case
from solver.output import write_atomic

SWEEP_CSV = "sweep.csv"


@dataclass(frozen=True)
class Setting:
    """One ``--set``: a dotted key path of the case file and the values it takes."""

    key: str
    values: tuple[Any, ...]

    @classmethod
    def parse(cls, text: str) -> Setting:
        """``"walls.friction_angle_deg=22,25,28"`` -> Setting; ValueError if malformed."""
        key, sep, values = text.partition("=")
        key = key.strip()
        if not sep or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*", key):
            raise ValueError(f"--set {text!r}: expected key.path=v1,v2,...")
        items = [v.strip() for v in values.split(",")]
        if not all(items):
            raise ValueError(f"--set {text!r}: empty value")
        try:
            return cls(key, tuple(_value(v) for v in items))
        except yaml.YAMLError:
            raise ValueError(f"--set {text!r}: a value is not valid YAML") from None


def _value(text: str) -> Any:
    """A number if it reads as one (YAML 1.1 takes "1e-3" for a string), else YAML."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return yaml.safe_load(text)


def _with_value(data: dict[str, Any], key: str, value: Any) -> None:
    """Set ``data[k1][k2]...`` = value, creating missing (or null) sections."""
    *parents, last = key.split(".")
    node = data
    for part in parents:
        if not isinstance(node.get(part), dict):
            node[part] = {}
        node = node[part]
    node[last] = value


def sweep_cases(case: Case, source: str, settings: list[Setting]
                ) -> list[tuple[dict[str, Any], Case]]:
    """Every combination of the settings as a validated case; CaseError (one line per
    problem, naming the file and the ``--set``) if any is invalid."""
    combos = [dict(zip([s.key for s in settings], values, strict=True))
              for values in itertools.product(*(s.values for s in settings))]
    cases, problems = [], []
    for combo in combos:
        data = case.model_dump(mode="json")
        for key, value in combo.items():
            _with_value(data, key, value)
        where = f"{source}: --set " + " ".join(f"{k}={v}" for k, v in combo.items())
        try:
            cases.append((combo, validate_case(data, where)))
        except CaseError as err:
            problems += err.problems
    if problems:
        raise CaseError(problems)
    return cases


def run_label(index: int, combo: dict[str, Any]) -> str:
    """Folder name of a run: ``03_friction_angle_deg=25``."""
    text = "_".join(f"{k.rsplit('.', 1)[-1]}={v}" for k, v in combo.items())
    return f"{index:02d}_" + re.sub(r"[^A-Za-z0-9_.=+-]", "_", text)


def flatten(summary: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Scalars of a summary under dotted keys (lists and the case parameters left out)."""
    row: dict[str, Any] = {}
    for key, value in summary.items():
        if key == "parameters" or isinstance(value, list):
            continue
        if isinstance(value, dict):
            row.update(flatten(value, f"{prefix}{key}."))
        else:
            row[f"{prefix}{key}"] = value
    return row


def csv_text(rows: list[dict[str, Any]]) -> str:
    """Rows with the union of their columns, in first-seen order."""
    columns = list(dict.fromkeys(key for row in rows for key in row))
    stream = io.StringIO()
    writer = csv.DictWriter(stream, columns, restval="", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return stream.getvalue()


def run_sweep(cases: list[tuple[dict[str, Any], Case]], directory: Path, comm,
              progress=None, warm_start: bool = True,
              on_run: Callable[[int, dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run the cases in order (each from the last converged solution if ``warm_start``);
    write ``directory/sweep.csv`` (rank 0) and return its rows."""
    from solver.simulate import SolveFailed, solve_case

    directory = Path(directory)
    rows: list[dict[str, Any]] = []
    previous = None
    for index, (combo, case) in enumerate(cases):
        label = run_label(index, combo)
        try:
            summary, solution = solve_case(case, directory / label, comm, progress,
                                           previous if warm_start else None)
            previous = solution
        except SolveFailed as err:
            summary = err.summary
        row = {**combo, "run": label, **flatten(summary)}
        rows.append(row)
        if on_run is not None:
            on_run(index, row)
    if comm.rank == 0:
        directory.mkdir(parents=True, exist_ok=True)
        write_atomic(directory / SWEEP_CSV, csv_text(rows))
    comm.Barrier()
    return rows
