"""fields.png: a picture of a run's fields, from its solution.pvd (DESIGN.md §5).

Four panels, speed |u|, pressure, solid fraction and inertial number, each with its own
colour bar (unit in the label, under or beside the bar, never on it), axes in mm, and a
half domain mirrored about x = 0 to show the whole. Speed and inertial number, where their
positive values span more than ``LOG_DECADES`` decades (a silo's speed from the dead zones
to the orifice, the inertial number of a creeping plug), get a logarithmic scale over at
most ``SHOWN_DECADES`` decades below the maximum; every other scale is linear from the
field's minimum to its maximum.

The fields are rendered by pyvista off-screen (P2 cells subdivided, colours interpolated
before mapping), one image per panel fitted exactly to the domain's bounds, and laid out
by matplotlib, which draws the axes and colour bars with the same colour map and norm;
without an off-screen render window (``postprocess.plots.offscreen_window``) matplotlib's
``tripcolor`` draws the panels itself. ``granflow run`` draws the picture in a child
process (``draw_staged``), so a broken OpenGL set-up cannot take a converged run with it;
``granflow plot RUN_DIR`` redraws it (``redraw``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.tri import Triangulation

from postprocess.profiles import SOLUTION, read_solution

PICTURE = "fields.png"
CMAP = "viridis"
LOG_DECADES = 2.0
"""A positive field spanning more decades than this is drawn on a log scale."""
SHOWN_DECADES = 6.0
"""Decades below the maximum that a log scale shows; smaller values take its lowest colour."""
PANELS = (("speed", "speed |u| [m/s]"), ("pressure", "pressure p [Pa]"),
          ("solid_fraction", "solid fraction φ [-]"), ("inertial_number", "inertial number I [-]"))
LOG_FIELDS = ("speed", "inertial_number")
"""Fields that may get a log scale: non-negative by nature (a pressure may be negative
where the floor holds the material, a log scale would hide that)."""
CHILD_TIMEOUT_S = 60.0
"""Bound on one drawing attempt of a run's picture."""
PANEL_PIXELS = 700
"""Rendered pixels along the longer side of a panel's domain."""
DPI = 120


@dataclass(frozen=True)
class Scale:
    """A panel's colour scale: the field, its label, its limits and whether logarithmic."""

    field: str
    label: str
    low: float
    high: float
    log: bool

    def norm(self) -> Normalize:
        return LogNorm(self.low, self.high) if self.log else Normalize(self.low, self.high)


def scale_of(field: str, label: str, values: np.ndarray) -> Scale:
    """Limits of a panel: the data's range, or, for LOG_FIELDS spanning more than
    LOG_DECADES decades, a log scale of at most SHOWN_DECADES below the maximum."""
    values = np.asarray(values, dtype=float)
    high = float(values.max())
    positive = values[values > 0]
    if field in LOG_FIELDS and len(positive) and high / positive.min() > 10**LOG_DECADES:
        return Scale(field, label, max(float(positive.min()), high / 10**SHOWN_DECADES), high, True)
    low = float(values.min())
    if low == high:               # a constant field: a unit-wide range around it
        low, high = low - 0.5 * max(abs(low), 1.0), high + 0.5 * max(abs(high), 1.0)
    return Scale(field, label, low, high, False)


def display_surface(source: str | Path | Any, mirror: bool) -> Any:
    """The solution as a triangulated surface in mm with a ``speed`` point field, P2
    cells subdivided; a half domain (``mirror``) with its image about x = 0."""
    grid = read_solution(source) if isinstance(source, (str, Path)) else source
    surface = grid.extract_surface(nonlinear_subdivision=1, algorithm="dataset_surface")
    surface = surface.triangulate()
    surface.points = surface.points * 1e3
    if mirror:
        surface = surface.merge(surface.reflect((1.0, 0.0, 0.0), point=(0.0, 0.0, 0.0)))
    surface.point_data["speed"] = np.linalg.norm(np.asarray(surface.point_data["velocity"]),
                                                 axis=1)
    return surface


@dataclass(frozen=True)
class Picture:
    """What a picture shows: per panel its colour scale and where its image lies in the
    PNG, as pixel bounds (left, top, right, bottom)."""

    scales: list[Scale]
    boxes: list[tuple[int, int, int, int]]


