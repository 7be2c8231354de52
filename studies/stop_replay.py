"""The eps walk's stop rule replayed over stored runs, outside the test run.

    PYTHONPATH=. python studies/stop_replay.py FOLDER ... [--out stop_replay.csv]

Every converged summary.json under the folders whose walk stopped by ``solver.accuracy``
(summary ``regularization``): the rates along its walk are fed to today's
``solver.quantities.RegularizationError`` stage by stage. A run whose recorded walk is a
prefix of what the rule would walk (the rule does not stop within it) would walk further
today; one where the rule stops earlier than the run did would stop sooner. Identical walks
(the same rates) count once. Writes one row per walk that the rule changes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from solver.quantities import RegularizationError
from studies.silo_before import write_csv


def stop_index(history: list[tuple[float, float]], accuracy: float) -> int | None:
    """The stage at which today's rule stops this walk (None: not within it)."""
    error = RegularizationError(accuracy)
    for i, (eps_hat, rate) in enumerate(history):
        if error.add(eps_hat, rate):
            return i
    return None


def walks(folders: list[Path]):
    """(summary path, accuracy, [(eps_hat, rate)]) of every converged walk, once each."""
    seen = set()
    for folder in folders:
        for path in sorted(folder.rglob("summary.json")):
            summary = json.loads(path.read_text())
            walk = summary.get("regularization")
            if summary.get("status") != "converged" or not isinstance(walk, dict) \
                    or not walk.get("accuracy"):
                continue
            history = list(zip(walk["eps_hat"], walk["mass_flow_rate"], strict=True))
            key = tuple(round(rate, 12) for _, rate in history)
            if key not in seen:
                seen.add(key)
                yield path, walk["accuracy"], history


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=Path("stop_replay.csv"))
    args = parser.parse_args(argv)
    rows, count = [], 0
    for path, accuracy, history in walks(args.folders):
        count += 1
        index = stop_index(history, accuracy)
        if index == len(history) - 1:
            continue
        (eps_hat, rate) = history[-1]
        rows.append({"run": str(path.parent.relative_to(path.parents[2])),
                     "stored_stop_eps_hat": eps_hat,
                     "stored_rate": repr(rate),
                     "today": "walks further" if index is None else
                     f"stops at eps_hat {history[index][0]:.3g}",
                     "rates": " ".join(f"{q:.6g}" for _, q in history),
                     "eps_hats": " ".join(f"{e:.3g}" for e, _ in history)})
    write_csv(args.out, rows)
    print(f"{count} distinct converged walks, {len(rows)} changed -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
