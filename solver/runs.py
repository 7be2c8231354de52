"""Runs of a validated case: what `granflow run` and `granflow reference` do."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from solver.case import Case
from solver.output import OutputFolder, profile_points, write_profile
from solver.pipe_reference import SectionReference, exact_pipe
from solver.reference import exact_chute


class UnsupportedCase(ValueError):
    """A valid case that this command cannot run (exit 2)."""


def chute_reference(case: Case) -> SectionReference:
    """The exact 1D solution for a chute case (DESIGN.md §4), or for an axisymmetric
    chute the pipe's (``solver.pipe_reference``; Mdot in kg/s)."""
    if case.geometry.kind != "chute":
        raise UnsupportedCase(f"geometry.kind: the 1D reference exists for chutes only, "
                              f"not {case.geometry.kind}")
    m = case.material
    common = {"grain_diameter": m.grain_diameter, "grain_density": m.grain_density,
              "gravity": case.gravity_magnitude, "tan_delta": case.walls.tan_delta,
              "mass_flow_rate": case.flow.mass_flow_rate}
    half = 0.5 * case.geometry.width
    if case.geometry.axisymmetric:
        return exact_pipe(m.rheology.build(), radius=half, **common)
    return exact_chute(m.rheology.build(), half_width=half, **common)


def reference_summary(ref: SectionReference) -> dict[str, Any]:
    """The 1D solution's own numbers, as summary.json reports them."""
    summary = {"pressure": ref.pressure, "slip_velocity": ref.slip_velocity,
               "branch": ref.branch, "wall_friction": ref.wall_friction,
               "band_width": ref.band_width, "centre_velocity": float(ref.velocity(0.0)),
               "mean_solid_fraction": ref.mean_solid_fraction}
    if ref.tan_delta is not None:
        summary["threshold_mass_flow_rate"] = ref.threshold_mass_flow_rate
    return summary


def reference_profile(ref: SectionReference, points: np.ndarray) -> dict[str, np.ndarray]:
    """Profile columns of the 1D solution at (x, y) points (x = r for the pipe); it
    depends on |x| only."""
    distance = np.abs(points[:, 0])
    return {"x": points[:, 0], "y": points[:, 1], "u_x": np.zeros(len(points)),
            "u_y": -ref.velocity(distance), "pressure": np.full(len(points), ref.pressure),
            "solid_fraction": ref.solid_fraction(distance),
            "inertial_number": ref.inertial_number(distance),
            "shear_rate": ref.shear_rate(distance), "friction": ref.friction(distance)}


def run_reference(case: Case, directory: Path) -> dict[str, Any]:
    """Write summary.json and profile_<name>.csv of the exact 1D chute (or pipe) solution."""
    start = time.perf_counter()
    ref = chute_reference(case)
    folder = OutputFolder(directory)
    folder.prepare()
    for line in case.output.profiles:
        pts = profile_points(line.start, line.end, line.points)
        if np.any(np.abs(pts[:, 0]) > ref.half_width * (1 + 1e-12)):
            raise UnsupportedCase(f"output.profiles: line {line.name!r} leaves the chute "
                                  f"(|x| > W/2 = {ref.half_width})")
        write_profile(folder.path(f"profile_{line.name}.csv"), reference_profile(ref, pts))
    summary = {"status": "converged", "solver": "reference-1d", "newton_iterations": 0,
               "wall_time_s": time.perf_counter() - start, "dofs": 0, "ranks": 1,
               "mass_flow_rate": ref.mass_flow_rate,
               "mass_flow_rate_unit": "kg/s" if case.geometry.axisymmetric else "kg/(m s)",
               **reference_summary(ref),
               "parameters": case.model_dump(mode="json")}
    folder.publish(summary)
    return summary
