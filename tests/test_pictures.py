"""fields.png shows the fields: not blank, each colour bar's range the data's, a half domain
mirrored; `granflow plot RUN_DIR` redraws it. On the synthetic P2 solution of
tests/test_postprocess.py (known quadratic fields over the full chute, no solve)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib import colormaps
from matplotlib.image import imread
from scipy.spatial import cKDTree
from test_postprocess import write_solution

from postprocess.pictures import (
    PANELS,
    SHOWN_DECADES,
    Scale,
    display_surface,
    draw_fields,
    scale_of,
)
from postprocess.plots import offscreen_window
from postprocess.profiles import read_solution

from granflow_cli import granflow

VIRIDIS = cKDTree(colormaps["viridis"](np.linspace(0, 1, 256))[:, :3])


@pytest.fixture(scope="module")
def solution(tmp_path_factory) -> Path:
    return write_solution(tmp_path_factory.mktemp("synthetic"), 1)


def colour_positions(image: np.ndarray, tolerance: float) -> np.ndarray:
    """Position in the colour map (0 ... 1) of each pixel within ``tolerance`` (RGB) of a
    map colour."""
    distance, index = VIRIDIS.query(image[..., :3].reshape(-1, 3))
    return index[distance < tolerance] / 255


# pyvista maps the interpolated value to a colour; matplotlib's gouraud shading
# interpolates the colours of the vertices, off the map between them
TOLERANCE = {"pyvista": (0.02, 0.99, 0.05), "matplotlib": (0.1, 0.95, 0.2)}


@pytest.mark.parametrize("engine", ["pyvista", "matplotlib"])
def test_picture_shows_each_field(solution: Path, tmp_path: Path, engine: str):
    """Each panel is covered by map colours from (near) both ends of the map, and its
    colour bar spans the data."""
    if engine == "pyvista" and offscreen_window() is None:
        pytest.skip("no off-screen OpenGL on this machine")
    picture = draw_fields(solution, tmp_path / "fields.png", mirror=False, engine=engine)
    surface = display_surface(solution, mirror=False)
    image = imread(tmp_path / "fields.png")
    assert [s.field for s in picture.scales] == [field for field, _ in PANELS]
    for scale, (left, top, right, bottom) in zip(picture.scales, picture.boxes, strict=True):
        values = np.asarray(surface.point_data[scale.field])
        assert scale.high == pytest.approx(values.max())
        if scale.log:        # the inertial number spans decades; shown down to its least
            assert scale.low == pytest.approx(max(values[values > 0].min(),
                                                  values.max() / 10**SHOWN_DECADES))
        else:
            assert scale.low == pytest.approx(values.min())
        tolerance, covered, ends = TOLERANCE[engine]
        positions = colour_positions(image[top + 2:bottom - 2, left + 2:right - 2], tolerance)
        shown = len(positions) / ((bottom - top - 4) * (right - left - 4))
        assert shown > covered, f"{scale.field}: {shown:.0%} of the panel shows the field"
        assert positions.min() < ends and positions.max() > 1 - ends, scale.field


def test_scales():
    """Linear from the minimum to the maximum; a log scale for speed and inertial number
    spanning decades, at most SHOWN_DECADES deep; none for a pressure."""
    decades = np.logspace(-9, -1, 50)
    assert scale_of("speed", "", np.linspace(0.1, 0.8, 9)) == Scale("speed", "", 0.1, 0.8, False)
    speed = scale_of("speed", "", np.append(decades, 0.0))
    assert speed.log and speed.high == 0.1 and speed.low == pytest.approx(0.1 / 10**SHOWN_DECADES)
    assert scale_of("inertial_number", "", decades[-20:]).log
    assert not scale_of("pressure", "", decades).log
    constant = scale_of("ill_posed", "", np.zeros(5))
    assert constant.low < 0 < constant.high


def test_half_domain_is_mirrored(solution: Path):
    grid = read_solution(solution)
    half = grid.extract_cells(np.flatnonzero(grid.cell_centers().points[:, 0] > 0))
    whole = display_surface(half, mirror=True)
    x0, x1 = whole.bounds[:2]
    assert x0 == pytest.approx(-25.0) and x1 == pytest.approx(25.0)     # mm
    speed, x = np.asarray(whole.point_data["speed"]), whole.points[:, 0]
    assert np.sort(speed[x < -1e-9]) == pytest.approx(np.sort(speed[x > 1e-9]))


def test_plot_command_redraws(solution: Path, tmp_path: Path):
    run = solution.parent
    (run / "summary.json").write_text(json.dumps(
        {"status": "converged", "parameters": {"geometry": {"symmetry": False}}}))
    result = granflow("plot", str(run))
    assert result.returncode == 0, result.stderr
    assert imread(run / "fields.png").shape[0] > 300
    missing = granflow("plot", str(tmp_path))
    assert missing.returncode == 2 and "solution.pvd not found" in missing.stderr


def test_a_run_without_picture_says_why(tmp_path: Path, monkeypatch):
    """When no child draws it (here: no solution.pvd, matplotlib only), the run keeps its
    results and reports one warning line."""
    from mpi4py import MPI

    import postprocess.plots
    from postprocess.pictures import draw_staged

    monkeypatch.setattr(postprocess.plots, "render_window_candidates", lambda: [])
    line = draw_staged(tmp_path / "solution.pvd", False, MPI.COMM_WORLD)
    assert line.startswith("warning fields.png not written: ") and "\n" not in line
    assert not (tmp_path / "fields.png").exists()
