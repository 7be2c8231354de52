"""Where the orifice's opening spends its Newton iterations: the steps to its end.

Reads a silo matrix's per-stage table (``studies/silo_matrix.py`` writes ``stages.csv``)
and writes, per run, every attempt to reach the end of the opening's load path (t = 1,
the orifice's stress 0): the remaining way it started from, whether it converged and its
iterations, the opening's iterations and those spent in failed stages. Usage:

    python -m studies.opening_jumps docs/silo/matrix_combo/stages.csv OUT.csv
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path


def jumps(stages: list[dict]) -> dict:
    """One run's opening: its attempts at t = 1 and its work."""
    position, attempts, total, wasted = 0.0, [], 0, 0
    for stage in stages:
        if not stage["load"]:
            continue
        t, converged, iterations = float(stage["load"]), stage["converged"] == "True", \
            int(stage["iterations"])
        total += iterations
        wasted += 0 if converged else iterations
        if t == 1.0:
            attempts.append(f"{1 - position:.4g}:{'ok' if converged else 'failed'}:{iterations}")
        if converged:
            position = t
    failed = sum(attempt.split(":")[1] == "failed" for attempt in attempts)
    return {"end_attempts": " ".join(attempts), "failed_attempts": failed,
            "opening_iterations": total, "failed_stage_iterations": wasted}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stages", type=Path)
    parser.add_argument("out", type=Path)
    args = parser.parse_args()
    runs: dict[str, list[dict]] = defaultdict(list)
    with args.stages.open() as stream:
        for row in csv.DictReader(stream):
            runs[row["label"]].append(row)
    rows = [{"label": label, **jumps(stages)} for label, stages in runs.items()]
    with args.out.open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    opening = sum(r["opening_iterations"] for r in rows)
    wasted = sum(r["failed_stage_iterations"] for r in rows)
    print(f"{len(rows)} runs: {opening} opening iterations, {wasted} in failed stages "
          f"({100 * wasted / opening:.0f} %)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
