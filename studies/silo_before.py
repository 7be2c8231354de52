"""Issue 12, "before" half: how today's solver walks the silo, the hopper and Basilisk's
sandglass (cases/sandglass.yaml at its six published orifices).

    PYTHONPATH=. .venv/bin/python studies/silo_before.py            # run all, write docs
    PYTHONPATH=. .venv/bin/python studies/silo_before.py --only sandglass_W0.31325
    PYTHONPATH=. .venv/bin/python studies/silo_before.py --reuse    # tables from the runs there
    PYTHONPATH=. .venv/bin/python studies/silo_before.py --docs docs/silo/after   # the new solver

Every run is one `granflow run` in its own process (OMP_NUM_THREADS=1), one at a time, into
`<runs>/<label>/` (default results/silo_before/); its case file, with the study's overrides,
is written to `<runs>/cases/<label>.yaml` first. The 1-minute load average is sampled before,
every 10 s during and after each run. From each summary.json the script keeps status,
reason, attempts (summary `attempts` where the solver writes it, else 1 + the new walks
after pressure on the orifice), newton_iterations, cost_in_linear_solves, dofs,
wall_time_s, mass_flow_rate and the per-stage table `newton.stages`, and writes into
`<docs>/` (default docs/silo/before/):

- runs.csv: one row per run;
- stages.csv: one row per continuation stage per run;
- README.md: the tables between the `<!-- tables -->` markers (text outside them is kept).

Basilisk's published rates are read from docs/silo/sandglass/published_WQ.csv.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED = ROOT / "docs/silo/sandglass/published_WQ.csv"
# Basilisk's six orifices (half-widths W of the hole; granflow orifice_width = 2 W)
HALF_WIDTHS = [0.157, 0.235125, 0.31325, 0.391375, 0.4695, 0.547625]
SANDGLASS_TIME_LIMIT_S = 600.0
BEGIN, END = "<!-- tables:begin -->", "<!-- tables:end -->"


def runs() -> list[tuple[str, str, dict]]:
    """(label, case file, overrides as {dotted.key: value})."""
    out = [("silo_flat", "cases/silo_flat.yaml", {}),
           ("hopper", "cases/hopper.yaml", {})]
    for w in HALF_WIDTHS:
        out.append((f"sandglass_W{w:g}", "cases/sandglass.yaml",
                    {"geometry.orifice_width": round(2 * w, 10),
                     "solver.time_limit_s": SANDGLASS_TIME_LIMIT_S}))
    return out


def with_overrides(data: dict, overrides: dict) -> dict:
    for key, value in overrides.items():
        node = data
        *path, last = key.split(".")
        for part in path:
            node = node.setdefault(part, {})
        node[last] = value
    return data


class LoadSampler:
    """The 1-minute load average before, every ``every`` s during and after a run."""

    def __init__(self, every: float = 10.0):
        self.every, self.samples = every, []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _loop(self) -> None:
        while not self._stop.wait(self.every):
            self.samples.append(os.getloadavg()[0])

    def __enter__(self):
        self.before = os.getloadavg()[0]
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.after = os.getloadavg()[0]
        self.samples.append(self.after)
        self.max = max([self.before, *self.samples])
        self.mean = sum(self.samples) / len(self.samples)


def run_one(label: str, case_file: str, overrides: dict, runs_dir: Path) -> dict:
    data = yaml.safe_load((ROOT / case_file).read_text())
    data = with_overrides(data, overrides)
    case_dir = runs_dir / "cases"
    case_dir.mkdir(parents=True, exist_ok=True)
    case_path = case_dir / f"{label}.yaml"
    case_path.write_text(yaml.safe_dump(data, sort_keys=False))
    out = runs_dir / label
    if out.exists():        # no stale summary.json from an earlier run of this label
        shutil.rmtree(out)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    granflow = Path(sys.executable).with_name("granflow")
    command = [str(granflow), "run", str(case_path), "--out", str(out)]
    print(f"[{time.strftime('%H:%M:%S')}] {label}: {' '.join(command)}", flush=True)
    start = time.perf_counter()
    with LoadSampler() as load, open(runs_dir / f"{label}.log", "w") as log:
        code = subprocess.call(command, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    elapsed = time.perf_counter() - start
    record = {"label": label, "exit_code": code, "process_time_s": round(elapsed, 2),
              "load_before": load.before, "load_after": load.after,
              "load_mean": round(load.mean, 2), "load_max": load.max,
              "finished": time.strftime("%Y-%m-%d %H:%M:%S")}
    (out / "study_run.json").write_text(json.dumps(record, indent=1))
    print(f"    exit {code}, {elapsed:.1f} s, load {load.before:.2f} -> {load.after:.2f}",
          flush=True)
    return record


def published() -> dict[float, float]:
    with PUBLISHED.open() as stream:
        return {round(float(r["W"]), 6): float(r["Q"]) for r in csv.DictReader(stream)}


def collect(label: str, case_file: str, overrides: dict, runs_dir: Path,
            basilisk: dict[float, float]) -> tuple[dict, list[dict]]:
    out = runs_dir / label
    run = json.loads((out / "study_run.json").read_text())
    summary_path = out / "summary.json"
    s = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    new_walks = s.get("new_walks_after_pressure_on_orifice")
    attempts = s.get("attempts", None if new_walks is None else 1 + new_walks)
    stages = s.get("newton", {}).get("stages", [])
    geometry = s.get("parameters", {}).get("geometry", {})
    opening = geometry.get("orifice_width", geometry.get("outlet_width"))
    half = round(opening / 2, 6) if opening is not None else None
    reached = s.get("stage_reached") or {}
    row = {
        "label": label, "case": case_file, "opening_width": opening,
        "status": s.get("status", "no summary"), "reason": s.get("reason", ""),
        "exit_code": run["exit_code"], "attempts": attempts, "new_walks": new_walks,
        "newton_iterations": s.get("newton_iterations"),
        "stages": len(stages),
        "converged_stages": sum(1 for st in stages if st.get("converged")),
        "final_eps_hat": s.get("newton", {}).get("final_eps_hat"),
        "stage_reached_eps_hat": reached.get("eps_hat"),
        "cost_in_linear_solves": s.get("cost_in_linear_solves"),
        "linear_solve_time_s": s.get("linear_solve_time_s"),
        "dofs": s.get("dofs"), "wall_time_s": s.get("wall_time_s"),
        "process_time_s": run["process_time_s"],
        "mass_flow_rate": s.get("mass_flow_rate"),
        "outflow_solid_fraction": s.get("outflow_solid_fraction"),
        "pressure_min": s.get("pressure_min"),
        "basilisk_Q_published": basilisk.get(half) if label.startswith("sandglass") else None,
        "load_before": round(run["load_before"], 2), "load_mean": round(run["load_mean"], 2),
        "load_max": round(run["load_max"], 2), "load_after": round(run["load_after"], 2),
        "finished": run["finished"],
    }
    stage_rows = [{"label": label, "stage": st.get("stage"), "eps_hat": st.get("eps_hat"),
                   "eps_u_hat": st.get("eps_u_hat"), "load": st.get("load"),
                   "converged": st.get("converged"), "iterations": st.get("iterations"),
                   "reason": st.get("reason")} for st in stages]
    return row, stage_rows


def write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        return
    with path.open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


def fmt(value, spec: str = "") -> str:
    if value is None or value == "":
        return "-"
    return format(value, spec) if spec else str(value)


def stage_table(label: str, stages: list[dict]) -> list[str]:
    lines = ["| stage | eps_hat | load | converged | iterations |", "|---|---|---|---|---|"]
    for st in stages:
        if st["label"] != label:
            continue
        load = "walk" if st["load"] is None else f"{st['load']:.3g}"
        lines.append(f"| {st['stage']} | {st['eps_hat']:.3g} | {load} | "
                     f"{'yes' if st['converged'] else 'no'} | {st['iterations']} |")
    return lines


def per_eps_table(labels: list[tuple[str, str]], stages: list[dict]) -> list[str]:
    """Newton iterations summed over all stages at each eps_hat (failed stages and the
    orifice-opening load path included), one column per run, largest eps first."""
    eps = sorted({f"{st['eps_hat']:.3g}" for st in stages
                  if st["label"] in dict(labels)}, key=float, reverse=True)
    lines = ["| eps_hat | " + " | ".join(title for _, title in labels) + " |",
             "|---|" + "---|" * len(labels)]
    for e in eps:
        cells = []
        for label, _ in labels:
            mine = [st for st in stages if st["label"] == label and f"{st['eps_hat']:.3g}" == e]
            if not mine:
                cells.append("-")
                continue
            its = sum(st["iterations"] for st in mine)
            failed = sum(1 for st in mine if not st["converged"])
            opening = sum(1 for st in mine if st["load"] is not None)
            note = [f"{len(mine)} stages"] if len(mine) > 1 else []
            note += [f"{failed} failed"] if failed else []
            note += [f"{opening} on the opening path"] if opening else []
            cells.append(f"{its}" + (f" ({', '.join(note)})" if note else ""))
        lines.append(f"| {e} | " + " | ".join(cells) + " |")
    return lines


def tables(rows: list[dict], stages: list[dict]) -> str:
    by = {r["label"]: r for r in rows}
    out = ["### Runs", "",
           "| run | status | attempts | Newton its | stages (converged) | cost [solves] | dofs "
           "| wall [s] | rate | load 1-min (before / max / after) |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cost = fmt(r["cost_in_linear_solves"], ".0f")
        rate = fmt(r["mass_flow_rate"], ".6g")
        out.append(f"| {r['label']} | {r['status']} | {fmt(r['attempts'])} | "
                   f"{fmt(r['newton_iterations'])} | {r['stages']} ({r['converged_stages']}) | "
                   f"{cost} | {fmt(r['dofs'])} | {fmt(r['wall_time_s'], '.1f')} | {rate} | "
                   f"{r['load_before']:.2f} / {r['load_max']:.2f} / {r['load_after']:.2f} |")
    out += ["", "Failure reasons:", ""]
    failed = [r for r in rows if r["status"] != "converged"]
    out += [f"- {r['label']}: {r['reason']}" for r in failed] or ["- none"]
    out += ["", "### Sandglass: granflow against Basilisk's published table", "",
            "| half-width W | orifice 2W | granflow Q | Basilisk Q (published, LEVEL 7) "
            "| granflow / Basilisk - 1 | Newton its | wall [s] | load 1-min (before / max) |",
            "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if not r["label"].startswith("sandglass"):
            continue
        q = r["mass_flow_rate"] if r["status"] == "converged" else None
        ratio = "-" if q is None or r["basilisk_Q_published"] is None else \
            f"{q / r['basilisk_Q_published'] - 1:+.1%}"
        shown = f"{q:.4f}" if q is not None else f"failed: {r['reason']}"
        out.append(f"| {r['opening_width'] / 2:g} | {r['opening_width']:g} | {shown} | "
                   f"{fmt(r['basilisk_Q_published'], '.4f')} | {ratio} | "
                   f"{fmt(r['newton_iterations'])} | {fmt(r['wall_time_s'], '.1f')} | "
                   f"{r['load_before']:.2f} / {r['load_max']:.2f} |")
    compared = [(label, title) for label, title in
                [("silo_flat", "cases/silo_flat.yaml"), ("hopper", "cases/hopper.yaml"),
                 ("sandglass_W0.31325", "sandglass, orifice 0.6265")] if label in by]
    out += ["", "### Newton iterations per eps_hat (all stages at that eps_hat)", ""]
    out += per_eps_table(compared, stages)
    for label, title in compared:
        if label in by:
            out += ["", f"### Iterations per continuation stage: {title}", "",
                    "`load`: position on the orifice-opening load path (`walk`: the eps walk "
                    "at full load).", ""]
            out += stage_table(label, stages)
    return "\n".join(out)


def write_readme(path: Path, text: str) -> None:
    block = f"{BEGIN}\n{text}\n{END}"
    if path.exists():
        old = path.read_text()
        if BEGIN in old and END in old:
            head, rest = old.split(BEGIN, 1)
            tail = rest.split(END, 1)[1]
            path.write_text(head + block + tail)
            return
    path.write_text("# Silo solver, measurements\n\nGenerated by `studies/silo_before.py`.\n\n"
                    + block + "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", default="results/silo_before", help="run folders")
    parser.add_argument("--docs", default="docs/silo/before", help="CSV and README folder")
    parser.add_argument("--only", nargs="*", help="labels to run (the tables use all found)")
    parser.add_argument("--reuse", action="store_true", help="run nothing, tables only")
    args = parser.parse_args(argv)
    runs_dir, docs = ROOT / args.runs, ROOT / args.docs
    runs_dir.mkdir(parents=True, exist_ok=True)
    docs.mkdir(parents=True, exist_ok=True)
    plan = runs()
    if not args.reuse:
        for label, case_file, overrides in plan:
            if args.only and label not in args.only:
                continue
            run_one(label, case_file, overrides, runs_dir)
    basilisk = published()
    rows, stage_rows = [], []
    for label, case_file, overrides in plan:
        if (runs_dir / label / "study_run.json").exists():
            row, st = collect(label, case_file, overrides, runs_dir, basilisk)
            rows.append(row)
            stage_rows += st
    write_csv(docs / "runs.csv", rows)
    write_csv(docs / "stages.csv", stage_rows)
    write_readme(docs / "README.md", tables(rows, stage_rows))
    print(f"wrote {docs / 'runs.csv'}, {docs / 'stages.csv'}, {docs / 'README.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
