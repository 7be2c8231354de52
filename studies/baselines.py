"""Baseline steady solvers that Newton (``solver.newton``) is measured against.

Both reuse the residual of ``solver.forms`` as it is (the equations are written once)
and run at a fixed regularisation (the final one of the case, or walked to it:
``EpsWalk``) from the forms' current state. Each iteration is one residual assembly, one
Jacobian assembly, one LU factorisation and solve by MUMPS, and the update
x <- x - J~^-1 F(x), where J~ is:

* **Picard** (``picard``): the Jacobian of the residual with the viscosity eta, the solid
  fraction phi (so the density rho_p phi) and the advecting velocity of the inertia
  rho (grad u) u lagged, i.e. evaluated at the previous iterate and not differentiated
  (``picard_jacobian``: ``ufl.replace`` of u, p by lagged Functions inside those three
  coefficients, the derivative, then the lagged Functions replaced back by u, p). The
  remaining nonlinearities (the regularised Coulomb traction and the smooth floor of
  the wall stress, the speed in the pressure stabilisation) are linearised exactly. With
  everything nonlinear lagged, x - J~^-1 F(x) is the solution of the lagged linear
  problem: the classical fixed-point iteration.
* **pseudo-time stepping** (``pseudo_time``): backward Euler in a pseudo time on
  rho_p phi du/dt + (steady residual) = 0, one Newton step per time step (the
  linearised implicit Euler step): (J + M/dt) dx = -F(x), M the mass matrix of
  rho_p phi. The first step is CFL-like, dt_0 = cfl h_min / max|u|; then switched
  evolution relaxation (SER, Mulder & van Leer 1985): dt_{n+1} = dt_n R_n / R_{n+1} with
  R the steady residual norm, the growth per step bounded by ``max_growth`` (1: the
  CFL-like first step is never exceeded). By default the pressure has no pseudo-time
  term: it stays the multiplier of the (nearly incompressible) mass equation, solved
  each step. From a jammed plug that march diverges (NaN within ~15 steps at
  eps_hat = 1e-6, with SER and with fixed steps): the residual grows even as SER cuts dt
  to 1e-16 s, i.e. the undamped pressure (and phi(p), flat near jamming) drives it.
  ``sound_speed`` c adds Chorin's artificial compressibility (p - p_old)/(c^2 dt) q to the
  mass equation, so that small steps damp the pressure too (the term vanishes at steady
  state, as the inertia does). Measured (docs/benchmarks/baselines.csv): with
  c = sqrt(|g| d) the march from the plug no longer ends in NaN but does not converge
  within the cap either (SER holds dt near 1e-5 s on a coarse mesh while the residual
  stays put); from the exact 1D solution and the pipeline's guess it converges as fast as
  without it, but on the coarse chute of tests/test_baselines.py (eps_hat = 1e-3) it
  drifts away from the regularised 1D guess and stalls (dt ~ 5e-5 s after 1500 steps),
  where the plain march converges: it is no cure, and not the default.
  Trials on the coarse mesh with c = 0.1 sqrt(|g| d), with the same term on the
  flow-rate multiplier, and with rejected steps (dt / 10 when the residual grows 3x)
  did not converge from the plug either. Our reading (not proved): the creeping plug of
  the regularised problem sits at I below the Barker-Gray bound (solver.wellposedness),
  where the time-dependent mu(I) equations are ill-posed, so a march in time through
  those states is unstable on the grid scale, while Newton solves the steady problem
  directly.

Either may walk the regularisation inside the iteration (``EpsWalk``, the
"pseudo-time + continuation" used in practice): start at a large eps (the case's
continuation start), lower it by the continuation step each time the steady residual
has dropped 1e3-fold at the current eps, and only stop at the final eps. Measured
(docs/benchmarks/baselines.csv): from the plug this does not make Picard or pseudo time
(with the artificial compressibility) reach Newton's error within the cap either; on a
coarse mesh the pseudo-time march already fails at eps_hat = 1e-2.

``newton`` runs Newton's method (exact Jacobian) through the same loop, so that all
three are timed alike. ``stop()`` decides when an iteration has done its job (the
benchmark: its velocity within a tolerance of Newton's, so that its error against the
exact 1D solution equals Newton's); the time it takes is not counted. A time cap ends
an iteration that does not get there, reported as such.
"""

