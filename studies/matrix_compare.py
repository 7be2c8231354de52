"""Two runs of the silo matrix side by side, cell by cell (outside the test run).

    PYTHONPATH=. python studies/matrix_compare.py BASE NEW [--out NEW/compare.csv]

BASE and NEW are docs folders of ``studies/silo_matrix_report.py`` (their matrix_*.csv).
Per cell: both statuses, Newton iterations, wall times and loads, and the rate's relative
change; printed per group with the totals over the cells that converged in both.
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

from studies.silo_before import write_csv


def cells(folder: Path) -> dict[str, dict]:
    rows = {}
    for path in sorted(folder.glob("matrix_*.csv")):
        with path.open() as stream:
            rows.update({r["label"]: r for r in csv.DictReader(stream)})
    return rows


def number(value: str) -> float | None:
    return float(value) if value not in ("", None) else None


def compared(base: dict[str, dict], new: dict[str, dict]) -> list[dict]:
    rows = []
    for label in sorted(base.keys() & new.keys()):
        b, n = base[label], new[label]
        rate_b, rate_n = number(b["mass_flow_rate"]), number(n["mass_flow_rate"])
        rows.append({"group": n["group"], "label": label,
                     "status_base": b["status"], "status_new": n["status"],
                     "its_base": b["newton_iterations"], "its_new": n["newton_iterations"],
                     "time_base_s": b["wall_time_s"], "time_new_s": n["wall_time_s"],
                     "load_base": b["load_mean"], "load_new": n["load_mean"],
                     "rate_change": None if rate_b is None or rate_n is None
                     else rate_n / rate_b - 1})
    return rows


def summary(rows: list[dict]) -> list[str]:
    groups = defaultdict(list)
    for r in rows:
        groups[r["group"]].append(r)
    lines = ["| group | converged (base / new) | Newton its, both converged (base / new) | "
             "wall time [s], both converged (base / new) | largest rate change |",
             "|---|---|---|---|---|"]
    for group, members in groups.items():
        both = [r for r in members if r["status_base"] == r["status_new"] == "converged"]
        its = [sum(int(r[k]) for r in both) for k in ("its_base", "its_new")]
        times = [sum(float(r[k]) for r in both) for k in ("time_base_s", "time_new_s")]
        change = max((abs(r["rate_change"]) for r in both), default=0.0)
        ok = [sum(r[k] == "converged" for r in members) for k in ("status_base", "status_new")]
        lines.append(f"| {group} | {ok[0]} / {ok[1]} of {len(members)} | {its[0]} / {its[1]} | "
                     f"{times[0]:.0f} / {times[1]:.0f} | {change:.1e} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("base", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    rows = compared(cells(args.base), cells(args.new))
    out = args.out or args.new / "compare.csv"
    write_csv(out, rows)
    print("\n".join(summary(rows)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
