"""PNG figures: cross-chute profiles, band width against a parameter, a silo's speed.

Figures are drawn with matplotlib's object API (``Figure`` + Agg), which leaves the
user's pyplot backend alone. 2D fields are rendered off-screen by pyvista when this
machine can (``offscreen_window``), else by matplotlib ``tripcolor`` of the same
cells (P2 cells subdivided into linear triangles); the pictures of a run's fields
(fields.png, the report's field figures) are ``postprocess.pictures``.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from matplotlib.figure import Figure
from matplotlib.tri import Triangulation

from postprocess.bands import LinearFit, linear_fit
from postprocess.profiles import Profile, read_solution, scaled_velocity
from solver.reference import ChuteReference, QuasistaticChute
from solver.rheology import Rheology


@dataclass(frozen=True)
class ProfileCurve:
    """A cross-chute profile against y/b (0 on the centreline, 1 at the wall)."""

    label: str
    position: np.ndarray
    scaled_velocity: np.ndarray
    solid_fraction: np.ndarray
    reference: bool = False
    color: str | None = None


def profile_curve(label: str, profile: Profile, half_width: float,
                  wall: Literal["start", "end"] = "end") -> ProfileCurve:
    """A run's profile (chute walls at x = +-b): y/b = |x|/b, u~ with u_slip at ``wall``."""
    return ProfileCurve(label, np.abs(profile["x"]) / half_width,
                        scaled_velocity(profile, wall), np.asarray(profile["solid_fraction"]))


def reference_curve(label: str, reference: ChuteReference | QuasistaticChute,
                    rheology: Rheology | None = None, points: int = 401) -> ProfileCurve:
    """A 1D reference's profile; the closed form needs the rheology for phi(phit)."""
    b = reference.half_width
    y = np.linspace(0.0, b, points)
    if isinstance(reference, QuasistaticChute):
        if rheology is None:
            raise ValueError("the quasistatic closed form gives phit: pass the rheology")
        phi = rheology.phi_max - (rheology.phi_max - rheology.phi_min) * reference.phit(y)
    else:
        phi = reference.solid_fraction(y)
    return ProfileCurve(label, y / b, reference.scaled_velocity(y), phi, reference=True)


def plot_profiles(curves: Sequence[ProfileCurve], path: str | Path,
                  title: str | None = None, xlabel: str = "y / b",
                  xlim: tuple[float, float] | None = (0.0, 1.0)) -> Path:
    """Scaled velocity (eq. shearbandw) and solid fraction across the chute, side by side.

    ``xlabel``/``xlim`` describe the curves' ``position`` (y/b by default)."""
    figure = Figure(figsize=(10, 4), layout="constrained")
    velocity_axes, phi_axes = figure.subplots(1, 2, sharex=True)
    for curve in curves:
        style = {"linestyle": "--"} if curve.reference else {"marker": ".", "markersize": 3}
        if curve.color:
            style["color"] = curve.color
        velocity_axes.plot(curve.position, curve.scaled_velocity, label=curve.label, **style)
        phi_axes.plot(curve.position, curve.solid_fraction, label=curve.label, **style)
    velocity_axes.set(xlabel=xlabel, ylabel="(u - u_slip) / (u_max - u_slip)", xlim=xlim)
    phi_axes.set(xlabel=xlabel, ylabel="solid fraction phi")
    velocity_axes.legend()
    if title:
        figure.suptitle(title)
    return _save(figure, path)


def plot_band_fit(parameter: Sequence[float], widths: Sequence[float], path: str | Path,
                  xlabel: str, ylabel: str = "band width [m]") -> LinearFit:
    """Band widths against a parameter with their least-squares line; returns the fit."""
    x, y = np.asarray(parameter, dtype=float), np.asarray(widths, dtype=float)
    fit = linear_fit(x, y)
    figure = Figure(figsize=(5, 4), layout="constrained")
    axes = figure.subplots()
    axes.plot(x, y, "o", label="band width")
    line = np.linspace(x.min(), x.max(), 2)
    axes.plot(line, fit.slope * line + fit.intercept, "-",
              label=f"slope {fit.slope:.4g}, intercept {fit.intercept:.3g}, "
                    f"R$^2$ = {fit.r_squared:.4f}")
    axes.set(xlabel=xlabel, ylabel=ylabel)
    axes.legend()
    _save(figure, path)
    return fit


@dataclass(frozen=True)
class BandCurve:
    """Band widths against a parameter: markers for runs, a line for a reference."""

    label: str
    parameter: np.ndarray
    width: np.ndarray
    reference: bool = False
    color: str | None = None


def plot_band_widths(curves: Sequence[BandCurve], path: str | Path, xlabel: str,
                     ylabel: str = "band width [m]",
                     markers: dict[str, float] | None = None) -> Path:
    """Band widths of several series against one parameter (paper figs. shearboh,
    shearbuh); ``markers``: labelled vertical lines (e.g. a threshold flow rate)."""
    figure = Figure(figsize=(6, 4.5), layout="constrained")
    axes = figure.subplots()
    for curve in curves:
        style = {"linestyle": "--"} if curve.reference else {"marker": "o", "linestyle": "none"}
        if curve.color:
            style["color"] = curve.color
        axes.plot(curve.parameter, curve.width, label=curve.label, **style)
    for label, x in (markers or {}).items():
        axes.axvline(x, color="grey", linestyle=":", label=label)
    axes.set(xlabel=xlabel, ylabel=ylabel)
    axes.legend(fontsize="small")
    return _save(figure, path)


