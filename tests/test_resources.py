"""The resource guard: the cell estimate before meshing, against the builders' meshes, and
the bound ``mesh.max_cells`` that validation enforces."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from mpi4py import MPI

from solver.case import CaseError, load_case, validate_case
from solver.resources import estimate

from granflow_cli import ROOT

CASES = sorted((ROOT / "cases").glob("*.yaml"))
CHUTE = ROOT / "cases" / "chute_fully_developed.yaml"


@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_cell_estimate_within_15_percent(path: Path):
    """Estimated against counted cells of the committed cases' meshes (measured: the
    chutes exact, silo -2.2 %, hopper +1.7 %)."""
    from solver.runs import chute_reference
    from solver.scenes import build_mesh

    case = load_case(path)
    reference = chute_reference(case) if case.geometry.kind == "chute" else None
    cells = build_mesh(case, MPI.COMM_WORLD, reference).num_cells()
    assert estimate(case).cells == pytest.approx(cells, rel=0.15)


@pytest.mark.parametrize("sizes", [{"cell_size": 1e-7, "wall_cell_size": 1e-7},
                                   {"wall_cell_size": 1e-9}], ids=["both", "wall"])
def test_size_typo_is_invalid_unless_allowed(sizes: dict):
    data = yaml.safe_load(CHUTE.read_text())
    data["mesh"].update(sizes)
    with pytest.raises(CaseError) as err:
        validate_case(data, "c.yaml")
    [line] = err.value.problems
    assert line.startswith("c.yaml: mesh: ") and "above mesh.max_cells = 500000" in line
    assert "GB of memory" in line and "unknowns" in line
    data["mesh"]["max_cells"] = 10**15                 # the user means it
    validate_case(data, "c.yaml")


def test_estimate_scales_with_the_sizes():
    """Halving both sizes of the default chute quadruples the cells (the wall band's share
    changes a little); a full domain doubles them."""
    data = yaml.safe_load(CHUTE.read_text())
    base = estimate(validate_case(data, "c")).cells
    data["mesh"] = {"cell_size": 5e-4, "wall_cell_size": 1.25e-4}
    assert estimate(validate_case(data, "c")).cells == pytest.approx(4 * base, rel=0.1)
    data["geometry"]["symmetry"] = False
    assert estimate(validate_case(data, "c")).cells == pytest.approx(8 * base, rel=0.1)
