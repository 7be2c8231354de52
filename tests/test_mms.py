"""Verification of the full system by manufactured solutions (tests/mms.py builds them).

A smooth (u, p), and with it phi = F^-1(I(u, p)), on unstructured gmsh meshes of a
square of side 20 d, with shear everywhere (|gamma_dot| >= U/L, I in 0.18-0.28, phi in
0.572-0.582, eta varying by a factor 1.7: the nonlinear viscosity is active, nothing is
jammed), inertia on, a mass source (div(rho u) != 0) and the momentum source of the
strong equations (coded in tests/mms.py independently of solver/forms.py). Newton
starts from (0.95 u_e, 1.05 p_e). Meshes h = L/8 ... L/64; the rates of the last two
pairs are asserted (run with -s to see the tables).

Boundary set-up of every case: the inflow edge (a = 0) has u = u_exact and its mass
flux rho_e u_e.n given as data (the edge is no boundary condition of the forms); the
top (b = 1, u tangential) has u = u_exact; the outflow edge (a = 1) is an ``Opening``
loaded with the exact traction (a boundary source), which also fixes the pressure.

Findings the tests pin down (details in the docstrings):

* the exact solution satisfies the forms' weak form up to quadrature error: the weak
  form is consistent with DESIGN.md §1-2 (test_exact_solution_satisfies_the_forms);
* Taylor-Hood rates 3 / 2 / 2 (test_taylor_hood_rates);
* Coulomb wall by Nitsche on a wall inclined at 30 deg: rates 3 / 2 / 2 and |u.n| on
  the wall -> 0 at rate ~2.9 with the Nitsche normal stress -n.sigma.n + gamma_N
  eta/h_n u.n as friction threshold (solver.friction_threshold: nitsche); with the
  default -n.sigma.n (the discrete stress, O(h^2) on the wall) the velocity L2 rate is
  2, H1 and pressure 2 (test_coulomb_wall_inclined);
* an ``Opening`` through which the grains *enter* does not converge: its mass-equation
  term int rho(u_h, p_h) u.n q leaves the density without inflow data, and the errors
  grow under refinement from the inflow edge (test_traction_inflow_opening: xfail).
"""

from __future__ import annotations

import dolfinx_solver  # noqa: F401  (MPI before dolfinx)

import dataclasses
import math

import pytest
from mpi4py import MPI

from solver import forms as gf
from solver.case import SolverOptions

import mms

COMM = MPI.COMM_WORLD
SOLUTION = mms.Manufactured()
REFINEMENTS = (8, 16, 32, 64)          # cells per side: h = L/8 ... L/64
OPTIONS = dataclasses.replace(    # the forms' Galerkin mass equation: no pressure stabilisation
    gf.FormOptions.from_solver(SolverOptions()), eps_hat=1e-3, eps_u_hat=1e-3, inertia=True,
    pressure_stabilization=0.0, shear_rate_resolution=0.0)   # and the model's own |gamma_dot|
WALL_ANGLE_DEG = 30.0                  # inclination of the Coulomb wall
FRICTION_ANGLE_DEG = 25.0
TOLERANCE = 0.15

BULK = {"wall": "dirichlet", "top": "dirichlet", "inlet": "inflow", "outlet": "traction"}
COULOMB = BULK | {"wall": "coulomb"}
TRACTION_INFLOW = BULK | {"inlet": "traction"}


def domain(cells_per_side: int, angle_deg: float):
    return mms.rotated_square(COMM, SOLUTION.side, angle_deg, SOLUTION.side / cells_per_side)