from __future__ import annotations

import solver.environment  # noqa: F401  (MPI before dolfinx)

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import dolfinx.fem.petsc
import numpy as np
import ufl
from dolfinx import fem
from dolfinx.fem.forms import derivative_block
from mpi4py import MPI
from petsc4py import PETSc

from solver.case import SolverOptions
from solver.forms import GranularForms
from solver.snes import NewtonOptions, _prefix_counter


@dataclass(slots=True)
class BaselineIteration:
    """One iteration: linear solves so far, solve time so far, steady residual norm
    before the step, the stop callback's measure after it, pseudo time step (or NaN)."""

    iteration: int
    time_s: float
    residual_norm: float
    measure: float
    time_step: float = math.nan


@dataclass(slots=True)
class BaselineResult:
    method: str
    reached: bool                 # stop() said done before the caps
    iterations: int               # = linear solves (LU factorisations)
    solve_time_s: float           # assembly + LU + solve, without the stop checks
    message: str
    history: list[BaselineIteration] = field(default_factory=list)

    @property
    def measure(self) -> float:
        return self.history[-1].measure if self.history else math.nan


def picard_jacobian(forms: GranularForms) -> list[list[ufl.Form]]:
    """Block Jacobian of ``forms.residual`` with eta, phi and the advecting velocity lagged."""
    u, p = forms.velocity, forms.pressure
    u_lag, p_lag = fem.Function(u.function_space), fem.Function(p.function_space)
    lag = {u: u_lag, p: p_lag}
    eta, phi = forms.derived["viscosity"], forms.derived["solid_fraction"]
    mapping = {eta: ufl.replace(eta, lag), phi: ufl.replace(phi, lag),
               ufl.dot(ufl.grad(u), u): ufl.dot(ufl.grad(u), u_lag)}
    lagged = [ufl.replace(block, mapping) for block in forms.residual]
    coefficients = set().union(*(block.coefficients() for block in lagged))
    if u_lag not in coefficients or p_lag not in coefficients:
        raise RuntimeError("picard_jacobian: the lagged coefficients are not in the residual")
    back = {u_lag: u, p_lag: p}
    blocks = [[ufl.replace(J, back) for J in row]
              for row in derivative_block(lagged, forms.unknowns)]
    return [[None if J.empty() else J for J in row] for row in blocks]


def pseudo_time_residual(forms: GranularForms, velocity_old: fem.Function,
                         pressure_old: fem.Function, time_step: fem.Constant,
                         sound_speed: fem.Constant) -> list[ufl.Form]:
    """``forms.residual`` plus the pseudo-time terms, each scaled like its equation:
    rho_p phi (u - u_old)/dt . v on the momentum and the artificial compressibility
    (p - p_old)/(c^2 dt) q on the mass equation."""
    momentum, mass = forms.residual[0], forms.residual[1]
    v, q = momentum.arguments()[0], mass.arguments()[0]
    metadata = momentum.integrals()[0].metadata()
    c = forms.constants
    g_abs = ufl.sqrt(ufl.dot(c["gravity"], c["gravity"]))
    d, rho_p = c["grain_diameter"], c["grain_density"]
    rho = forms.derived["density"]
    dx = ufl.Measure("dx", domain=forms.mesh, metadata=metadata)
    inertia = rho * ufl.dot(forms.velocity - velocity_old, v) / (rho_p * g_abs * d ** 2)
    compressibility = (forms.pressure - pressure_old) * q / (rho_p * ufl.sqrt(g_abs * d) * d)
    return [momentum + inertia / time_step * dx,
            mass + compressibility / (sound_speed ** 2 * time_step) * dx, *forms.residual[2:]]


