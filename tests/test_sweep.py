"""`granflow sweep`: settings, validation (exit 2), a chute series serial and on 2 ranks,
and the warm start of a silo series against cold runs."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
from mpi4py import MPI

from solver.case import Case, CaseError, load_case
from solver.reference import threshold_mass_flow_rate
from solver.simulate import run_case
from solver.sweep import Setting, run_sweep, sweep_cases

from granflow_cli import ROOT, granflow

CHUTE = ROOT / "cases" / "chute_fully_developed.yaml"
SILO = ROOT / "cases" / "silo_flat.yaml"


def read_rows(path: Path) -> list[dict[str, str]]:
    with path.open() as stream:
        return list(csv.DictReader(stream))


def test_setting_parse():
    setting = Setting.parse("walls.friction_angle_deg=22, 25.5,28")
    assert setting.key == "walls.friction_angle_deg" and setting.values == (22, 25.5, 28)
    assert Setting.parse("output.vtk=false,true").values == (False, True)
    for bad in ("walls.friction_angle_deg", "=1,2", "a..b=1", "walls.x=1,,2", "a=[1"):
        with pytest.raises(ValueError, match="--set"):
            Setting.parse(bad)


def test_product_order_and_invalid_values():
    case = load_case(CHUTE)
    cases = sweep_cases(
        case,
        "c.yaml",
        [
            Setting.parse("walls.friction_angle_deg=24,25"),
            Setting.parse("flow.mass_flow_rate=15,20"),
        ],
    )
    assert [combo for combo, _ in cases] == [
        {"walls.friction_angle_deg": a, "flow.mass_flow_rate": m}
        for a in (24, 25)
        for m in (15, 20)
    ]
    assert cases[3][1].walls.friction_angle_deg == 25 and cases[3][1].flow.mass_flow_rate == 20
    with pytest.raises(CaseError) as err:
        sweep_cases(case, "c.yaml", [Setting.parse("walls.friction_angle_deg=25,40,45")])
    assert [p.split(": ")[1] for p in err.value.problems] == [
        "--set walls.friction_angle_deg=40",
        "--set walls.friction_angle_deg=45",
    ]
    assert all("walls.friction_angle_deg: tan(delta)" in p for p in err.value.problems)
    with pytest.raises(
        CaseError, match="c.yaml: --set mesh.cell_sise=0.001: mesh.cell_sise: unknown key"
    ):
        sweep_cases(case, "c.yaml", [Setting.parse("mesh.cell_sise=1e-3")])


@pytest.mark.parametrize(
    "args, expected",
    [
        (
            ["--set", "walls.friction_angle_deg=25,40"],
            "--set walls.friction_angle_deg=40: walls.friction_angle_deg: tan(delta)",
        ),
        (["--set", "flow.mass_flow_rate"], "expected key.path=v1,v2"),
    ],
)
def test_cli_rejects_bad_settings(tmp_path, args, expected):
    result = granflow("sweep", str(CHUTE), *args, "--out", str(tmp_path), timeout=900)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0] and str(CHUTE) in lines[0]
    assert "Traceback" not in result.stderr and not (tmp_path / "sweep.csv").exists()


def coarse_chute(tmp_path: Path) -> Path:
    """The default chute on a coarse mesh, with flow rates set by the test."""
    data = load_case(CHUTE).model_dump(mode="json")
    data["mesh"].update(cell_size=2.5e-3, wall_cell_size=5e-4)
    data["output"] = {"vtk": False, "profiles": []}
    path = tmp_path / "chute.yaml"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.mpi
def test_chute_sweep_one_and_two_ranks(tmp_path):
    """A flow-rate series in the slip branch: every run matches the exact 1D solution,
    imposes its flow rate, and 2 ranks give the serial CSV."""
    case = load_case(CHUTE)
    rheology = case.material.rheology.build()
    threshold = threshold_mass_flow_rate(
        rheology, 1e-3, 2500.0, 9.81, 0.025, math.tan(math.radians(25.0))
    )
    rates = [round(f * threshold, 3) for f in (1.5, 3.0)]
    case_file = coarse_chute(tmp_path)
    setting = "flow.mass_flow_rate=" + ",".join(map(str, rates))
    tables = {}
    for ranks in (1, 2):
        out = tmp_path / f"ranks{ranks}"
        result = granflow("sweep", str(case_file), "--set", setting, "--out", str(out),
                          ranks=ranks, timeout=900)
        assert result.returncode == 0, result.stderr[-3000:]
        tables[ranks] = read_rows(out / "sweep.csv")
        assert len(tables[ranks]) == len(rates)
        for row, rate in zip(tables[ranks], rates, strict=True):
            assert row["status"] == "converged" and int(row["ranks"]) == ranks
            assert float(row["mass_flow_rate"]) == pytest.approx(rate, rel=1e-8)
            assert float(row["chute_vs_1d.velocity_l2_relative_error"]) < 1e-3
            assert (
                json.loads((out / row["run"] / "summary.json").read_text())["status"] == "converged"
            )
        assert tables[ranks][1]["warm_start.skipped"] == "the 1D guess is better"
    for serial, parallel in zip(tables[1], tables[2], strict=True):
        for key in ("end_normal_stress", "chute_vs_1d.slip_velocity"):
            assert float(parallel[key]) == pytest.approx(float(serial[key]), rel=1e-8), key


def small_silo(surcharge: float) -> Case:
    data = load_case(SILO).model_dump(mode="json")
    data["geometry"]["height"] = 0.1
    data["top"]["surcharge"] = surcharge
    # to the final eps (no early stop: warm and cold runs then end at the same eps), no
    # error estimate (a second solve)
    data["solver"].update(accuracy=None, error_estimate=False)
    data["output"] = {
        "vtk": False,
        "pictures": False,
        "profiles": [{"name": "orifice", "start": [0.0, 0.0], "end": [0.01, 0.0], "points": 41}],
    }
    return Case.model_validate(data)


def test_silo_warm_start_equals_cold_run(tmp_path):
    """The second run of a surcharge series starts from the first's solution: fewer
    Newton iterations, the same discharge rate as a cold run of the same case."""
    cases = [({"top.surcharge": s}, small_silo(s)) for s in (50.0, 80.0)]
    rows = run_sweep(cases, tmp_path / "warm", MPI.COMM_WORLD)
    assert [row["status"] for row in rows] == ["converged"] * 2
    assert rows[0]["warm_start.used"] is False
    assert rows[1]["warm_start.used"] is True and rows[1]["warm_start.converged"] is True
    assert rows[1]["newton_iterations"] < 0.5 * rows[0]["newton_iterations"]
    assert rows[1]["mass_balance_relative_error"] < 1e-8
    cold = run_case(cases[1][1], tmp_path / "cold")
    assert rows[1]["mass_flow_rate"] == pytest.approx(cold["mass_flow_rate"], rel=1e-6)
    assert read_rows(tmp_path / "warm" / "sweep.csv")[1]["run"] == "01_surcharge=80.0"
