"""`granflow figures --quick`: the paper's chute results from the 2D solver (issue 6).

One quick report (postprocess.report.QUICK: coarse meshes, W = 20, 35, 50 d, delta = 22,
25, 28 deg, 2 + 2 flow rates; eight runs) is made through the CLI; the tests read the
runs back from their folders and compare them with the exact 1D solution built here
(solver.reference), not with the report's own numbers. Band-width extraction itself is
tested on profiles with known answers in tests/test_postprocess.py.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from postprocess.bands import linear_fit, reference_bands, velocity_band
from postprocess.profiles import load_run, read_solution, scaled_velocity
from solver.cli import main
from solver.reference import exact_chute, threshold_mass_flow_rate
from solver.wellposedness import barker_gray, ill_posed_fraction


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> tuple[Path, Path, dict]:
    root = tmp_path_factory.mktemp("paper")
    out, runs = root / "report", root / "runs"
    assert main(["figures", "--quick", "--out", str(out), "--runs", str(runs)]) == 0
    return out, runs, json.loads((out / "results.json").read_text())


def runs_of(report, series: str) -> list:
    """The runs of one series, read back from their folders."""
    _, runs, results = report
    return [load_run(runs / row["run"]) for row in results[series]["runs"]]


def exact(run):
    case = run.case()
    m = case.material
    return exact_chute(m.rheology.build(), grain_diameter=m.grain_diameter,
                       grain_density=m.grain_density, gravity=case.gravity_magnitude,
                       half_width=0.5 * case.geometry.width, tan_delta=case.walls.tan_delta,
                       mass_flow_rate=case.flow.mass_flow_rate)


def test_band_width_is_linear_in_the_chute_width_with_the_1d_slope(report):
    runs = runs_of(report, "width")
    W = [r.case().geometry.width for r in runs]
    assert len(set(W)) == 3
    fem = linear_fit(W, [velocity_band(r.profiles["across"]).end for r in runs])
    theory = linear_fit(W, [reference_bands(exact(r)).velocity for r in runs])
    assert fem.r_squared > 0.99
    assert fem.slope == pytest.approx(theory.slope, rel=0.05)
    # measured: slopes equal to 3e-4 on the quick meshes
    assert fem.slope == pytest.approx(theory.slope, rel=2e-3)


def test_band_width_grows_with_the_wall_friction_angle(report):
    runs = runs_of(report, "angle")
    angles = [r.case().walls.friction_angle_deg for r in runs]
    bands = [velocity_band(r.profiles["across"]).end for r in runs]
    assert angles == sorted(angles) and len(set(angles)) == 3
    assert np.all(np.diff(bands) > 0)
    for run, band in zip(runs, bands):
        assert band == pytest.approx(reference_bands(exact(run)).velocity, rel=1e-2)


def test_scaled_profiles_collapse_in_the_slip_branch_only(report):
    runs = runs_of(report, "flow_rate")
    case = runs[0].case()
    m = case.material
    threshold = threshold_mass_flow_rate(m.rheology.build(), m.grain_diameter, m.grain_density,
                                         case.gravity_magnitude, 0.5 * case.geometry.width,
                                         case.walls.tan_delta)
    slip = [r for r in runs if r.case().flow.mass_flow_rate > threshold]
    stuck = [r for r in runs if r.case().flow.mass_flow_rate < threshold]
    assert len(slip) == 2 and len(stuck) == 2
    assert slip[0].mass_flow_rate != pytest.approx(slip[1].mass_flow_rate, rel=0.1)

    def difference(a, b) -> float:
        return float(np.max(np.abs(scaled_velocity(a.profiles["across"])
                                   - scaled_velocity(b.profiles["across"]))))

    assert difference(*slip) < 1e-3
    assert difference(*stuck) > 1e-2
    # the stuck runs' wall does not slip, the slip runs' does (1D: u_slip > 0)
    for run in stuck:
        speed = -run.profiles["across"]["u_y"]
        assert speed[-1] <= 1e-3 * speed.max()


def test_ill_posed_fraction_matches_the_1d_solution(report):
    """summary.json's share of the sheared area where C >= 0 against the 1D solution's
    share of its sheared zone (the chute is invariant along its length)."""
    _, runs_dir, results = report
    folders = {row["run"] for key in ("width", "angle", "flow_rate")
               for row in results[key]["runs"]}
    runs = {run.case().name: run for run in map(load_run, (runs_dir / f for f in folders))}
    assert len(runs) == 8
    # the narrowest band, the lowest and the highest wall friction, a stuck wall
    for name in ("chute_W20d_delta25_M2.13", "chute_W50d_delta22_M1.532",
                 "chute_W50d_delta28_M70.63", "chute_W50d_delta25_M4.209"):
        run = runs[name]
        ref = exact(run)
        y = np.linspace(0.0, ref.half_width, 20001)
        expected = ill_posed_fraction(run.case().material.rheology.build(), ref.inertial_number(y))
        assert 0.05 < expected < 0.9
        # measured: within 0.012 on the quick meshes (the indicator's edge within a cell)
        assert run.summary["ill_posed_fraction"] == pytest.approx(expected, abs=0.02), name
        sheared_area = run.summary["well_posedness"]["sheared_area"]
        assert sheared_area == pytest.approx(ref.band_width * run.case().geometry.length,
                                             rel=0.02)


def test_criterion_field_is_the_criterion_of_the_inertial_number_field(report):
    """At the P2 nodes of solution.pvd: the barker_gray field (UFL, exact mu') against
    solver.wellposedness's numpy criterion (finite differences) of the inertial_number
    field, and ill_posed against C >= 0 where I > 1e-4."""
    run = runs_of(report, "width")[0]
    grid = read_solution(run.directory)
    I = np.asarray(grid.point_data["inertial_number"])
    C = barker_gray(run.case().material.rheology.build(), I)
    np.testing.assert_allclose(grid.point_data["barker_gray"], C, atol=1e-9)
    clear = np.abs(C) > 1e-9
    ill = (C >= 0) & (I > 1e-4)
    np.testing.assert_array_equal(np.asarray(grid.point_data["ill_posed"])[clear],
                                  ill[clear].astype(float))
    assert 0 < np.sum(ill) < np.sum(I > 1e-4)


def test_report_links_every_figure(report):
    out, _, results = report
    text = (out / "report.md").read_text()
    linked = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert sorted(linked) == sorted(results["figures"].values())
    for name in linked:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert math.isclose(results["width"]["fit"]["fem"]["slope"],
                        results["width"]["fit"]["exact_1d"]["slope"], rel_tol=0.05)
