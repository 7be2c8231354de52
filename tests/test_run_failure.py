"""A solve that fails says why (exit 3) and leaves nothing that looks like a result."""

from __future__ import annotations

import json
from pathlib import Path

from granflow_cli import ROOT, granflow


def failing_case(tmp_path: Path, solver_section: str) -> Path:
    text = (ROOT / "cases" / "chute_fully_developed.yaml").read_text()
    case = tmp_path / "failing.yaml"
    case.write_text(text.replace("output:", f"solver: {solver_section}\noutput:"))
    return case


def assert_failed_cleanly(result, out: Path, words: str) -> dict:
    assert result.returncode == 3, result.stderr[-2000:]
    assert "Traceback" not in result.stderr
    assert words in result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and words in summary["reason"]
    assert not list(out.glob("solution*")) and not list(out.glob("profile_*.csv"))
    assert not (out / ".partial").exists()
    return summary


def test_time_limit_exit_3(tmp_path: Path):
    out = tmp_path / "out"
    (out).mkdir()
    (out / "profile_mid.csv").write_text("stale result of an earlier run\n")
    result = granflow(
        "run", str(failing_case(tmp_path, "{time_limit_s: 1.0e-3}")), "--out", str(out)
    )
    summary = assert_failed_cleanly(result, out, "time limit")
    assert summary["stage_reached"]["stage"] == 0


def test_no_convergence_exit_3(tmp_path: Path):
    """One Newton iteration per stage and no room to back off: the SNES reason is reported."""
    out = tmp_path / "out"
    section = "{newton: {max_iterations: 1}, continuation: {start: 1.0e-6, max_stages: 2}}"
    result = granflow("run", str(failing_case(tmp_path, section)), "--out", str(out))
    summary = assert_failed_cleanly(result, out, "maximum iterations")
    assert summary["newton"]["stages"] and not summary["newton"]["stages"][-1]["converged"]
