"""Silo and hopper discharge: Beverloo and power-law fits of the rate, Janssen's wall
stress, stagnant (dead) zones of a flat-bottomed silo.

Beverloo's law for a 2D slot (per metre of depth, DESIGN.md §3):
``W_dot = C rho_b sqrt(g) (D - k d)^(3/2)``. Its exponent is tested by the free fit
``W_dot = A (D - k d)^n`` (A, k, n all free): the exponent of a power law in the
*effective* width D - k d. The pure power law ``W_dot ~ D^n`` (log-log slope) mixes the
k d shift into n and comes out steeper; both are reported.

Janssen (2D slot of half width b, wall friction tan(delta), stress ratio K, bulk
density rho_b, surcharge q at depth 0): sigma_v(z) = rho_b g l (1 - e^(-z/l)) + q e^(-z/l),
l = b / (K tan(delta)), and the wall normal stress sigma_n = K sigma_v.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.optimize import least_squares

from postprocess.profiles import read_solution, sample_line, sample_points


@dataclass(frozen=True)
class BeverlooFit:
    """W_dot = C rho_b sqrt(g) (D - k d)^n, n = 3/2 (slot) or 5/2 (round orifice, kg/s);
    ``rms``: relative rms misfit."""

    C: float
    k: float
    rms: float


@dataclass(frozen=True)
class PowerLawFit:
    """W_dot = A (D - k d)^n with A, k, n free; ``rms``: relative rms misfit."""

    A: float
    k: float
    n: float
    rms: float


def _shift_bound(D: np.ndarray, d: float) -> float:
    """Largest k the fit may take: D - k d stays positive for every width."""
    return 0.99 * float(np.min(D)) / d


def beverloo_fit(D: np.ndarray, W: np.ndarray, rho_b: float, g: float, d: float,
                 exponent: float = 1.5) -> BeverlooFit:
    """Least squares (relative residuals) of Beverloo's law with ``exponent`` (3/2 for a
    slot, 5/2 for a round orifice): C and k."""
    D, W = np.asarray(D, dtype=float), np.asarray(W, dtype=float)

    def model(c: float, k: float) -> np.ndarray:
        return c * rho_b * math.sqrt(g) * (D - k * d) ** exponent

    fit = least_squares(lambda q: model(*q) / W - 1, x0=(1.0, 1.0),
                        bounds=([0.0, -10.0], [np.inf, _shift_bound(D, d)]))
    c, k = fit.x
    return BeverlooFit(float(c), float(k), float(np.sqrt(np.mean((model(c, k) / W - 1) ** 2))))


def shifted_power_law_fit(D: np.ndarray, W: np.ndarray, d: float) -> PowerLawFit:
    """Least squares in log W of W = A (D - k d)^n, A, k, n free (exact for 3 widths)."""
    D, W = np.asarray(D, dtype=float), np.asarray(W, dtype=float)

    def log_model(q: np.ndarray) -> np.ndarray:
        log_a, k, n = q
        return log_a + n * np.log(D - k * d)

    start = (float(np.log(W[-1] / D[-1] ** 1.5)), 0.0, 1.5)
    fit = least_squares(lambda q: log_model(q) - np.log(W), x0=start,
                        bounds=([-np.inf, -10.0, 0.5], [np.inf, _shift_bound(D, d), 3.0]),
                        xtol=1e-14, ftol=1e-14, gtol=1e-14)
    log_a, k, n = fit.x
    rms = float(np.sqrt(np.mean((np.exp(log_model(fit.x)) / W - 1) ** 2)))
    return PowerLawFit(float(np.exp(log_a)), float(k), float(n), rms)


def pure_power_law_exponent(D: np.ndarray, W: np.ndarray) -> float:
    """Slope n of log W against log D (W ~ D^n, no shift)."""
    return float(np.polyfit(np.log(np.asarray(D, dtype=float)), np.log(np.asarray(W, dtype=float)),
                            1)[0])


def janssen_wall_stress(depth: np.ndarray, K: float, rho_b: float, g: float, half_width: float,
                        tan_delta: float, surcharge: float) -> np.ndarray:
    """sigma_n(z) = K sigma_v(z) of Janssen's slot (module docstring)."""
    from solver.scenes import janssen_length, janssen_pressure

    length = janssen_length(half_width, K * tan_delta)
    return K * janssen_pressure(np.asarray(depth, dtype=float), rho_b * g * length, surcharge,
                                length)


@dataclass(frozen=True)
class JanssenFit:
    """K fitted to a wall normal stress profile with wall friction ``tan_delta``;
    ``rms``: rms misfit over the mean stress of the fitted range; ``length``: the Janssen
    length b/(K tan(delta)); ``saturated``: sigma_n at infinite depth, rho_b g b/tan(delta)."""

    K: float
    tan_delta: float
    rms: float
    length: float
    saturated: float


