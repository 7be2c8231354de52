"""The case files with dolfinx's kernel compile flags and with granflow's, alternately
(``solver.kernel_compile_flags``), outside the test run.

    PYTHONPATH=. python studies/kernel_flags.py [--out docs/decisions/kernel_flags.csv]
                                                [--repeats 2]

Each case file as shipped (error estimate and picture included), one `granflow run` each
(``studies.silo_before.run_one``), the two flag sets alternating so that both see the same
load. Per run: Newton iterations, the rate (every digit), the process's wall time and the
load. The first run of each flag set compiles its kernels; ``--repeats`` >= 2 times them
from the cache.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from solver.case import SolverOptions
from studies.kernel_blocks import DOLFINX_FLAGS
from studies.silo_before import ROOT, run_one, write_csv

CASES = ("cases/silo_flat.yaml", "cases/hopper.yaml", "cases/sandglass.yaml")
FLAGS = {"dolfinx": DOLFINX_FLAGS, "granflow": SolverOptions().kernel_compile_flags}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs/decisions/kernel_flags.csv")
    parser.add_argument("--runs", type=Path, default=Path("/tmp/granflow_kernel_flags"))
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args(argv)
    rows = []
    for repeat in range(args.repeats):
        for case in CASES:
            for name, flags in FLAGS.items():
                label = f"{Path(case).stem}_{name}_{repeat}"
                record = run_one(label, case, {"solver.kernel_compile_flags": flags}, args.runs)
                s = json.loads((args.runs / label / "summary.json").read_text())
                rows.append({"case": case, "flags": " ".join(flags), "repeat": repeat,
                             "status": s["status"], "newton_iterations": s["newton_iterations"],
                             "mass_flow_rate": repr(s.get("mass_flow_rate")),
                             "process_time_s": record["process_time_s"],
                             "load_mean": record["load_mean"], "load_max": record["load_max"]})
    write_csv(args.out, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