class LinearisedIteration:
    """x <- x - J~(x)^-1 F(x) for a residual F and an approximate Jacobian J~ (LU by MUMPS)."""

    def __init__(self, forms: GranularForms, residual: list[ufl.Form],
                 jacobian: list[list[ufl.Form]] | None, newton: NewtonOptions | None = None
                 ) -> None:
        self.forms = forms
        self.prefix = f"granflow_baseline_{next(_prefix_counter)}_"
        options = (newton or NewtonOptions.from_solver(SolverOptions())).petsc_options()
        self.problem = dolfinx.fem.petsc.NonlinearProblem(
            residual, forms.unknowns, bcs=forms.bcs, J=jacobian, kind="mpi",
            petsc_options_prefix=self.prefix, petsc_options=options)
        self._update = self.problem.x.duplicate()

    def residual_norm(self) -> float:
        """Norm of the residual at the Functions' current state (sets up x from them)."""
        problem = self.problem
        dolfinx.fem.petsc.assign(self.forms.unknowns, problem.x)
        problem.solver.computeFunction(problem.x, problem.b)
        return problem.b.norm()

    def step(self) -> None:
        """One linear solve from the state of the last ``residual_norm`` call."""
        problem, snes = self.problem, self.problem.solver
        A, P = problem.A, problem.P_mat or problem.A
        snes.computeJacobian(problem.x, A, P)
        ksp = snes.getKSP()
        ksp.setOperators(A, P)
        ksp.solve(problem.b, self._update)
        if ksp.getConvergedReason() < 0:
            raise RuntimeError(f"linear solve failed (KSP reason {ksp.getConvergedReason()})")
        problem.x.axpy(-1.0, self._update)
        dolfinx.fem.petsc.assign(problem.x, self.forms.unknowns)
        for f in self.forms.unknowns:
            f.x.scatter_forward()

    def close(self) -> None:
        options = PETSc.Options()
        for key in list(options.getAll()):
            if key.startswith(self.prefix):
                options.delValue(key)
        self._update.destroy()
        del self.problem


@dataclass(slots=True)
class EpsWalk:
    """Continuation in the regularisation inside an iteration: start at ``start`` =
    (eps_hat, eps_u_hat), and each time the steady residual has fallen by ``drop`` since
    the current eps was set, lower eps by ``step_decades`` (log-linearly, both in
    proportion, as ``solver.newton.EpsSchedule`` walks) until ``end``. The iteration
    only counts as done (stop()) at ``end``."""

    start: tuple[float, float]
    end: tuple[float, float]
    step_decades: float = 0.5
    drop: float = 1e-3
    position: float = 0.0
    level_norm: float = math.nan

    @property
    def decades(self) -> float:
        return math.log10(self.start[0] / self.end[0])

    @property
    def final(self) -> bool:
        return self.position >= self.decades

    def point(self) -> tuple[float, float]:
        t = self.position / self.decades if self.decades > 0 else 1.0
        return tuple(a * (b / a) ** t for a, b in zip(self.start, self.end))

    def advance(self, norm: float) -> bool:
        """Record the residual ``norm`` at the current eps; lower eps (True) if it has
        dropped enough."""
        if math.isnan(self.level_norm):
            self.level_norm = norm
        if self.final or norm > self.drop * self.level_norm:
            return False
        self.position = min(self.decades, self.position + self.step_decades)
        self.level_norm = math.nan
        return True


def _iterate(method: str, iteration: LinearisedIteration, stop: Callable[[], tuple[bool, float]],
             max_iterations: int, time_cap_s: float,
             before_residual: Callable[[], None] | None = None,
             time_step: Callable[[int, float], float] | None = None,
             walk: EpsWalk | None = None) -> BaselineResult:
    """Run ``iteration`` until stop() is true (at the final eps of ``walk``, if any), the
    iteration bound or the time cap; ``before_residual()`` and ``time_step(k,
    residual_norm)`` are pseudo time's hooks."""
    forms = iteration.forms
    comm = forms.mesh.comm
    elapsed, history = 0.0, []
    message = f"stopped after {max_iterations} iterations"
    reached = False
    if walk is not None:
        forms.set_regularization(*walk.point())
    for k in range(1, max_iterations + 1):
        comm.Barrier()
        start = time.perf_counter()
        if before_residual is not None:
            before_residual()
        norm = iteration.residual_norm()
        if walk is not None and walk.advance(norm):
            forms.set_regularization(*walk.point())
            norm = iteration.residual_norm()
            walk.advance(norm)
        dt = time_step(k, norm) if time_step is not None else math.nan
        if not math.isfinite(norm):
            message = "the residual is NaN or Inf"
            break
        try:
            iteration.step()
        except RuntimeError as err:          # LU failed (e.g. a NaN in the Jacobian)
            message = str(err)
            break
        elapsed += comm.allreduce(time.perf_counter() - start, op=MPI.MAX)
        done, measure = stop()
        done = done and (walk is None or walk.final)
        history.append(BaselineIteration(k, elapsed, norm, measure, dt))
        if done:
            reached, message = True, "reached the target"
            break
        if not math.isfinite(measure):
            message = "the iterate holds NaN or Inf"
            break
        if elapsed > time_cap_s:
            message = f"time cap of {time_cap_s:.0f} s reached"
            break
    return BaselineResult(method, reached, len(history), elapsed, message, history)


