"""The work-precision benchmark's machinery (studies/work_precision.py) on a tiny
grid: one subprocess run, CSV and PNG written; the Pareto front on rows with a known front."""

from __future__ import annotations

import csv
import math

from studies import work_precision as wp


def _row(time_s: float, error: float, status: str = "converged") -> dict:
    return {"status": status, "wall_time_s": time_s, "velocity_l2_relative_error": error}


def test_pareto_front_known_answer():
    rows = [_row(1.0, 1e-2), _row(2.0, 2e-2), _row(3.0, 1e-3), _row(0.5, 1e-5, "failed"),
            _row(4.0, 1e-3), _row(5.0, 1e-4)]
    assert wp.pareto_front(rows, "wall_time_s") == [0, 2, 5]


def test_benchmark_smoke(tmp_path):
    grid = {"cell_size": (2e-3,), "wall_refinement": (1,), "element": ("taylor_hood",),
            "shear_rate_eps": (1e-3,)}
    result = wp.run(tmp_path, grid, None, time_cap_s=10.0, warm_up=False, say=lambda s: None)
    with (tmp_path / "work_precision.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 1 and tuple(rows[0]) == wp.CSV_COLUMNS
    row = rows[0]
    assert row["status"] == "converged"
    assert row["pareto_solve_time"] == row["pareto_wall_time"] == "True"
    assert 0 < float(row["velocity_l2_relative_error"]) < 1e-2      # coarse, eps = 1e-3
    assert float(row["peak_memory_mb"]) > 50 and int(row["dofs"]) > 0
    assert float(row["wall_time_s"]) >= float(row["solve_time_s"]) > 0
    assert (tmp_path / "work_precision.png").stat().st_size > 10_000
    assert result["fronts"] == {"solve_time_s": [0], "wall_time_s": [0]}
    assert not math.isnan(result["rows"][0]["wall_time_s"])
