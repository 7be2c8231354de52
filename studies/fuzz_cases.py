"""Fuzzing campaign on the case schema (issue 13), outside the test run.

    python -m studies.fuzz_cases [--examples 5000] [--runs 40] [--seed 13] [--out docs/fuzz]

* Validation: ``--examples`` mutated committed cases (``studies.case_mutations``),
  each validated in this process as ``granflow validate`` does; a crash is an exception
  other than CaseError, a malformed or repeated error line, or a valid case holding a
  non-finite number.
* Runs: ``--runs`` valid-looking cases (one or two numbers of a committed case scaled,
  negated or replaced, on a coarse mesh with a 20 s walk) through ``granflow run`` in
  a child process each; a crash is an exit code other than 0, 2 and 3, a traceback,
  an exit without its reason, or no answer in ``RUN_TIMEOUT_S``.

Writes ``results.json`` (counts, the 40 keys rejected most, every crash with its example) and
``runs.csv`` (one row per run) into ``--out``; docs/fuzz/README.md says what the
campaigns found. Exit 1 if anything crashed.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import yaml
from hypothesis import HealthCheck, given, seed, settings

from studies.case_mutations import ROOT, answer, mutated_case, runnable_case

RUN_TIMEOUT_S = 300.0


def validation_campaign(examples: int, random_seed: int) -> dict[str, Any]:
    """Counts of valid and invalid answers, the keys rejected and every crash."""
    counts: Counter[str] = Counter()
    keys: Counter[str] = Counter()
    crashes: list[dict[str, Any]] = []

    @seed(random_seed)
    @settings(max_examples=examples, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(mutated_case())
    def check(example: tuple[str, Any, list[str]]) -> None:
        name, data, edits = example
        result = answer(data)
        counts["examples"] += 1
        counts["valid" if result.valid else "invalid"] += 1
        keys.update(line.split(": ")[1] for line in result.lines)
        if result.crash:
            crashes.append({"case": name, "edits": edits, "crash": result.crash})

    start = time.perf_counter()
    check()
    return {"examples": counts["examples"], "valid": counts["valid"],
            "invalid": counts["invalid"], "crashes": crashes,
            "distinct_rejected_keys": len(keys), "rejected_keys": dict(keys.most_common(40)),
            "seconds": time.perf_counter() - start}


def run_campaign(runs: int, random_seed: int) -> list[dict[str, Any]]:
    """One row per ``granflow run`` of a valid-looking case."""
    rows: list[dict[str, Any]] = []

    @seed(random_seed)
    @settings(max_examples=runs, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(runnable_case())
    def check(example: tuple[str, Any, list[str]]) -> None:
        rows.append(run_one(*example))
        print(f"[{len(rows)}/{runs}] {rows[-1]['case']} {rows[-1]['edits']}: exit "
              f"{rows[-1]['exit']} in {rows[-1]['seconds']:.1f} s", flush=True)

    check()
    return rows


def run_one(name: str, data: Any, edits: list[str]) -> dict[str, Any]:
    """``granflow run`` of one case in a child process, and whether it ended acceptably."""
    row: dict[str, Any] = {"case": name, "edits": "; ".join(edits)}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "case.yaml"
        path.write_text(yaml.safe_dump(data))
        start = time.perf_counter()
        try:
            result = subprocess.run([sys.executable, "-m", "solver.cli", "run", str(path),
                                     "--out", str(Path(tmp) / "out")], capture_output=True,
                                    text=True, timeout=RUN_TIMEOUT_S, cwd=ROOT,
                                    env=dict(os.environ, OMP_NUM_THREADS="1"))
        except subprocess.TimeoutExpired:
            return {**row, "exit": None, "seconds": RUN_TIMEOUT_S, "message": "",
                    "crash": f"no answer in {RUN_TIMEOUT_S:.0f} s"}
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    word = {0: "converged ", 2: "error ", 3: "failed "}.get(result.returncode)
    message = next((line for line in lines if word and line.startswith(word)), "")
    crash = ("traceback" if "Traceback" in result.stderr else
             f"exit {result.returncode}" if word is None else
             "no reason given" if not message else "")
    return {**row, "exit": result.returncode, "seconds": time.perf_counter() - start,
            "message": message.replace(tmp, "<tmp>"), "crash": crash}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=5000)
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--seed", type=int, default=13)
    parser.add_argument("--out", default=str(ROOT / "docs" / "fuzz"))
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    validation = validation_campaign(args.examples, args.seed)
    print(f"validation: {validation['examples']} examples, {validation['valid']} valid, "
          f"{len(validation['crashes'])} crashes, {validation['seconds']:.0f} s", flush=True)
    rows = run_campaign(args.runs, args.seed) if args.runs else []
    with (out / "runs.csv").open("w", newline="") as stream:
        writer = csv.DictWriter(stream, ["case", "edits", "exit", "seconds", "message", "crash"])
        writer.writeheader()
        writer.writerows(rows)
    exits = Counter(str(row["exit"]) for row in rows)
    run_crashes = [row for row in rows if row["crash"]]
    results = {"seed": args.seed, "validation": validation,
               "runs": {"count": len(rows), "exit_codes": dict(exits),
                        "crashes": run_crashes,
                        "seconds": sum(row["seconds"] for row in rows)},
               "load_average": os.getloadavg()}
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    print(f"runs: {len(rows)}, exit codes {dict(exits)}, {len(run_crashes)} crashes -> {out}")
    return 1 if validation["crashes"] or run_crashes else 0


if __name__ == "__main__":
    sys.exit(main())
