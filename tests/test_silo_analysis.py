"""studies.silo_fits on data with a known answer: synthetic discharge rates from Beverloo's
law and a shifted power law, Janssen's closed form, and pyvista grids carrying given
velocity and stress fields (no solver run; ~1 s)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import pyvista as pv

from studies.silo_fits import (
    beverloo_fit,
    dead_zone,
    fit_janssen,
    janssen_wall_stress,
    pure_power_law_exponent,
    shifted_power_law_fit,
    wall_stresses,
)

D = np.array([6, 8, 10, 12, 15, 20, 25]) * 1e-3
d, g, rho_b = 1e-3, 9.81, 1500.0


def test_beverloo_fit_recovers_C_and_k():
    W = 0.9 * rho_b * math.sqrt(g) * (D - 1.4 * d) ** 1.5
    fit = beverloo_fit(D, W, rho_b, g, d)
    assert fit.C == pytest.approx(0.9, rel=1e-6)
    assert fit.k == pytest.approx(1.4, rel=1e-5)
    assert fit.rms < 1e-8


def test_free_exponent_recovers_shifted_power_law():
    """n of W = A (D - k d)^n is recovered; the pure log-log slope is biased above it."""
    W = 7000.0 * (D - 1.2 * d) ** 1.5
    free = shifted_power_law_fit(D, W, d)
    assert free.n == pytest.approx(1.5, abs=1e-6)
    assert free.k == pytest.approx(1.2, abs=1e-5)
    assert free.A == pytest.approx(7000.0, rel=1e-4)
    assert pure_power_law_exponent(D, W) > 1.6
    exact = shifted_power_law_fit(D[[0, 3, 6]], W[[0, 3, 6]], d)
    assert exact.n == pytest.approx(1.5, abs=1e-6)


def test_janssen_closed_form_and_fit():
    b, tan_delta, q = 0.05, math.tan(math.radians(25.0)), 50.0
    z = np.linspace(0.0, 0.6, 61)
    K = 0.8
    sigma = janssen_wall_stress(z, K, rho_b, g, b, tan_delta, q)
    length = b / (K * tan_delta)
    assert sigma[0] == pytest.approx(K * q)
    assert sigma[-1] == pytest.approx(rho_b * g * b / tan_delta * (1 - math.exp(-0.6 / length))
                                      + K * q * math.exp(-0.6 / length))
    fit = fit_janssen(z[1:], sigma[1:], rho_b, g, b, tan_delta, q)
    assert fit.K == pytest.approx(K, rel=1e-6)
    assert fit.length == pytest.approx(length, rel=1e-6)


def _grid(width: float, height: float, spacing: float) -> pv.UnstructuredGrid:
    nx, ny = int(round(0.5 * width / spacing)) + 1, int(round(height / spacing)) + 1
    return pv.ImageData(dimensions=(nx, ny, 1), spacing=(spacing, spacing, 1.0)
                        ).cast_to_unstructured_grid()


def test_dead_zone_of_a_given_corner_region():
    """Speed 1 m/s downwards except in a 10 mm x 20 mm corner rectangle at rest."""
    width, height, orifice, spacing = 0.1, 0.1, 0.02, 5e-4
    grid = _grid(width, height, spacing)
    x, y = grid.points[:, 0], grid.points[:, 1]
    still = (x >= 0.5 * width - 0.01 - 1e-12) & (y <= 0.02 + 1e-12)
    velocity = np.zeros((grid.n_points, 3))
    velocity[~still, 1] = -1.0
    grid.point_data["velocity"] = velocity
    grid.point_data["pressure"] = np.zeros(grid.n_points)
    grid.point_data["solid_fraction"] = np.full(grid.n_points, 0.6)
    zone = dead_zone(grid, width, height, orifice, spacing=2.5e-4)
    assert zone.orifice_speed == pytest.approx(1.0)
    assert zone.threshold == pytest.approx(1e-3)
    assert zone.floor_extent == pytest.approx(0.01, abs=2 * spacing)
    assert zone.wall_extent == pytest.approx(0.02, abs=2 * spacing)
    assert zone.area == pytest.approx(0.01 * 0.02, rel=0.1)


def test_wall_stresses_from_pressure_and_viscous_stress():
    """sigma_n = p - 2 eta du_x/dx, tau = eta du_y/dx with linear fields (interpolated
    exactly)."""
    width, spacing = 0.1, 1e-3
    grid = _grid(width, 0.1, spacing)
    x, y = grid.points[:, 0], grid.points[:, 1]
    velocity = np.zeros((grid.n_points, 3))
    velocity[:, 0] = 0.3 * (x - 0.5 * width)
    velocity[:, 1] = -0.2 - 5.0 * (0.5 * width - x)
    grid.point_data["velocity"] = velocity
    grid.point_data["pressure"] = 100.0 + 1000.0 * y
    grid.point_data["solid_fraction"] = np.full(grid.n_points, 0.6)
    grid.point_data["viscosity"] = np.full(grid.n_points, 2.0)
    heights = np.linspace(0.0, 0.1, 11)
    wall = wall_stresses(grid, 0.5 * width, heights, step=1e-5)
    sigma_n = 100.0 + 1000.0 * heights - 2 * 2.0 * 0.3
    assert np.allclose(wall["pressure"], 100.0 + 1000.0 * heights)
    assert np.allclose(wall["sigma_n"], sigma_n)
    assert np.allclose(wall["tau"], 2.0 * 5.0)
    assert np.allclose(wall["friction"], 10.0 / sigma_n)
