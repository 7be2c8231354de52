"""The regularised law (solver.regularization) gives the same numbers with numpy and UFL,
and its pieces have the properties the forms rely on."""

from __future__ import annotations

import dolfinx_solver  # noqa: F401  (MPI before dolfinx)

import math

import numpy as np
import pytest
import ufl
from dolfinx import fem, mesh
from mpi4py import MPI

from solver.regularization import RegularisedLaw, Scales

from conftest import jop

D, RHO_P, G = 1e-3, 2500.0, 9.81
HATS = {"eps_hat": 1e-3, "eps_u_hat": 1e-4, "pressure_floor_hat": 0.5, "inertial_number_cap": 1.5}
PRESSURES = (-50.0, -1.0, 0.0, 0.3, 12.0, 3e3)          # Pa: tension, floor, dense flow
RATES = (0.0, 1e-3, 0.2, 5.0, 80.0, 3e3)                 # |gamma_dot| [1/s]


def numpy_law() -> RegularisedLaw:
    return RegularisedLaw.from_dimensionless(jop(), Scales(D, RHO_P, G), **HATS)


def ufl_values(rate: float, p: float) -> dict[str, float]:
    """The law's fields by UFL on a one-cell mesh, inputs as fem.Constants."""
    domain = mesh.create_unit_square(MPI.COMM_SELF, 1, 1)

    def constant(value: float) -> fem.Constant:
        return fem.Constant(domain, np.float64(value))
    rh = jop()
    constants = {k: constant(v) for k, v in rh.parameters.items()}
    scales = Scales(constant(D), constant(RHO_P), ufl.sqrt(constant(G) ** 2), "ufl")
    law = RegularisedLaw.from_dimensionless(
        rh, scales, constants=constants, **{k: constant(v) for k, v in HATS.items()})
    fields = law_fields(law, constant(rate) ** 2, constant(p))
    values = {}
    for name, expr in fields.items():
        compiled = fem.Expression(expr, np.array([[1 / 3, 1 / 3]]))
        values[name] = float(compiled.eval(domain, np.array([0], dtype=np.int32)).ravel()[0])
    return values


def law_fields(law: RegularisedLaw, rate_squared, p) -> dict:
    rate_eps = law.shear_rate(rate_squared)
    p_plus = law.floored_pressure(p)
    inertial = law.inertial_number(rate_eps, p_plus)
    phi = law.solid_fraction(rate_eps, p_plus)
    friction = law.friction(phi)
    return {"rate_eps": rate_eps, "p_plus": p_plus, "inertial_number": inertial, "phi": phi,
            "friction": friction, "viscosity": law.viscosity(p_plus, friction, rate_eps),
            "slip_factor": law.slip_factor(rate_squared * 1e-6)}


@pytest.mark.parametrize("p", PRESSURES)
def test_numpy_and_ufl_agree(p):
    law = numpy_law()
    for rate in RATES:
        expected = law_fields(law, np.float64(rate) ** 2, np.float64(p))
        got = ufl_values(rate, p)
        for name, value in expected.items():
            assert got[name] == pytest.approx(float(value), rel=1e-13, abs=1e-300), (name, rate)


def test_floor_is_smooth_positive_and_invertible():
    law = numpy_law()
    floor = HATS["pressure_floor_hat"] * RHO_P * G * D
    p = np.array([-1e8, -1e3, -floor, 0.0, floor, 1e3, 1e8])
    p_plus = law.floored_pressure(p)
    assert np.all(p_plus > 0)
    assert p_plus[3] == pytest.approx(floor / 2)
    assert p_plus[-1] == pytest.approx(1e8, rel=1e-12)     # p for p >> floor
    assert law.pressure_of_floored(p_plus[2:]) == pytest.approx(p[2:], rel=1e-9, abs=1e-12)


def test_cap_limits_the_inertial_number_and_leaves_dense_flow_alone():
    """I / (1 + (I/I_max)^8)^(1/8) of I = d |gamma_dot|_eps sqrt(rho_p / p_+): I at dense
    flow, I_max at p_+ = 0, falling as p_+ grows."""
    law = numpy_law()
    rate = np.float64(20.0)
    dense = (D * 20.0 / 0.15) ** 2 * RHO_P          # the p at which I = 0.15
    assert law.capped_inertial_number(rate, dense) == pytest.approx(0.15, rel=1e-8)
    assert law.capped_inertial_number(rate, np.float64(0.0)) == pytest.approx(1.5, rel=1e-14)
    p = np.linspace(0.0, 1.0, 101) * dense
    assert np.all(np.diff(law.capped_inertial_number(rate, p)) <= 0)


def test_scales_and_the_shear_stress_of_simple_shear():
    scales = Scales(D, RHO_P, G)
    assert scales.shear_rate == pytest.approx(math.sqrt(G / D))
    assert scales.velocity == pytest.approx(math.sqrt(G * D))
    assert scales.momentum_residual == pytest.approx(RHO_P * G * D * D)
    law = numpy_law()
    rate, p = 30.0, 1e4        # p mu(I) (DESIGN.md §1) at |gamma_dot|_eps, far above the floor
    eps = HATS["eps_hat"] * math.sqrt(G / D)
    rate_eps = math.hypot(rate, eps)
    mu = jop().G(jop().F_inverse(D * rate_eps * math.sqrt(RHO_P / p)))
    assert law.shear_stress(np.float64(rate), p) == pytest.approx(p * mu * rate / rate_eps,
                                                                  rel=1e-8)
