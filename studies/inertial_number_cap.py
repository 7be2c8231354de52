"""The inertial number's cap against a hopper's uniqueness and rate (session 18).

    PYTHONPATH=. .venv/bin/python studies/inertial_number_cap.py [--reuse] \
        [--runs results/inertial_number_cap] [--docs docs/silo/inertial_number_cap]

Each run is one `granflow run` (``studies.silo_before.run_one``: case file, log and load
average under ``--runs``), cases/hopper.yaml with its accuracy stop unless a row says
otherwise, at ``solver.regularization.inertial_number_cap`` I_max, opened two ways: by the
step control alone (path ``P0``, the default) and by halving steps to one outlet floor
(``K1``, ``opening_last_step_floors: 1``, session 17). A discrete solution that is unique
ends both paths at the same rate to round-off. Rows:

- ``paths``: I_max = 1.5, 2, 3, 4, 5 at half-angles 15, 30, 45, 52.5 deg, both paths;
  no-slip walls at 30 deg and the conical hopper (cases/hopper_conical.yaml) at 22.5 deg,
  I_max 1.5 and 3, both paths;
- ``angles``: I_max = 2 and 3 at 15 ... 75 deg by the default path.

Writes ``<docs>/runs.csv`` (one row per run: the study's fields and those of
``studies.silo_matrix.row``) and ``<docs>/rate_against_cap.png`` (the rate against I_max,
both paths, per angle).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from studies.silo_before import ROOT, run_one  # noqa: E402
from studies.silo_matrix import QUIET, row  # noqa: E402

PATHS = {"P0": {}, "K1": {"solver.load_continuation.opening_last_step_floors": 1}}
CAP = "solver.regularization.inertial_number_cap"
ALL_ANGLES = (15, 20, 22.5, 25, 27.5, 30, 32.5, 35, 37.5, 40, 45, 52.5, 60, 67.5, 75)


def label(case: str, variant: str, cap: float, angle: float, path: str) -> str:
    return f"{Path(case).stem}_{variant}_cap{cap:g}_{angle:g}deg_{path}"


def runs() -> list[tuple[str, str, dict, dict]]:
    """(label, case file, overrides, row fields) of every run of the study."""
    grid = [("cases/hopper.yaml", "coulomb", {}, c, a, p)
            for c in (1.5, 2, 3, 4, 5) for a in (15, 30, 45, 52.5) for p in PATHS]
    grid += [(case, variant, extra, c, angle, p)
             for case, variant, extra, angle in (
                 ("cases/hopper.yaml", "noslip", {"walls": {"no_slip": True}}, 30),
                 ("cases/hopper_conical.yaml", "coulomb", {}, 22.5))
             for c in (1.5, 3) for p in PATHS]
    grid += [("cases/hopper.yaml", "coulomb", {}, c, a, "P0")
             for c in (2, 3) for a in ALL_ANGLES]
    out, seen = [], set()
    for case, variant, extra, cap, angle, path in grid:
        name = label(case, variant, cap, angle, path)
        if name in seen:
            continue
        seen.add(name)
        overrides = {**QUIET, **extra, **PATHS[path], CAP: cap,
                     "geometry.half_angle_deg": angle}
        out.append((name, case, overrides, {"case": case, "walls": variant, "cap": cap,
                                            "half_angle_deg": angle, "path": path}))
    return out


def plot(rows: list[dict], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    hopper = [r for r in rows if r["case"] == "cases/hopper.yaml" and r["walls"] == "coulomb"
              and r["status"] == "converged"]
    for i, angle in enumerate((15, 30, 45, 52.5)):
        for opening, marker in (("P0", "o"), ("K1", "x")):
            pts = sorted((r["cap"], r["mass_flow_rate"]) for r in hopper
                         if r["half_angle_deg"] == angle and r["path"] == opening)
            if pts:
                ax.plot(*zip(*pts), marker=marker, color=f"C{i}",
                        ls="-" if opening == "P0" else ":",
                        label=f"{angle:g} deg, {'default' if opening == 'P0' else 'halving'}")
    ax.axvline(3, color="0.6", lw=0.8)
    ax.set_xlabel("inertial number cap I_max")
    ax.set_ylabel("discharge rate [kg/(m s)]")
    ax.set_title("cases/hopper.yaml: the rate by two opening paths")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=ROOT / "results" / "inertial_number_cap")
    parser.add_argument("--docs", type=Path, default=ROOT / "docs" / "silo" / "inertial_number_cap")
    parser.add_argument("--reuse", action="store_true", help="tables from the runs there")
    parser.add_argument("--missing", action="store_true", help="run only the runs not there")
    args = parser.parse_args()
    rows = []
    for name, case, overrides, fields in runs():
        done = (args.runs / name / "study_run.json").exists()
        if not (args.reuse or (args.missing and done)):
            run_one(name, case, overrides, args.runs)
        if (args.runs / name / "study_run.json").exists():
            rows.append({**fields, **row("inertial_number_cap", name, overrides, args.runs, {})})
    args.docs.mkdir(parents=True, exist_ok=True)
    with (args.docs / "runs.csv").open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    plot(rows, args.docs / "rate_against_cap.png")
    print(f"{len(rows)} runs -> {args.docs}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
