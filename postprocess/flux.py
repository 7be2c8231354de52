"""Mass flow rate through a line: Mdot = int rho_p phi u.n ds [kg/(m s)].

The line runs from its first point to its last; its unit normal n is the tangent
turned clockwise, so a line drawn in +x (left to right) counts downward flow as
positive: a chute cross-section or a silo orifice drawn that way gives the discharge
with the sign of summary.json's ``mass_flow_rate``. On a half domain (symmetry line
x = 0) the whole width carries twice what the half-width line does. An axisymmetric run
(x = r): ``axisymmetric=True`` gives the line's surface of revolution, 2 pi int rho_p phi
u.n r ds [kg/s], the whole circle.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from postprocess.profiles import Profile, arc_length, sample_line


def line_normal(start: Sequence[float], end: Sequence[float]) -> np.ndarray:
    """Unit normal (t_y, -t_x) of the line from start to end, t its unit tangent."""
    t = np.asarray(end, dtype=float) - np.asarray(start, dtype=float)
    t /= np.linalg.norm(t)
    return np.array([t[1], -t[0]])


def profile_flux(profile: Profile, grain_density: float, axisymmetric: bool = False) -> float:
    """Mdot through a straight profile line, trapezoidal rule over its sample points (the
    surface it sweeps about x = 0 when ``axisymmetric``)."""
    xy = np.column_stack([profile["x"], profile["y"]])
    n = line_normal(xy[0], xy[-1])
    normal_velocity = profile["u_x"] * n[0] + profile["u_y"] * n[1]
    flux = grain_density * profile["solid_fraction"] * normal_velocity
    if axisymmetric:
        flux = 2 * np.pi * profile["x"] * flux
    return float(np.sum(0.5 * (flux[1:] + flux[:-1]) * np.diff(arc_length(profile))))


def solution_flux(source: str | Path | Any, start: Sequence[float], end: Sequence[float],
                  grain_density: float, points: int = 2001, axisymmetric: bool = False
                  ) -> float:
    """Mdot through the line start-end of a solution.pvd (run folder, path or grid).

    The solution is sampled at ``points`` equally spaced points (finite-element
    interpolation) and integrated by the trapezoidal rule: error O((L/points)^2) for
    smooth fields.
    """
    return profile_flux(sample_line(source, start, end, points, fields=()), grain_density,
                        axisymmetric)