def study(kinds: dict[str, str], angle_deg: float, refinements=REFINEMENTS,
          variants: dict[str, float] | None = None, options: gf.FormOptions = OPTIONS
          ) -> dict[str, list[mms.Record]]:
    """Records per mesh; ``variants`` maps a name to tan(delta) of the Coulomb wall
    (the same compiled forms are re-solved with the constant changed)."""
    variants = variants or {"": None}
    records: dict[str, list[mms.Record]] = {name: [] for name in variants}
    for cells in refinements:
        problem = mms.build(domain(cells, angle_deg), SOLUTION, angle_deg, kinds, options,
                            friction_angle_deg=FRICTION_ANGLE_DEG)
        for name, tan_delta in variants.items():
            if tan_delta is not None:
                problem.forms.boundary_constants["wall"].value = tan_delta
            records[name].append(mms.solve_and_measure(problem))
    return records


def last_rates(records: list[mms.Record], key: str, pairs: int = 2) -> list[float]:
    return mms.rates(records, key)[-pairs:]


def report(title: str, records: list[mms.Record]) -> None:
    if COMM.rank == 0:
        print("\n" + mms.table(title, records, SOLUTION.grain_diameter))


# -- consistency of the weak form with the strong equations -----------------------------
def test_exact_solution_satisfies_the_forms():
    """The residual of the forms, with the sources, at the exact solution itself (UFL
    replaced into the forms) is quadrature error only: 1e-5 of the residual at the
    exact solution's interpolant on the same mesh. Exercises bulk, Coulomb wall, traction
    opening and inflow terms: a wrong sign or factor in any of them would leave O(1)."""
    problem = mms.build(domain(8, WALL_ANGLE_DEG), SOLUTION, WALL_ANGLE_DEG, COULOMB, OPTIONS,
                        friction_angle_deg=FRICTION_ANGLE_DEG)
    exact, interpolant = mms.exact_residual(problem)
    if COMM.rank == 0:
        print(f"\n|R(u_e, p_e)| = {exact:.3e}, |R(I_h u_e, I_h p_e)| = {interpolant:.3e}")
    assert interpolant > 1e-3
    assert exact < 1e-4 * interpolant


# -- 1. Taylor-Hood rates in the bulk --------------------------------------------------
@pytest.fixture(scope="module")
def bulk_records() -> list[mms.Record]:
    records = study(BULK, 0.0)[""]
    report("MMS bulk: square, Dirichlet inflow + top + wall, traction outlet", records)
    return records


def test_manufactured_regime():
    """Sheared everywhere, I moderate, phi and eta vary: the nonlinearity is active."""
    problem = mms.build(domain(8, 0.0), SOLUTION, 0.0, BULK, OPTIONS)
    ranges = mms.exact_ranges(problem)
    if COMM.rank == 0:
        print("\nexact ranges:", {k: (round(float(a), 4), round(float(b), 4))
                                 for k, (a, b) in ranges.items()})
    low, high = ranges["inertial_number"]
    assert 0.05 < low and high < 0.5
    assert ranges["solid_fraction"][1] - ranges["solid_fraction"][0] > 5e-3
    assert ranges["viscosity"][1] > 1.2 * ranges["viscosity"][0]


def test_taylor_hood_rates(bulk_records):
    expected = {"u_L2": 3.0, "u_H1": 2.0, "p_L2": 2.0}
    for key, order in expected.items():
        for rate in last_rates(bulk_records, key):
            assert abs(rate - order) < TOLERANCE, (key, mms.rates(bulk_records, key))
    assert bulk_records[-1].errors["u_L2"] < 1e-6
    assert all(r.iterations <= 8 for r in bulk_records)


def test_shear_rate_cell_term_is_consistent(bulk_records):
    """The shear rate's cell term (solver.regularization.shear_rate_resolution, here
    kappa_h = 0.125) changes |gamma_dot|^2 by O(h^2) where the flow is smooth: with it the
    velocity still converges to the exact solution, at second order at least, and its
    error stays within a few times the Taylor-Hood error of the model itself."""
    kappa = 0.125
    records = study(BULK, 0.0, refinements=REFINEMENTS[:3],
                    options=dataclasses.replace(OPTIONS, shear_rate_resolution=kappa))[""]
    report(f"MMS bulk with the shear rate's cell term, kappa_h = {kappa:g}", records)
    for rate in last_rates(records, "u_L2"):
        assert rate > 2.0 - TOLERANCE, mms.rates(records, "u_L2")
    for with_term, without in zip(records, bulk_records, strict=False):
        assert with_term.errors["u_L2"] < 4 * without.errors["u_L2"]     # measured 1.8


