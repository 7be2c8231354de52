"""`granflow reference` writes what a run writes (the output folder:
tests/test_output_folder.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from solver.output import read_profile

from granflow_cli import granflow

SUMMARY_KEYS = {
    "status",
    "newton_iterations",
    "wall_time_s",
    "dofs",
    "ranks",
    "mass_flow_rate",
    "parameters",
}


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


def test_reference_refuses_silo(tmp_path: Path):
    case = tmp_path / "silo.yaml"
    case.write_text(
        "name: s\ngeometry: {kind: silo, width: 0.1, height: 0.2, orifice_width: 0.02}\n"
        "walls: {friction_angle_deg: 25}\n"
    )
    result = granflow("reference", str(case), "--out", str(tmp_path / "o"))
    assert result.returncode == 2 and "geometry.kind" in result.stderr
