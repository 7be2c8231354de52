"""`granflow reference` writes what a run writes; a killed run never looks complete."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from solver.output import OutputFolder, read_profile
from test_case_files import granflow

SUMMARY_KEYS = {"status", "newton_iterations", "wall_time_s", "dofs", "ranks", "mass_flow_rate",
                "parameters"}


def test_reference_command_writes_summary_and_profile(tmp_path: Path):
    result = granflow("reference", "cases/chute_fully_developed.yaml", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert SUMMARY_KEYS <= summary.keys() and summary["status"] == "converged"
    assert summary["parameters"]["geometry"]["width"] == 0.05
    profile = read_profile(tmp_path / "profile_mid.csv")
    assert list(profile)[:6] == ["x", "y", "u_x", "u_y", "pressure", "solid_fraction"]
    assert len(profile["x"]) == 201 and np.all(profile["u_y"] < 0)
    # the profile's own mass flow (trapezoid over the half width, x2) matches the input
    x, phi, u = profile["x"], profile["solid_fraction"], -profile["u_y"]
    flux = 2 * 2500.0 * np.sum(0.5 * (phi[1:] * u[1:] + phi[:-1] * u[:-1]) * np.diff(x))
    assert flux == pytest.approx(summary["mass_flow_rate"], rel=1e-3)
    assert not (tmp_path / ".partial").exists()


def test_run_replaces_previous_results(tmp_path: Path):
    (tmp_path / "profile_old.csv").write_text("stale\n")
    (tmp_path / "summary.json").write_text('{"status": "converged"}')
    folder = OutputFolder(tmp_path)
    folder.prepare()
    assert not (tmp_path / "summary.json").exists() and not (tmp_path / "profile_old.csv").exists()
    folder.path("profile_a.csv").write_text("x\n")
    # a run killed here leaves no summary, and no result outside .partial
    assert not (tmp_path / "summary.json").exists() and not (tmp_path / "profile_a.csv").exists()
    folder.publish({"status": "converged", "value": 1.0})
    assert (tmp_path / "profile_a.csv").exists()


def test_nan_never_published(tmp_path: Path):
    from solver.output import NonFiniteResult

    folder = OutputFolder(tmp_path)
    folder.prepare()
    with pytest.raises(NonFiniteResult):
        folder.publish({"status": "converged", "pressure": float("nan")})
    assert not (tmp_path / "summary.json").exists()
    folder.fail({"status": "failed", "reason": "diverged", "pressure": float("nan")})
    assert json.loads((tmp_path / "summary.json").read_text().replace("NaN", "null"))[
        "status"] == "failed"


def test_reference_refuses_silo(tmp_path: Path):
    case = tmp_path / "silo.yaml"
    case.write_text("name: s\ngeometry: {kind: silo, width: 0.1, height: 0.2, orifice_width: 0.02}\n"
                    "walls: {friction_angle_deg: 25}\n")
    result = granflow("reference", str(case), "--out", str(tmp_path / "o"))
    assert result.returncode == 2 and "geometry.kind" in result.stderr
