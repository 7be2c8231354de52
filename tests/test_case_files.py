"""Case files: the malformed ones are rejected (exit 2, one line naming the key), the
shipped ones pass."""

from __future__ import annotations

from pathlib import Path

import pytest

from granflow_cli import ROOT, granflow

INVALID = sorted((ROOT / "tests" / "invalid_cases").glob("*.yaml"))


def expected_key(path: Path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# expect: "), f"{path.name} must say which key it breaks"
    return first.removeprefix("# expect: ")


def test_enough_malformed_cases():
    assert len(INVALID) >= 20


@pytest.mark.parametrize("path", INVALID, ids=[p.stem for p in INVALID])
def test_malformed_case_rejected(path: Path):
    result = granflow("validate", str(path.relative_to(ROOT)))
    assert result.returncode == 2, result.stdout + result.stderr
    assert "Traceback" not in result.stderr + result.stdout
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines and all(line.startswith("error ") for line in lines)
    assert any(
        str(path.relative_to(ROOT)) in line and expected_key(path) in line for line in lines
    ), lines


def test_several_problems_one_line_each(tmp_path: Path):
    case = tmp_path / "two.yaml"
    case.write_text(
        "name: two\ngeometry: {kind: chute, width: -1, length: 0.02}\n"
        "walls: {friction_angle_deg: 25}\nflow: {mass_flow_rate: -1}\nextra: 1\n"
    )
    lines = granflow("validate", str(case)).stderr.strip().splitlines()
    assert len(lines) == 3
    assert {"geometry.width", "flow.mass_flow_rate", "extra"} == {
        line.split(": ")[1] for line in lines
    }


def test_missing_file_and_run_of_invalid_case(tmp_path: Path):
    result = granflow("validate", str(tmp_path / "nope.yaml"))
    assert result.returncode == 2 and "file not found" in result.stderr
    result = granflow("run", str(INVALID[0]))
    assert result.returncode == 2 and "Traceback" not in result.stderr


def test_sliding_plug_is_a_warning(tmp_path: Path):
    case = tmp_path / "plug.yaml"
    case.write_text(
        "name: plug\ngeometry: {kind: chute, width: 0.05, length: 0.02}\n"
        "walls: {friction_angle_deg: 20.0}\nflow: {mass_flow_rate: 20}\n"
    )
    result = granflow("validate", str(case))
    assert result.returncode == 0
    assert (
        "warning" in result.stderr
        and "walls.friction_angle_deg" in result.stderr
        and "plug" in result.stderr
    )


@pytest.mark.parametrize("path", sorted((ROOT / "cases").glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_cases_are_valid(path: Path):
    result = granflow("validate", str(path.relative_to(ROOT)))
    assert result.returncode == 0, result.stderr


def test_custom_rheology_equals_preset(tmp_path: Path):
    """The documented way to supply F, G: the preset written out by hand is the same model."""
    from solver.case import load_case

    case = tmp_path / "custom.yaml"
    case.write_text(
        "name: c\ngeometry: {kind: chute, width: 0.05, length: 0.02}\n"
        "walls: {friction_angle_deg: 25}\nflow: {mass_flow_rate: 20}\n"
        "material: {rheology: {model: custom, F: '(phi_max - phi)/(phi_max - phi_min)',"
        " G: 'mu_s + (mu_2 - mu_s)/(I0/phit + 1)',"
        " F_inverse: 'phi_max - I*(phi_max - phi_min)'}}\n"
    )
    custom = load_case(case).material.rheology.build()
    preset = load_case(ROOT / "cases" / "chute_fully_developed.yaml").material.rheology.build()
    import numpy as np

    phi = np.linspace(0.45, 0.5999, 50)
    np.testing.assert_allclose(custom.G(phi), preset.G(phi), rtol=1e-14)
    np.testing.assert_allclose(custom.F(phi), preset.F(phi), rtol=1e-14)
