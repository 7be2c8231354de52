"""The pipe's 1D reference (issue 14, item 3): docs/axisymmetric/pipe_1d.{png,csv},
pipe_1d_accuracy.csv, quoted in docs/axisymmetric/pipe_1d.md.

* pipe_1d.png: exact (Jop et al., phi 0.5 ... 0.6) against the quasistatic closed form,
  scaled velocity and phi across a pipe of W = 50 d for delta = 22, 25, 28 deg, and the
  gap to the closed form as phi_max - phi_min -> 0;
* pipe_1d.csv: that gap per delta and phi_max - phi_min (band widths, largest differences
  of the scaled velocity and of phit, p over rho_p phi_max g R/(2 tan delta)), with the
  planar chute's exact band (slip branch, b = R) beside it;
* pipe_1d_accuracy.csv: the reference's own accuracy: residuals of the force balance, the
  EoS and the flow rate by Gauss quadrature, the friction profile against the closed form
  of a linear G(phi), against DOP853 (rtol 1e-13) and against twice the collocation degree.

The quadratures and the linear-G closed form are the tests' (tests/test_pipe_reference.py),
so that the tables report what the tests check. Usage:

    OMP_NUM_THREADS=1 python studies/pipe_1d.py [--out docs/axisymmetric]
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from solver.pipe_reference import (  # noqa: E402
    PipeReference,
    _newton_collocation,
    _radau_guess,
    exact_pipe,
    pipe_profile,
    pipe_threshold_mass_flow_rate,
    quasistatic_pipe,
)
from solver.reference import exact_chute, threshold_mass_flow_rate  # noqa: E402
from solver.rheology import Rheology  # noqa: E402

from conftest import jop  # noqa: E402
from test_pipe_reference import (  # noqa: E402
    PIPE,
    gauss,
    linear_closed_form,
    linear_rheology,
    mass_flow_by_quadrature,
    split_integral,
)

R, RHO, G, D = PIPE["radius"], PIPE["grain_density"], PIPE["gravity"], PIPE["grain_diameter"]
ANGLES = (22.0, 25.0, 28.0)
SPREADS = (1e-1, 3e-2, 1e-2, 3e-3, 1e-3)
MDOT = 2.0          # kg/s: on the slip branch for every angle here


def rheology(spread: float = 0.1, phi_min: float | None = None) -> Rheology:
    """Jop et al. with phi_max = 0.6 and phi_min = 0.6 - spread (or phi_min)."""
    return jop(phi_max=0.6, phi_min=0.6 - spread if phi_min is None else phi_min)


def closed_form_gap(degrees: float, spread: float) -> dict[str, Any]:
    """The exact pipe against the closed form at one delta and phi_max - phi_min."""
    tan_delta = math.tan(math.radians(degrees))
    rh = rheology(spread)
    ref = exact_pipe(rh, tan_delta=tan_delta, mass_flow_rate=MDOT, **PIPE)
    qs = quasistatic_pipe(rh, R, tan_delta)
    slot = {"grain_diameter": D, "grain_density": RHO, "gravity": G, "half_width": R}
    slot_threshold = threshold_mass_flow_rate(rh, tan_delta=tan_delta, **slot)
    planar = exact_chute(rh, tan_delta=tan_delta, mass_flow_rate=2 * slot_threshold, **slot)
    r = np.linspace(0.0, R, 2001)
    phit = (rh.phi_max - ref.solid_fraction(r)) / spread
    return {"delta_deg": degrees, "spread": spread, "branch": ref.branch,
            "band_exact_d": ref.band_width / D, "band_closed_form_d": qs.band_width / D,
            "band_planar_exact_d": planar.band_width / D,
            "max_scaled_velocity_gap": float(np.max(np.abs(ref.scaled_velocity(r)
                                                           - qs.scaled_velocity(r)))),
            "max_phit_gap": float(np.max(np.abs(phit - qs.phit(r)))),
            "pressure_over_quasistatic": ref.pressure * 2 * tan_delta / (RHO * rh.phi_max * G * R)}


def balances(ref: PipeReference) -> dict[str, float]:
    """Largest relative residuals of the force balance, the EoS and the flow rate."""
    rate = math.sqrt(ref.pressure / RHO) / D
    u_wall, u_axis = float(ref.velocity(R)), float(ref.velocity(0.0))
    force = max(abs(ref.pressure * r * float(ref.friction(r)) / (RHO * G * split_integral(
        ref, lambda q: ref.solid_fraction(q) * q, r)) - 1) for r in np.linspace(1e-4, R, 23))
    eos = 0.0
    for r in np.linspace(0.0, R, 17):
        lo = max(r, ref.yield_radius)
        drop = gauss(lambda q: rate * ref.rheology.F(ref.solid_fraction(q)), lo, R) if lo < R else 0
        eos = max(eos, abs(float(ref.velocity(r)) - u_wall - drop) / (u_axis - u_wall))
    return {"force_balance": force, "eos": eos,
            "mass_flow_rate_residual": abs(mass_flow_by_quadrature(ref) / ref.mass_flow_rate - 1)}


def profile_checks(rh: Rheology, top: float | None, ref: PipeReference) -> dict[str, float]:
    """s(t) against DOP853 on the same ODE and against twice the collocation degree."""
    profile = pipe_profile(rh, top)
    guess, span = _radau_guess(rh, top)
    t = np.linspace(*span, 3001)
    doubled = _newton_collocation(rh, span, 2 * (len(profile.friction.coef) + 8), guess)
    sol = solve_ivp(lambda tt, y: [math.exp(tt) * rh.G_inverse(y[0], tol=0.0)[0] - y[0]],
                    span, [rh.G_jammed], method="DOP853", rtol=1e-13, atol=1e-16,
                    dense_output=True)
    return {"degree": len(profile.friction.coef) - 1,
            "vs_doubled_degree": float(np.max(np.abs(doubled(t) - profile.friction(t)))),
            "vs_dop853": float(np.max(np.abs(sol.sol(t)[0] - profile.friction(t))))}


def accuracy_rows() -> list[dict[str, Any]]:
    rows = []
    tan25 = math.tan(math.radians(25.0))
    for phi_min in (0.5, 0.3):
        rh = rheology(phi_min=phi_min)
        threshold = pipe_threshold_mass_flow_rate(rh, tan_delta=tan25, **PIPE)
        for case, tan_delta, mdot in (("slip 25 deg", tan25, 3 * threshold),
                                      ("stuck 25 deg", tan25, 0.4 * threshold),
                                      ("no-slip", None, 1.0)):
            ref = exact_pipe(rh, tan_delta=tan_delta, mass_flow_rate=mdot, **PIPE)
            rows.append({"case": case, "phi_min": phi_min, "mdot_kg_s": mdot,
                         **balances(ref), **profile_checks(rh, tan_delta, ref)})
    lin = linear_rheology()
    for degrees in (25.0, 40.0):
        tan_delta = math.tan(math.radians(degrees))
        ref = exact_pipe(lin, tan_delta=tan_delta, mass_flow_rate=20.0, **PIPE)
        x_w = brentq(lambda x: linear_closed_form(lin, x) - tan_delta, 1.3, 10.0, xtol=1e-15)
        r = np.linspace(ref.yield_radius, R, 2001)
        rows.append({"case": f"linear G slip {degrees:g} deg", "phi_min": 0.5,
                     "mdot_kg_s": 20.0, **balances(ref),
                     "vs_closed_form": float(np.max(np.abs(
                         ref.friction(r) - linear_closed_form(lin, x_w * r / R)))),
                     "pressure_vs_closed_form": abs(ref.pressure * x_w / (RHO * G * R) - 1)})
    return rows


def plot(gaps: list[dict[str, Any]], path: Path) -> None:
    figure = Figure(figsize=(13, 4.2), layout="constrained")
    velocity, fraction, gap = figure.subplots(1, 3)
    r = np.linspace(0.0, R, 801)
    rh = rheology()
    for degrees, color in zip(ANGLES, ("C0", "C1", "C2")):
        tan_delta = math.tan(math.radians(degrees))
        ref = exact_pipe(rh, tan_delta=tan_delta, mass_flow_rate=MDOT, **PIPE)
        qs = quasistatic_pipe(rh, R, tan_delta)
        label = f"delta = {degrees:g} deg"
        dashed = "closed form (dashed)" if degrees == ANGLES[-1] else None
        velocity.plot(r / R, ref.scaled_velocity(r), color=color, label=f"exact, {label}")
        velocity.plot(r / R, qs.scaled_velocity(r), color=color, ls="--", label=dashed)
        fraction.plot(r / R, ref.solid_fraction(r), color=color, label=f"exact, {label}")
        fraction.plot(r / R, rh.phi_max - (rh.phi_max - rh.phi_min) * qs.phit(r), color=color,
                      ls="--", label=dashed)
        rows = [g for g in gaps if g["delta_deg"] == degrees]
        spread = [g["spread"] for g in rows]
        gap.loglog(spread, [g["max_scaled_velocity_gap"] for g in rows], "o-", color=color,
                   label=f"max |u~ - u~_qs|, {label}")
        gap.loglog(spread, [abs(g["band_exact_d"] / g["band_closed_form_d"] - 1) for g in rows],
                   "s:", color=color, label=f"band width, relative, {label}")
    velocity.set(xlabel="r / R", ylabel="(u - u_slip) / (u_max - u_slip)", xlim=(0.7, 1),
                 title=f"scaled velocity, W = {2 * R / D:g} d, phi 0.5 ... 0.6")
    fraction.set(xlabel="r / R", ylabel="solid fraction phi", xlim=(0.7, 1), title="phi(r)")
    gap.set(xlabel="phi_max - phi_min", ylabel="gap to the closed form",
            title="exact -> closed form (first order)")
    for axes in (velocity, fraction, gap):
        axes.grid(alpha=0.3)
        axes.legend(fontsize=7)
    figure.savefig(path, dpi=110)


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    columns = list(dict.fromkeys(key for row in rows for key in row))
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({key: (f"{value:.6g}" if isinstance(value, float) else value)
                             for key, value in row.items()})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "axisymmetric")
    out = parser.parse_args().out
    out.mkdir(parents=True, exist_ok=True)
    gaps = [closed_form_gap(degrees, spread) for degrees in ANGLES for spread in SPREADS]
    write_csv(out / "pipe_1d.csv", gaps)
    write_csv(out / "pipe_1d_accuracy.csv", accuracy_rows())
    plot(gaps, out / "pipe_1d.png")


if __name__ == "__main__":
    main()