def draw_fields(source: str | Path | Any, path: str | Path, mirror: bool,
                engine: Literal["auto", "pyvista", "matplotlib"] = "auto",
                panels: Sequence[tuple[str, str]] = PANELS) -> Picture:
    """Write the picture of ``source`` (a run folder, .pvd or a pyvista grid) to ``path``:
    one panel per (point field, colour-bar label) of ``panels`` (``speed`` is |velocity|).
    ``engine="auto"``: pyvista if ``offscreen_window()`` finds a render window, else
    matplotlib; ``"pyvista"`` uses the render window of VTK_DEFAULT_OPENGL_WINDOW (or
    VTK's default) untried."""
    surface = display_surface(source, mirror)
    scales = [scale_of(f, label, surface.point_data[f]) for f, label in panels]
    if engine == "auto":
        from postprocess.plots import offscreen_window

        window = offscreen_window()
        engine = "pyvista" if window else "matplotlib"
        if window:
            os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = window
    images = _render_pyvista(surface, scales) if engine == "pyvista" else None
    bounds = surface.bounds[:4]
    figure, cells = _layout(bounds, len(scales))
    for index, ((axes, colorbar_axes), scale) in enumerate(zip(cells, scales, strict=True)):
        if images is None:
            _render_matplotlib(axes, surface, scale)
        else:
            axes.imshow(images[index], extent=bounds, interpolation="bilinear")
        axes.set(xlabel="x [mm]", ylabel="y [mm]", xlim=bounds[:2], ylim=bounds[2:])
        bar = figure.colorbar(_mappable(scale), cax=colorbar_axes, label=scale.label,
                              orientation="vertical" if _tall(bounds) else "horizontal")
        _ticks(bar, scale)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=DPI)
    return Picture(scales, [_pixel_box(figure, axes) for axes, _ in cells])


def _pixel_box(figure: Figure, axes: Any) -> tuple[int, int, int, int]:
    """Where ``axes`` lies in the saved PNG (pixels from the top left)."""
    width, height = figure.get_size_inches() * DPI
    x0, y0, x1, y1 = axes.get_position().extents
    return (round(x0 * width), round((1 - y1) * height), round(x1 * width),
            round((1 - y0) * height))


def _tall(bounds: Any) -> bool:
    """Taller than wide: panels side by side with vertical colour bars; else a 2 x 2 grid
    with the bars below."""
    x0, x1, y0, y1 = bounds[:4]
    return y1 - y0 >= x1 - x0


AXIS_ROOM = 0.55       # inches below and left of an image for its tick labels and axis label
BAR, BAR_GAP = 0.16, 0.12
BAR_LABEL_ROOM = {True: 1.05, False: 0.5}   # beside (tall) or below a bar: ticks, label
IMAGE_SIZE = 4.4       # inches: the width of a wide domain's image, the height of a tall one's


