"""Bad input is exit 2 with one line naming the file and the key, never a traceback:
non-finite numbers, a mesh too large for the machine, an unreadable .msh file, an output
folder that cannot be created (the cell estimate: tests/test_resources.py)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import yaml

from solver.case import CaseError, validate_case

from granflow_cli import ROOT, granflow

CHUTE = ROOT / "cases" / "chute_fully_developed.yaml"


def chute_data() -> dict:
    return yaml.safe_load(CHUTE.read_text())


def one_error_line(result, source: str, key: str) -> str:
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error {source}: {key}: "), lines
    return lines[0]


@pytest.mark.parametrize("edit, key", [
    (lambda d: d["flow"].update(mass_flow_rate=float("inf")), "flow.mass_flow_rate"),
    (lambda d: d.update(gravity=[0.0, float("nan")]), "gravity[1]"),
    (lambda d: d["material"]["rheology"].update(I0=float("-inf")), "material.rheology.I0"),
    (lambda d: d.update(solver={"petsc_options": {"ksp_rtol": float("nan")}}),
     "solver.petsc_options.ksp_rtol"),
    (lambda d: d["output"]["profiles"][0].update(end=[float("inf"), 0.01]),
     "output.profiles[0].end[0]"),
], ids=["scalar", "tuple", "nested", "mapping", "profile"])
def test_non_finite_numbers_are_invalid(edit, key):
    data = chute_data()
    edit(data)
    with pytest.raises(CaseError) as err:
        validate_case(data, "c.yaml")
    assert err.value.problems == [f"c.yaml: {key}: {err.value.problems[0].split(': ', 2)[2]}"]
    assert "finite" in err.value.problems[0]


def test_inf_in_file_exit_2(tmp_path: Path):
    path = tmp_path / "inf.yaml"
    path.write_text(CHUTE.read_text().replace("mass_flow_rate: 20.0", "mass_flow_rate: .inf"))
    result = granflow("validate", str(path))
    assert "finite number" in one_error_line(result, str(path), "flow.mass_flow_rate")


def test_huge_mesh_rejected_quickly(tmp_path: Path):
    """mesh.cell_size 1e-7 m (and the wall size) on the default chute: ~1e11 cells."""
    path = tmp_path / "huge.yaml"
    path.write_text(CHUTE.read_text().replace("cell_size: 1.0e-3", "cell_size: 1.0e-7")
                    .replace("wall_cell_size: 2.5e-4", "wall_cell_size: 1.0e-7"))
    start = time.perf_counter()
    result = granflow("run", str(path), "--out", str(tmp_path / "out"))
    assert time.perf_counter() - start < 30
    line = one_error_line(result, str(path), "mesh")
    assert "about 1e+11 cells" in line and "GB of memory" in line and "mesh.max_cells" in line
    assert not (tmp_path / "out").exists()
    data = yaml.safe_load(path.read_text())
    data["mesh"]["max_cells"] = 10**12                  # the bound the user may raise
    validate_case(data, "huge.yaml")


def test_petsc_option_that_petsc_refuses_exit_2(tmp_path: Path):
    """An option PETSc cannot set up (a viewer option given a boolean) is the user's key,
    not a traceback: exit 2, the run's progress lines and then one error line."""
    data = chute_data()
    data["solver"] = {"petsc_options": {"ksp_converged_reason": True}}
    path = tmp_path / "options.yaml"
    path.write_text(yaml.safe_dump(data))
    result = granflow("run", str(path), "--out", str(tmp_path / "out"))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("error ")]
    assert len(errors) == 1, result.stderr[-2000:]
    assert errors[0].startswith(f"error {path}: solver.petsc_options: PETSc refuses these "
                                "options: Unsupported viewer true")
    assert not (tmp_path / "out").exists()


def test_compile_flag_the_compiler_refuses_exit_2(tmp_path: Path):
    """A kernel flag the C compiler refuses is the user's key: exit 2, one error line, no
    traceback (nor the half-built problem's at exit), no output folder."""
    data = chute_data()
    data["solver"] = {"kernel_compile_flags": ["-O2", "-fno-such-flag"]}
    path = tmp_path / "flags.yaml"
    path.write_text(yaml.safe_dump(data))
    result = granflow("run", str(path), "--out", str(tmp_path / "out"))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("error ")]
    assert errors == [f"error {path}: solver.kernel_compile_flags: the C compiler fails with "
                      "['-O2', '-fno-such-flag'] (its message is above)"], result.stderr[-2000:]
    assert not (tmp_path / "out").exists()


def test_unreadable_msh_exit_2(tmp_path: Path):
    (tmp_path / "bad.msh").write_text("this is not a gmsh file\n")
    data = chute_data()
    data.pop("flow")
    data["geometry"] = {"kind": "msh", "file": "bad.msh", "boundaries": {"wall": ["wall"]}}
    path = tmp_path / "msh.yaml"
    path.write_text(yaml.safe_dump(data))
    assert granflow("validate", str(path)).returncode == 0      # the file exists
    line = one_error_line(granflow("run", str(path), "--out", str(tmp_path / "out")),
                          str(path), "geometry.file")
    assert "gmsh cannot read" in line and "bad.msh" in line


@pytest.mark.parametrize("use_out", [True, False], ids=["--out", "output.dir"])
def test_output_folder_below_a_file_exit_2(tmp_path: Path, use_out: bool):
    (tmp_path / "file").write_text("")
    folder = tmp_path / "file" / "out"
    data = chute_data()
    data["output"]["dir"] = str(folder)
    path = tmp_path / "case.yaml"
    path.write_text(yaml.safe_dump(data))
    result = granflow("run", str(path), *(["--out", str(folder)] if use_out else []))
    line = one_error_line(result, str(path), "--out" if use_out else "output.dir")
    assert f"cannot create the output folder {folder}: {tmp_path / 'file'} is a file" in line
