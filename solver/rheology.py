"""Constitutive functions F(phi) and G(phi) of the mixing-length model.

The paper (Artoni, Santomaso, Canu) closes the steady equations with

* viscosity, eq. (eta2):        eta = p G(phi) / |gamma_dot|
* equation of state, eq. (EoS): p = rho_p h(phi) (|gamma_dot| d)^2, written with
  F = h^(-1/2) as               d |gamma_dot| = sqrt(p / rho_p) F(phi)

so that G is the friction coefficient (deviatoric stress / p) and F is the inertial
number I = d |gamma_dot| sqrt(rho_p / p). Both are functions of phi only.

One definition serves every consumer: F, G (and F^-1, used by the finite-element
forms to eliminate phi) are Python expressions, evaluated either with numpy (1D
references, post-processing) or with UFL (forms), with the parameters supplied as
floats or as ``dolfinx.fem.Constant``. The expressions may use

    phi, phit = (phi_max - phi)/(phi_max - phi_min), I (in F_inverse only),
    mu_s, mu_2, I0, phi_max, phi_min,
    sqrt, exp, log, tanh, atan, abs, pi

The Pouliquen / Jop et al. preset is the paper's eq. (hyps):

    F(phi) = phit,    G(phi) = mu_s + (mu_2 - mu_s) / (I0/phit + 1)

written below as mu_s + (mu_2 - mu_s) phit / (I0 + phit), the same function, which
stays finite at phit = 0 (the jammed state phi = phi_max).
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass, field
from types import CodeType
from typing import Any

import numpy as np

PARAMETER_NAMES = ("mu_s", "mu_2", "I0", "phi_max", "phi_min")
FUNCTION_NAMES = ("sqrt", "exp", "log", "tanh", "atan", "abs", "pi")

POULIQUEN_F = "phit"
POULIQUEN_G = "mu_s + (mu_2 - mu_s) * phit / (I0 + phit)"
POULIQUEN_F_INVERSE = "phi_max - (phi_max - phi_min) * I"


class RheologyError(ValueError):
    """An F/G/F_inverse expression that cannot be used."""


NUMBER = "_number"
"""What a number of an expression is compiled into a call of: numpy's float64 for the numpy
backend (1/0 and 9**9**9 give inf, as everywhere else in numpy, instead of raising or
running for ever with Python's numbers), float for UFL."""


def _numpy_functions() -> dict[str, Any]:
    return {"sqrt": np.sqrt, "exp": np.exp, "log": np.log, "tanh": np.tanh,
            "atan": np.arctan, "abs": np.abs, "pi": np.float64(math.pi), NUMBER: np.float64}


def _ufl_functions() -> dict[str, Any]:
    import ufl

    return {"sqrt": ufl.sqrt, "exp": ufl.exp, "log": ufl.ln, "tanh": ufl.tanh,
            "atan": ufl.atan, "abs": abs, "pi": math.pi, NUMBER: float}


class _Numbers(ast.NodeTransformer):
    """Every constant c (a real number: ``compile_expression`` checked) becomes
    _number(c) (see NUMBER)."""

    def visit_Constant(self, node: ast.Constant) -> ast.AST:
        call = ast.Call(ast.Name(NUMBER, ast.Load()), [ast.Constant(float(node.value))], [])
        return ast.copy_location(call, node)


def compile_expression(source: str, variables: tuple[str, ...]) -> CodeType:
    """Check that ``source`` is an arithmetic expression in the allowed names; compile it."""
    try:
        tree = ast.parse(source, mode="eval")
    except SyntaxError as err:
        raise RheologyError(f"not a valid expression: {source!r} ({err.msg})") from None
    allowed = set(variables) | set(PARAMETER_NAMES) | set(FUNCTION_NAMES)
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id not in allowed:
            raise RheologyError(
                f"unknown name {node.id!r} in {source!r}; allowed: {', '.join(sorted(allowed))}")
        if isinstance(node, (ast.Attribute, ast.Subscript, ast.Lambda, ast.comprehension)):
            raise RheologyError(f"only arithmetic and the listed functions are allowed: {source!r}")
        if isinstance(node, ast.Call) and not (
                isinstance(node.func, ast.Name) and node.func.id in FUNCTION_NAMES):
            raise RheologyError(f"only the listed functions may be called: {source!r}")
        if isinstance(node, ast.Constant) and (isinstance(node.value, bool)
                                               or not isinstance(node.value, (int, float))):
            raise RheologyError(f"only real numbers may appear: {source!r}")
    tree = ast.fix_missing_locations(_Numbers().visit(tree))
    return compile(tree, "<rheology>", "eval")


@dataclass(frozen=True)
class Rheology:
    """F(phi), G(phi) and F^-1(I) with their parameters (dimensionless)."""

    mu_s: float
    mu_2: float
    I0: float
    phi_max: float
    phi_min: float
    F_source: str = POULIQUEN_F
    G_source: str = POULIQUEN_G
    F_inverse_source: str | None = POULIQUEN_F_INVERSE
    _code: dict[str, CodeType] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        code = {"F": compile_expression(self.F_source, ("phi", "phit")),
                "G": compile_expression(self.G_source, ("phi", "phit"))}
        if self.F_inverse_source is not None:
            code["F_inverse"] = compile_expression(self.F_inverse_source, ("I",))
        object.__setattr__(self, "_code", code)

    @property
    def parameters(self) -> dict[str, float]:
        return {name: getattr(self, name) for name in PARAMETER_NAMES}

    def _evaluate(self, which: str, variables: dict[str, Any], backend: str,
                  constants: dict[str, Any] | None) -> Any:
        if which not in self._code:
            raise RheologyError(f"no {which} expression given")
        values = dict(self.parameters if constants is None else constants)
        numpy = backend == "numpy"
        if numpy:
            values = {k: np.float64(v) for k, v in values.items()}
        namespace = _numpy_functions() if numpy else _ufl_functions()
        namespace.update(values)
        with np.errstate(all="ignore"):     # numpy: inf/NaN results are the caller's to check
            if "phi" in variables:
                variables = {**variables, "phit": (values["phi_max"] - variables["phi"])
                             / (values["phi_max"] - values["phi_min"])}
            namespace.update(variables)
            return eval(self._code[which], {"__builtins__": {}}, namespace)  # noqa: S307

    def F(self, phi: Any, backend: str = "numpy", constants: dict[str, Any] | None = None) -> Any:
        """Inertial number as a function of phi (EoS, F = h^-1/2)."""
        return self._evaluate("F", {"phi": phi}, backend, constants)

    def G(self, phi: Any, backend: str = "numpy", constants: dict[str, Any] | None = None) -> Any:
        """Friction coefficient eta |gamma_dot| / p as a function of phi (eq. eta2)."""
        return self._evaluate("G", {"phi": phi}, backend, constants)

    def F_inverse(self, inertial_number: Any, backend: str = "numpy",
                  constants: dict[str, Any] | None = None) -> Any:
        """Solid fraction at inertial number I: phi = F^-1(I)."""
        return self._evaluate("F_inverse", {"I": inertial_number}, backend, constants)

    @property
    def G_jammed(self) -> float:
        """G at phi_max: the yield friction coefficient (mu_s for Pouliquen)."""
        with np.errstate(divide="ignore"):      # I0/phit at phit = 0 in the paper's form
            return float(self.G(np.float64(self.phi_max)))

    def G_inverse(self, g: np.ndarray | float, tol: float = 1e-15) -> np.ndarray:
        """Solid fraction where G(phi) = g, for G_jammed <= g (numpy, by bisection).

        G decreases with phi on (0, phi_max]; below the yield value G_jammed the
        material is jammed and phi = phi_max. Raises if g is out of G's range.
        """
        g = np.atleast_1d(np.asarray(g, dtype=float))
        lo = np.full_like(g, 1e-12)          # loosest state considered
        hi = np.full_like(g, self.phi_max)
        if np.any(self.G(lo) < g):
            raise RheologyError(f"G(phi) = {g.max():.6g} has no solution with phi > 0")
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            above = self.G(mid) >= g
            lo = np.where(above, mid, lo)
            hi = np.where(above, hi, mid)
            if np.max(hi - lo) < tol:
                break
        return np.where(g <= self.G_jammed, self.phi_max, 0.5 * (lo + hi))

    def check(self, samples: int = 201) -> list[str]:
        """Physical sanity of the functions on (0, phi_max]; returns the problems found,
        each "<F | G | F_inverse>: <what is wrong>"."""
        problems: list[str] = []
        phi = np.linspace(self.phi_max, 1e-3 * self.phi_max, samples)
        with np.errstate(all="ignore"):
            F, G = self.F(phi), self.G(phi)
        F, G = np.broadcast_to(F, phi.shape), np.broadcast_to(G, phi.shape)
        for name, values in (("F", F), ("G", G)):
            if not np.all(np.isfinite(values)):
                problems.append(f"{name}: not finite on 0 < phi <= phi_max")
        if problems:
            return problems
        if abs(F[0]) > 1e-12:
            problems.append(f"F: must be 0 at phi_max (jammed), got {F[0]:.3g}")
        if np.any(np.diff(F) <= 0):
            problems.append("F: must increase as phi decreases below phi_max")
        if np.any(np.diff(G) < 0):
            problems.append("G: must not decrease as phi decreases below phi_max")
        if self.F_inverse_source is not None:
            with np.errstate(all="ignore"):
                back = self.F_inverse(F)
            if not np.allclose(back, phi, rtol=1e-8, atol=1e-10):
                problems.append("F_inverse: F_inverse(F(phi)) != phi, not the inverse of F")
        return problems


def pouliquen(mu_s: float, mu_2: float, I0: float, phi_max: float, phi_min: float) -> Rheology:
    """The paper's preset, eq. (hyps): mu(I) rheology with linear phi(I) dilatancy."""
    return Rheology(mu_s=mu_s, mu_2=mu_2, I0=I0, phi_max=phi_max, phi_min=phi_min)