def _layout(bounds: Any, count: int) -> tuple[Figure, list[tuple[Any, Any]]]:
    """The figure and, per panel (``count``), its image axes and colour-bar axes, placed
    by hand in inches (matplotlib's constrained layout costs a second per picture). An
    image keeps the domain's aspect; a tall domain's panels stand side by side, each bar
    to the right of its image, a wide domain's two per row with the bar below; a bar's
    label lies outside the bar."""
    x0, x1, y0, y1 = bounds[:4]
    aspect = float(np.clip((y1 - y0) / (x1 - x0), 0.1, 10.0))
    tall = aspect >= 1.0
    image_w, image_h = ((IMAGE_SIZE / aspect, IMAGE_SIZE) if tall else
                        (IMAGE_SIZE, IMAGE_SIZE * aspect))
    bar_room = BAR_GAP + BAR + BAR_LABEL_ROOM[tall]
    cell_w = AXIS_ROOM + 0.2 + image_w + (bar_room if tall else 0.3)
    cell_h = AXIS_ROOM + image_h + 0.25 + (0.0 if tall else bar_room)
    columns = count if tall else min(count, 2)
    rows = -(-count // columns)
    width, height = columns * cell_w, rows * cell_h
    figure = Figure(figsize=(width, height))

    def axes(left: float, bottom: float, w: float, h: float) -> Any:
        return figure.add_axes((left / width, bottom / height, w / width, h / height))

    cells = []
    for index in range(count):
        row, column = divmod(index, columns)
        left = column * cell_w + AXIS_ROOM + 0.2
        bottom = height - (row + 1) * cell_h + AXIS_ROOM + (0.0 if tall else bar_room)
        image = axes(left, bottom, image_w, image_h)
        bar = (axes(left + image_w + BAR_GAP, bottom, BAR, image_h) if tall else
               axes(left, bottom - AXIS_ROOM - BAR_GAP - BAR, image_w, BAR))
        cells.append((image, bar))
    return figure, cells


def _ticks(bar: Any, scale: Scale) -> None:
    """At most five labelled ticks in plain text (no offset, no mathtext: its parser costs
    a second per process)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

    axis = bar.ax.yaxis if bar.orientation == "vertical" else bar.ax.xaxis
    if scale.log:
        axis.set_major_locator(LogLocator(numticks=5))
        axis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:.0e}"))
        axis.set_minor_formatter(NullFormatter())
    else:
        axis.set_major_locator(MaxNLocator(5))
        axis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:.6g}"))
    bar.ax.tick_params(labelsize=8)


def _mappable(scale: Scale) -> Any:
    from matplotlib.cm import ScalarMappable

    return ScalarMappable(norm=scale.norm(), cmap=CMAP)


def _render_pyvista(surface: Any, scales: list[Scale]) -> list[np.ndarray]:
    """Each field rendered by pyvista off-screen, the image exactly the domain's bounds
    (parallel projection, window of the domain's aspect), one render window for all."""
    import pyvista as pv

    x0, x1, y0, y1 = surface.bounds[:4]
    aspect = (y1 - y0) / (x1 - x0)
    size = ((PANEL_PIXELS, max(8, round(PANEL_PIXELS * aspect))) if aspect <= 1 else
            (max(8, round(PANEL_PIXELS / aspect)), PANEL_PIXELS))
    plotter = pv.Plotter(off_screen=True, window_size=size, border=False)
    plotter.set_background("white")
    centre = (0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.0)
    images = []
    for scale in scales:
        values = np.clip(np.asarray(surface.point_data[scale.field]), scale.low, scale.high)
        actor = plotter.add_mesh(surface, scalars=values, cmap=CMAP, log_scale=scale.log,
                                 clim=(scale.low, scale.high), lighting=False,
                                 show_scalar_bar=False, reset_camera=False)
        camera = plotter.camera
        camera.parallel_projection = True
        camera.focal_point, camera.position = centre, (centre[0], centre[1], 1.0)
        camera.up, camera.parallel_scale = (0.0, 1.0, 0.0), 0.5 * (y1 - y0)
        camera.clipping_range = (0.5, 1.5)
        images.append(plotter.screenshot(return_img=True))
        plotter.remove_actor(actor)
    plotter.close()
    return images


def _render_matplotlib(axes: Any, surface: Any, scale: Scale) -> None:
    """The field by matplotlib's gouraud ``tripcolor`` (no off-screen OpenGL)."""
    triangulation = Triangulation(surface.points[:, 0], surface.points[:, 1],
                                  surface.regular_faces)
    values = np.clip(np.asarray(surface.point_data[scale.field]), scale.low, scale.high)
    axes.tripcolor(triangulation, values, shading="gouraud", cmap=CMAP, norm=scale.norm())


def redraw(run_dir: Path, out: Path | None = None) -> Path:
    """``granflow plot``: fields.png of a run folder, from solution.pvd and summary.json
    (whose case says whether a half domain was solved)."""
    from solver.case import InvalidInput

    solution = run_dir / SOLUTION
    if not solution.is_file():
        raise InvalidInput("RUN_DIR", f"{solution} not found (a run with output.vtk: true "
                                      "writes it)")
    path = out or run_dir / PICTURE
    draw_fields(solution, path, mirror=_solved_half(run_dir))
    return path


def _solved_half(run_dir: Path) -> bool:
    """Whether the run solved a half domain (its summary's geometry.symmetry), or the
    (r, z) half plane of a body of revolution (geometry.axisymmetric)."""
    try:
        geometry = json.loads((run_dir / "summary.json").read_text())["parameters"]["geometry"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return bool(geometry.get("symmetry", False) or geometry.get("axisymmetric", False))


def draw_staged(solution: Path, mirror: bool, comm: Any) -> str:
    """fields.png beside a staged solution.pvd, drawn on rank 0 in a child process, so
    that a crash of OpenGL cannot end a converged run: pyvista with each render window of
    ``render_window_candidates`` in turn, then matplotlib. Returns a line for the log
    (the time it took, or why there is no picture). Collective: every rank returns once
    rank 0 is done."""
    comm.Barrier()                # every rank's .vtu piece is written
    line = ""
    if comm.rank == 0:
        start = time.perf_counter()
        error = _draw_in_child(solution, solution.with_name(PICTURE), mirror)
        line = (f"{PICTURE}: drawn in {time.perf_counter() - start:.1f} s" if error is None
                else f"warning {PICTURE} not written: {error}")
    return comm.bcast(line, root=0)


def _draw_in_child(solution: Path, out: Path, mirror: bool) -> str | None:
    """Run ``main`` in child processes until one draws the picture; None, or the last
    child's last line of stderr."""
    from postprocess.plots import render_window_candidates
    from solver.interrupts import received

    command = [sys.executable, "-m", "postprocess.pictures", str(solution), str(out),
               "--mirror" if mirror else "--no-mirror"]
    attempts = [("pyvista", window) for window in render_window_candidates()]
    error = None
    for engine, window in attempts + [("matplotlib", None)]:
        if received():                  # the run is being stopped: no more attempts
            return "the run was interrupted"
        env = dict(os.environ, **({"VTK_DEFAULT_OPENGL_WINDOW": window} if window else {}))
        try:
            result = subprocess.run([*command, engine], env=env, capture_output=True,
                                    text=True, timeout=CHILD_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            error = f"no picture after {CHILD_TIMEOUT_S:.0f} s ({engine})"
            continue
        if result.returncode == 0:
            return None
        error = (result.stderr.strip().splitlines() or [f"exit {result.returncode}"])[-1]
    return error


def main(argv: list[str]) -> int:
    """``python -m postprocess.pictures SOLUTION.pvd OUT.png --mirror|--no-mirror ENGINE``."""
    solution, out, mirror, engine = argv
    draw_fields(Path(solution), Path(out), mirror=mirror == "--mirror", engine=engine)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