def newton(forms: GranularForms, stop: Callable[[], tuple[bool, float]],
           newton: NewtonOptions | None = None, max_iterations: int = 100,
           time_cap_s: float = 300.0) -> BaselineResult:
    """Newton's method (exact Jacobian, full steps) under the same stop test and timing as
    the baselines: the reference of a comparison at equal error (``solver.newton`` runs
    the production Newton, converged to its own tolerances)."""
    iteration = LinearisedIteration(forms, forms.residual, None, newton)
    try:
        return _iterate("newton", iteration, stop, max_iterations, time_cap_s)
    finally:
        iteration.close()


def picard(forms: GranularForms, stop: Callable[[], tuple[bool, float]],
           newton: NewtonOptions | None = None, max_iterations: int = 100000,
           time_cap_s: float = 300.0, walk: EpsWalk | None = None) -> BaselineResult:
    """Picard iteration (see the module docstring) at the forms' current regularisation,
    or along ``walk``."""
    iteration = LinearisedIteration(forms, forms.residual, picard_jacobian(forms), newton)
    try:
        return _iterate("picard", iteration, stop, max_iterations, time_cap_s, walk=walk)
    finally:
        iteration.close()


def pseudo_time(forms: GranularForms, stop: Callable[[], tuple[bool, float]],
                newton: NewtonOptions | None = None, cfl: float = 1.0, max_growth: float = 2.0,
                sound_speed: float | None = None, max_iterations: int = 100000,
                time_cap_s: float = 300.0, walk: EpsWalk | None = None) -> BaselineResult:
    """Linearised backward-Euler pseudo-time march with SER steps (module docstring), at
    the forms' current regularisation or along ``walk``."""
    velocity_old = fem.Function(forms.velocity.function_space)
    pressure_old = fem.Function(forms.pressure.function_space)
    time_step = fem.Constant(forms.mesh, PETSc.ScalarType(1.0))
    mesh, comm = forms.mesh, forms.mesh.comm
    scale = math.sqrt(float(np.linalg.norm(forms.constants["gravity"].value))
                      * float(forms.constants["grain_diameter"].value))
    c = fem.Constant(mesh, PETSc.ScalarType(
        math.inf if sound_speed is None else sound_speed * scale))
    iteration = LinearisedIteration(
        forms, pseudo_time_residual(forms, velocity_old, pressure_old, time_step, c), None,
        newton)
    cells = np.arange(mesh.topology.index_map(mesh.topology.dim).size_local, dtype=np.int32)
    h_min = comm.allreduce(float(np.min(mesh.h(mesh.topology.dim, cells))), op=MPI.MIN)
    speed = comm.allreduce(float(np.max(np.abs(forms.velocity.x.array))), op=MPI.MAX)
    state = {"dt": cfl * h_min / max(speed, scale), "norm": math.nan}

    def start_step() -> None:
        """u_old, p_old <- u, p: the residual at the step's start is then the steady one."""
        velocity_old.x.array[:] = forms.velocity.x.array
        pressure_old.x.array[:] = forms.pressure.x.array

    def ser(k: int, norm: float) -> float:
        if k > 1 and norm > 0:
            state["dt"] *= min(max_growth, state["norm"] / norm)
        state["norm"] = norm
        time_step.value = state["dt"]
        return state["dt"]

    try:
        return _iterate("pseudo_time", iteration, stop, max_iterations, time_cap_s,
                        start_step, ser, walk)
    finally:
        iteration.close()
