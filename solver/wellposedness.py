"""Barker-Gray well-posedness of the local mu(I) law (Barker et al. 2015, JFM 779, 794-818).

For incompressible flow with the local rheology mu(I), Barker, Schaeffer, Bohorquez and
Gray show that the equations are ill-posed (short waves grow without bound) where

    C(I) = 4 nu^2 - 4 nu + mu^2 (1 - nu/2)^2 >= 0,     nu = I mu'(I) / mu(I),

and well-posed where C < 0. Here mu(I) is the model's friction at inertial number I,
mu(I) = G(F^-1(I)) (DESIGN.md §1; for the Pouliquen preset the Jop et al. law). The
rate-independent limits are ill-posed: nu -> 0+ as I -> 0 and as I -> inf, so C tends
(from below) to mu(0)^2 > 0 and mu(inf)^2 > 0, mu_s^2 and mu_2^2 for the preset. With
the Jop et al. parameters the law is well-posed only for 0.01935 < I < 0.8523. The
compressible model of the paper is only partly regularized by its dilatancy (Barker et
al. 2017), so C is a diagnostic of where results may depend on the mesh.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import brentq

from solver.rheology import Rheology

_LOG_STEP = 1e-3     # step in ln I of the fourth-order difference for nu
SHEARED_INERTIAL_NUMBER = 1e-4
"""I above which the material counts as sheared. The jammed core of a regularized run
has I = d eps sqrt(rho_p/p) ~ 1e-7 (eps_hat = 1e-6), the chutes' bands reach I ~ 0.1:
the threshold separates the two by three decades either way."""


def friction(rheology: Rheology, inertial_number: np.ndarray | float) -> np.ndarray:
    """mu(I) = G(F^-1(I)) (numpy)."""
    I = np.asarray(inertial_number, dtype=float)
    return np.asarray(rheology.G(rheology.F_inverse(I)), dtype=float) * np.ones_like(I)


def friction_exponent(rheology: Rheology, inertial_number: np.ndarray | float) -> np.ndarray:
    """nu = I mu'(I)/mu(I) = d ln mu / d ln I (numpy), 0 at I = 0.

    Fourth-order central difference in ln I with step 1e-3: absolute error ~1e-12 for
    smooth mu(I), for every expression a Rheology allows (abs included).
    """
    I = np.asarray(inertial_number, dtype=float)
    positive = np.where(I > 0, I, 1.0)

    def log_mu(k: int) -> np.ndarray:
        return np.log(friction(rheology, positive * np.exp(k * _LOG_STEP)))

    nu = (8 * (log_mu(1) - log_mu(-1)) - (log_mu(2) - log_mu(-2))) / (12 * _LOG_STEP)
    return np.where(I > 0, nu, 0.0)


def criterion(mu: Any, nu: Any) -> Any:
    """C = 4 nu^2 - 4 nu + mu^2 (1 - nu/2)^2 (numpy or UFL operands); ill-posed where C >= 0."""
    return 4 * nu**2 - 4 * nu + mu**2 * (1 - nu / 2) ** 2


def barker_gray(rheology: Rheology, inertial_number: np.ndarray | float) -> np.ndarray:
    """C(I) of the rheology (numpy); the law is ill-posed where C >= 0."""
    return criterion(friction(rheology, inertial_number),
                     friction_exponent(rheology, inertial_number))


def barker_gray_ufl(rheology: Rheology, inertial_number: Any,
                    constants: dict[str, Any] | None = None) -> Any:
    """C as a UFL expression of the inertial number (any UFL expression, e.g. a Function).

    mu'(I) is UFL's exact derivative (``ufl.variable`` + ``ufl.diff``); ``constants``
    are the rheology parameters as the forms hold them (floats or dolfinx Constants).
    Interpolate the result to output it as a field.
    """
    import ufl
    from ufl.algorithms import expand_derivatives

    I = ufl.variable(inertial_number)
    mu = rheology.G(rheology.F_inverse(I, "ufl", constants), "ufl", constants)
    nu = I * ufl.diff(mu, I) / mu
    return expand_derivatives(criterion(mu, nu))


def ill_posed_ufl(rheology: Rheology, inertial_number: Any,
                  constants: dict[str, Any] | None = None) -> Any:
    """1 where the material is sheared (I > SHEARED_INERTIAL_NUMBER) and C >= 0, else 0
    (UFL). The jammed core, where the rate-independent limit is ill-posed but nothing
    flows, counts as 0."""
    import ufl

    C = barker_gray_ufl(rheology, inertial_number, constants)
    sheared = ufl.gt(inertial_number, SHEARED_INERTIAL_NUMBER)
    return ufl.conditional(ufl.And(sheared, ufl.ge(C, 0)), 1.0, 0.0)


def well_posed_intervals(rheology: Rheology, I_min: float = 1e-8, I_max: float = 1e3,
                         samples: int = 2001) -> list[tuple[float, float]]:
    """The ranges of I in [I_min, I_max] where C < 0, ends to ~1e-11 relative.

    C is sampled on a logarithmic grid and every sign change refined by Brent's method,
    so an interval narrower than the grid spacing (ratio (I_max/I_min)^(1/samples)) can
    be missed. An interval cut by I_min or I_max is reported with that end.
    """
    I = np.logspace(np.log10(I_min), np.log10(I_max), samples)
    C = barker_gray(rheology, I)

    def root(k: int) -> float:
        return brentq(lambda i: float(barker_gray(rheology, i)), I[k], I[k + 1],
                      xtol=1e-300, rtol=1e-14)

    ill = C >= 0
    intervals, start = [], (None if ill[0] else I_min)
    for k in np.flatnonzero(ill[1:] != ill[:-1]):
        if ill[k]:
            start = root(k)
        else:
            intervals.append((start, root(k)))
            start = None
    if start is not None:
        intervals.append((start, I_max))
    return intervals


def ill_posed_fraction(rheology: Rheology, inertial_number: np.ndarray,
                       weights: np.ndarray | None = None,
                       min_inertial_number: float = SHEARED_INERTIAL_NUMBER) -> float:
    """Share of the sheared region where the law is ill-posed (C >= 0).

    The sheared region is where I > ``min_inertial_number`` (the jammed core, I -> 0, is
    excluded: there the material does not flow); ``weights`` are the areas (or lengths)
    carried by each value, e.g. cell areas; equal weights by default. NaN if nothing
    is sheared.
    """
    I = np.asarray(inertial_number, dtype=float)
    w = np.ones_like(I) if weights is None else np.asarray(weights, dtype=float)
    sheared = I > min_inertial_number
    total = np.sum(w[sheared])
    if total == 0:
        return float("nan")
    ill = barker_gray(rheology, I[sheared]) >= 0
    return float(np.sum(w[sheared][ill]) / total)