def fit_janssen(depth: np.ndarray, sigma_n: np.ndarray, rho_b: float, g: float,
                half_width: float, tan_delta: float, surcharge: float) -> JanssenFit:
    """Least squares (in Pa: the few points next to the top, where sigma_n is small and
    the top's corner is singular, weigh no more than others) of K in Janssen's sigma_n(z)."""
    depth, sigma_n = np.asarray(depth, dtype=float), np.asarray(sigma_n, dtype=float)
    scale = float(np.mean(sigma_n))

    def residual(q: np.ndarray) -> np.ndarray:
        return (janssen_wall_stress(depth, q[0], rho_b, g, half_width, tan_delta,
                                    surcharge) - sigma_n) / scale

    fit = least_squares(residual, x0=(1.0,), bounds=([1e-3], [1e3]))
    K = float(fit.x[0])
    return JanssenFit(K, tan_delta, float(np.sqrt(np.mean(residual(fit.x) ** 2))),
                      half_width / (K * tan_delta), rho_b * g * half_width / tan_delta)


def wall_stresses(source: Any, wall_x: float, heights: np.ndarray,
                  step: float) -> dict[str, np.ndarray]:
    """Stresses on a vertical wall x = wall_x of a solution, from the Cauchy stress
    -p I + 2 eta D(u) (DESIGN.md §1): the compressive normal stress
    sigma_n = p - 2 eta du_x/dx and the shear stress |tau| = eta |du_y/dx + du_x/dy|
    (du_x/dy = 0 on the wall, u.n = 0), with the x-derivatives by a one-sided difference
    over ``step`` into the material (inside the wall cells, where the P2 velocity is a
    polynomial). Returns columns y, pressure, sigma_n, tau and the mobilised wall
    friction tau / sigma_n (at most tan(delta) on a Coulomb wall; below it where the
    wall sticks)."""
    grid = read_solution(source) if not hasattr(source, "point_data") else source
    heights = np.asarray(heights, dtype=float)
    inward = -math.copysign(1.0, wall_x)
    at_wall = sample_points(grid, np.column_stack([np.full_like(heights, wall_x), heights]),
                            fields=("viscosity",))
    inside = sample_points(grid, np.column_stack([np.full_like(heights, wall_x + inward * step),
                                                  heights]), fields=())
    dux_dx = (inside["u_x"] - at_wall["u_x"]) / (inward * step)
    duy_dx = (inside["u_y"] - at_wall["u_y"]) / (inward * step)
    sigma_n = at_wall["pressure"] - 2 * at_wall["viscosity"] * dux_dx
    tau = np.abs(at_wall["viscosity"] * duy_dx)
    return {"y": heights, "pressure": at_wall["pressure"], "sigma_n": sigma_n, "tau": tau,
            "friction": tau / sigma_n}


@dataclass(frozen=True)
class DeadZone:
    """The stagnant zone in a flat silo's floor-wall corner, where |u| < threshold.

    ``orifice_speed``: mean discharge speed over the orifice, (1/D) int -u_y dx;
    ``threshold = fraction * orifice_speed``; ``area``: one corner's zone (the connected
    region of sub-threshold speed that holds the corner), m^2; ``floor_extent`` /
    ``wall_extent``: how far it reaches along the floor from the wall / up the wall from
    the floor, m; ``spacing``: the sampling grid's spacing (their resolution)."""

    fraction: float
    orifice_speed: float
    threshold: float
    area: float
    floor_extent: float
    wall_extent: float
    spacing: float


def dead_zone(source: Any, width: float, height: float, orifice_width: float,
              fraction: float = 1e-3, spacing: float = 2.5e-4) -> DeadZone:
    """The corner dead zone at x = +W/2 of a silo solution (solution.pvd, folder or grid),
    by sampling |u| at the centres of a square grid of ``spacing`` over 0 <= x <= W/2."""
    grid = read_solution(source) if not hasattr(source, "point_data") else source
    orifice = sample_line(grid, (0.0, 0.0), (0.5 * orifice_width, 0.0), 401, fields=())
    orifice_speed = float(np.trapezoid(-orifice["u_y"], orifice["x"]) / (0.5 * orifice_width))
    threshold = fraction * orifice_speed
    nx, ny = int(round(0.5 * width / spacing)), int(round(height / spacing))
    x = (np.arange(nx) + 0.5) * (0.5 * width / nx)
    y = (np.arange(ny) + 0.5) * (height / ny)
    X, Y = np.meshgrid(x, y)                       # rows: y (floor first), columns: x
    sampled = sample_points(grid, np.column_stack([X.ravel(), Y.ravel()]), fields=())
    speed = np.hypot(sampled["u_x"], sampled["u_y"]).reshape(X.shape)
    labels, _ = ndimage.label(speed < threshold)
    corner = labels[0, -1]
    cell = (0.5 * width / nx) * (height / ny)
    if corner == 0:
        return DeadZone(fraction, orifice_speed, threshold, 0.0, 0.0, 0.0, spacing)
    zone = labels == corner
    floor_run = np.argmin(zone[0, ::-1]) if not zone[0].all() else nx
    wall_run = np.argmin(zone[:, -1]) if not zone[:, -1].all() else ny
    return DeadZone(fraction, orifice_speed, threshold, float(zone.sum() * cell),
                    float(floor_run * 0.5 * width / nx), float(wall_run * height / ny), spacing)