# -- 2. Coulomb slip on an inclined wall (Nitsche) -----------------------------------------
@pytest.fixture(scope="module")
def coulomb_records() -> dict[str, list[mms.Record]]:
    tan_delta = math.tan(math.radians(FRICTION_ANGLE_DEG))
    records = study(COULOMB, WALL_ANGLE_DEG, variants={"coulomb": tan_delta, "free_slip": 0.0},
                    options=dataclasses.replace(OPTIONS, friction_threshold="nitsche"))
    records["stress_threshold"] = study(COULOMB, WALL_ANGLE_DEG,
                                        variants={"": tan_delta})[""]
    report(f"MMS Coulomb wall inclined at {WALL_ANGLE_DEG:g} deg, tan(delta) = {tan_delta:.3f}",
           records["coulomb"])
    report("MMS same wall, free slip (tan(delta) = 0)", records["free_slip"])
    report("MMS same wall, friction threshold -n.sigma.n (solver.friction_threshold: stress)",
           records["stress_threshold"])
    return records


def test_coulomb_wall_inclined(coulomb_records):
    """u.n = 0 and the Coulomb law by Nitsche on a wall at 30 deg, with slip everywhere
    along it and sigma_n > 0; gravity stays vertical."""
    records = coulomb_records["coulomb"]
    for key, order in {"u_L2": 3.0, "u_H1": 2.0, "p_L2": 2.0}.items():
        for rate in last_rates(records, key):
            assert abs(rate - order) < TOLERANCE, (key, mms.rates(records, key))
    un = [r.errors["un_wall"] for r in records]
    assert all(b < a for a, b in zip(un, un[1:]))
    assert min(last_rates(records, "un_wall")) > 2.5
    assert un[-1] < 1e-7
    # the default threshold -n.sigma.n: the discrete stress's O(h^2) error on the wall
    # costs the velocity L2 rate one order (measured 1.96); H1 and pressure stay optimal
    stress = coulomb_records["stress_threshold"]
    for rate in last_rates(stress, "u_L2"):
        assert abs(rate - 2.0) < TOLERANCE, mms.rates(stress, "u_L2")
    for key in ("u_H1", "p_L2"):
        for rate in last_rates(stress, key):
            assert abs(rate - 2.0) < TOLERANCE, (key, mms.rates(stress, key))
    # the same wall without friction (the Nitsche no-penetration part alone)
    free = coulomb_records["free_slip"]
    for key, order in {"u_L2": 3.0, "u_H1": 2.0, "p_L2": 2.0}.items():
        for rate in last_rates(free, key):
            assert abs(rate - order) < TOLERANCE, (key, mms.rates(free, key))


# -- known limitation: grains entering through a traction Opening ---------------------------
@pytest.mark.xfail(strict=False, reason=(
    "an Opening's mass term int rho(u_h, p_h) u.n q on an inflow leaves the density (phi) "
    "without inflow data: errors grow under refinement from the inflow edge; prescribing "
    "rho_in u.n q where u.n < 0 restores rates 3/2/2 (see the report of tests/test_mms.py)"))
def test_traction_inflow_opening():
    records = study(TRACTION_INFLOW, 0.0, refinements=(8, 16, 32))[""]
    report("MMS traction Opening at the inflow (known limitation)", records)
    for key, order in {"u_L2": 3.0, "u_H1": 2.0, "p_L2": 2.0}.items():
        for rate in last_rates(records, key, pairs=1):
            assert abs(rate - order) < TOLERANCE, (key, mms.rates(records, key))
