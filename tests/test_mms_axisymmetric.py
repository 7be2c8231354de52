"""Verification of the axisymmetric system in (r, z) by manufactured solutions
(tests/mms_axisymmetric.py builds them; the planar study is tests/test_mms.py).

A smooth (u, p) on the meridian half plane of a truncated cone: the axis r = 0, an
outflow bottom, a wall inclined at 30 deg, an inflow top; u_r = 0 on the axis, the flow
tangential to the wall and slipping along it, I in 0.17 ... 0.43, phi in 0.557 ...
0.583, eta varying by 2.2x, inertia on, div(rho u) != 0, the hoop rate u_r / r nonzero.
The sources come from the strong cylindrical equations, written component by component
independently of solver/forms.py and solver/coordinates.py. Newton starts from
(0.95 u_e, 1.05 p_e).

Two meshes here (h = L/16, L/32), one rate each, within 0.15 of the planar Taylor-Hood
rates (3 / 2 / 2 for velocity L2 / H1 / pressure L2). The study over L/8 ... L/128
(studies/mms_axisymmetric.py, docs/axisymmetric/mms.csv) measured 3.00 / 2.00 / 2.00 on
the bulk and 3.00 / 2.00 / 2.02 with the Coulomb wall (u.n on the wall at rate 3.06).
"""

from __future__ import annotations

import dolfinx_solver  # noqa: F401  (MPI before dolfinx)

import dataclasses

import pytest
from mpi4py import MPI

from solver import forms as gf
from solver.case import SolverOptions
from solver.snes import NewtonOptions

import mms
import mms_axisymmetric as ma

COMM = MPI.COMM_WORLD
SOLUTION = ma.ManufacturedRZ()
MESHES = (16, 32)                  # cells along the height: h = L/16, L/32
OPTIONS = dataclasses.replace(     # Galerkin mass equation, as tests/test_mms.py
    gf.FormOptions.from_solver(SolverOptions()), eps_hat=1e-3, eps_u_hat=1e-3, inertia=True,
    pressure_stabilization=0.0, shear_rate_resolution=0.0)
NITSCHE = dataclasses.replace(OPTIONS, friction_threshold="nitsche")
NEWTON = dataclasses.replace(NewtonOptions.from_solver(SolverOptions()), max_iterations=30)
TOLERANCE = 0.15
ORDERS = {"u_L2": 3.0, "u_H1": 2.0, "p_L2": 2.0}

BULK = {"wall": "dirichlet", "inlet": "inflow", "outlet": "traction"}
COULOMB = BULK | {"wall": "coulomb"}


def domain(cells: int):
    return ma.truncated_cone(COMM, SOLUTION.bottom_radius, SOLUTION.height, SOLUTION.angle_deg,
                             SOLUTION.height / cells)


def study(kinds: dict[str, str], options: gf.FormOptions) -> list[mms.Record]:
    records = [ma.solve_and_measure(ma.build(domain(cells), SOLUTION, kinds, options), NEWTON)
               for cells in MESHES]
    if COMM.rank == 0:
        print("\n" + mms.table(f"axisymmetric MMS {kinds}", records, SOLUTION.grain_diameter))
    return records


def assert_rates(records: list[mms.Record]) -> None:
    for key, order in ORDERS.items():
        (rate,) = mms.rates(records, key)
        assert abs(rate - order) < TOLERANCE, (key, rate)


def test_exact_solution_satisfies_the_forms():
    """The forms' residual with the sources at the exact solution itself is quadrature
    error only (measured 7e-6 of the residual at its interpolant, L/8): the weak form in
    (r, z), its r weights, hoop terms, Coulomb wall and the axis without a traction term
    are consistent with the strong cylindrical equations."""
    problem = ma.build(domain(8), SOLUTION, COULOMB, OPTIONS)
    exact, interpolant = mms.exact_residual(problem)
    if COMM.rank == 0:
        print(f"\n|R(u_e, p_e)| = {exact:.3e}, |R(I_h u_e, I_h p_e)| = {interpolant:.3e}")
    assert interpolant > 1e-3
    assert exact < 1e-4 * interpolant


def test_manufactured_regime():
    """Sheared (and dilated) everywhere, I moderate, phi and eta vary, the axis included
    (DG2 nodes on r = 0: the hoop rate there is F_r, no division)."""
    ranges = ma.exact_ranges(ma.build(domain(8), SOLUTION, BULK, OPTIONS))
    low, high = ranges["inertial_number"]
    assert 0.05 < low and high < 0.5
    assert ranges["solid_fraction"][1] - ranges["solid_fraction"][0] > 1e-2
    assert ranges["viscosity"][1] > 1.5 * ranges["viscosity"][0]


@pytest.fixture(scope="module")
def bulk() -> list[mms.Record]:
    return study(BULK, OPTIONS)


def test_taylor_hood_rates(bulk):
    assert_rates(bulk)
    assert bulk[-1].errors["u_L2"] < 2e-6
    assert all(r.iterations <= 8 for r in bulk)


def test_coulomb_wall_inclined():
    """u.n = 0 and the Coulomb law by Nitsche on the cone's wall (friction threshold
    "nitsche", as in the planar test): the planar rates, and u.n on the wall -> 0."""
    records = study(COULOMB, NITSCHE)
    assert_rates(records)
    (rate,) = mms.rates(records, "un_wall")
    assert rate > 2.5
    assert records[-1].errors["un_wall"] < 1e-6