_PROBE = """
import sys
import pyvista as pv
plotter = pv.Plotter(off_screen=True, window_size=(32, 32))
plotter.add_mesh(pv.Plane())
plotter.screenshot(sys.argv[1])
print(type(plotter.render_window).__name__)
"""


def render_window_candidates() -> list[str | None]:
    """VTK render windows to try off-screen, in order (None: VTK's default): without a
    display EGL, then OSMesa, then the default; with one (or with
    VTK_DEFAULT_OPENGL_WINDOW set), the default only."""
    preset = os.environ.get("DISPLAY") or os.environ.get("VTK_DEFAULT_OPENGL_WINDOW")
    return [None] if preset else ["vtkEGLRenderWindow", "vtkOSOpenGLRenderWindow", None]


@functools.cache
def offscreen_window() -> str | None:
    """The VTK render window class that renders off-screen on this machine, or None.

    Tried once per process, each in a subprocess (a broken OpenGL set-up may abort
    rather than raise): without a display, EGL then OSMesa then VTK's default; with
    one (or with VTK_DEFAULT_OPENGL_WINDOW set), VTK's default.
    """
    for window in render_window_candidates():
        env = dict(os.environ, **({"VTK_DEFAULT_OPENGL_WINDOW": window} if window else {}))
        with tempfile.TemporaryDirectory() as tmp:
            png = Path(tmp) / "probe.png"
            try:
                result = subprocess.run([sys.executable, "-c", _PROBE, str(png)], env=env,
                                        capture_output=True, text=True, timeout=60)
            except subprocess.TimeoutExpired:
                continue
            if result.returncode == 0 and png.is_file() and png.stat().st_size > 0:
                return result.stdout.split()[-1]
    return None


def _aspect(grid: Any) -> float:
    """Height over width of the domain."""
    x0, x1, y0, y1 = grid.bounds[:4]
    return (y1 - y0) / (x1 - x0)


def _save(figure: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=150)
    return path


def plot_speed_contour(source: str | Path | Any, path: str | Path, level: float,
                       low: float | None = None, title: str | None = None,
                       mirror: bool = False) -> Path:
    """Speed |u| in a log colour scale (clipped below at ``low``, default level/100) with
    the contour |u| = ``level`` drawn in white: stagnant zones of a silo, for example.
    ``mirror``: a half-domain solution is drawn with its mirror image about x = 0.

    Rendered off-screen by pyvista when this machine can, else by matplotlib.
    """
    grid = read_solution(source) if isinstance(source, (str, Path)) else source
    low = level / 100 if low is None else low
    surface = grid.extract_surface(nonlinear_subdivision=3, algorithm="dataset_surface")
    surface = surface.triangulate()
    if mirror:
        surface = surface.merge(surface.reflect((1.0, 0.0, 0.0), point=(0.0, 0.0, 0.0)))
    speed = np.linalg.norm(np.asarray(surface.point_data["velocity"]), axis=1)
    surface.point_data["speed"] = np.maximum(speed, low)
    if offscreen_window():
        return _speed_pyvista(surface, Path(path), level, low, title)
    return _speed_matplotlib(surface, Path(path), level, low, title)


def _speed_pyvista(surface: Any, path: Path, level: float, low: float,
                   title: str | None) -> Path:
    import pyvista as pv

    os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = offscreen_window()
    aspect = float(np.clip(_aspect(surface), 0.3, 3.0))
    height = 900
    plotter = pv.Plotter(off_screen=True, window_size=(int(0.9 * height / aspect) + 260, height),
                         border=False)
    plotter.add_mesh(surface, scalars="speed", log_scale=True, cmap="viridis", lighting=False,
                     clim=(low, float(surface.point_data["speed"].max())),
                     scalar_bar_args={"title": "speed [m/s]", "n_labels": 5, "fmt": "%.1e",
                                      "vertical": True, "position_x": 0.8, "position_y": 0.1,
                                      "height": 0.8, "title_font_size": 16,
                                      "label_font_size": 12})
    contour = surface.contour([level], scalars="speed")
    if contour.n_points:
        plotter.add_mesh(contour, color="white", line_width=3)
    if title:
        plotter.add_text(title, font_size=10, position="upper_edge")
    plotter.view_xy()
    plotter.enable_parallel_projection()
    x0, x1, y0, y1 = surface.bounds[:4]
    plotter.set_focus((0.5 * (x0 + x1) + 0.12 * (x1 - x0), 0.5 * (y0 + y1), 0.0))
    plotter.camera.parallel_scale = 0.55 * (y1 - y0)
    path.parent.mkdir(parents=True, exist_ok=True)
    plotter.screenshot(str(path))
    plotter.close()
    return path


def _speed_matplotlib(surface: Any, path: Path, level: float, low: float,
                      title: str | None) -> Path:
    from matplotlib.colors import LogNorm

    triangulation = Triangulation(surface.points[:, 0], surface.points[:, 1],
                                  surface.regular_faces)
    speed = np.asarray(surface.point_data["speed"])
    figure = Figure(figsize=(5, 4 * float(np.clip(_aspect(surface), 0.5, 3.0)) + 1),
                    layout="constrained")
    axes = figure.subplots()
    image = axes.tripcolor(triangulation, speed, shading="gouraud", cmap="viridis",
                           norm=LogNorm(vmin=low, vmax=speed.max()))
    axes.tricontour(triangulation, speed, levels=[level], colors="white", linewidths=1.5)
    figure.colorbar(image, ax=axes, label="speed |u| [m/s]")
    axes.set(aspect="equal", xlabel="x [m]", ylabel="y [m]", title=title or "")
    return _save(figure, path)
