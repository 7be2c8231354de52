"""One Newton solve of a GranularForms by PETSc SNES: options, convergence test, clean-up.

``SnesProblem`` owns the dolfinx NonlinearProblem of a ``GranularForms`` under a unique
PETSc options prefix (removed again by ``close()``): SNES newtonls with a line search,
LU by MUMPS or, with ``linear_solver = "iterative"``, FGMRES with a Schur-complement
fieldsplit built from ``GranularForms.preconditioner`` (docs/iterative-solver.md). The
convergence test is ours (``NewtonOptions``), in the dimensionless norms of the forms.
"""

from __future__ import annotations

import solver.environment  # noqa: F401  (MPI before dolfinx)

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cffi
import dolfinx.fem.petsc
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from solver.case import InvalidInput
from solver.forms import GranularForms

if TYPE_CHECKING:
    from solver.case import SolverOptions

STAGNATED = -100      # granflow's own reason (NewtonOptions.stagnation_window)
SNES_REASONS = {
    2: "converged: residual below atol", 3: "converged: residual below rtol",
    4: "converged: scaled Newton update negligible (step tolerance or round-off floor)",
    5: "converged: iteration count",
    -1: "diverged: function domain", -2: "diverged: too many function evaluations",
    -3: "diverged: linear solve failed", -4: "diverged: residual is NaN or Inf",
    -5: "diverged: maximum iterations", -6: "diverged: line search failed",
    -7: "diverged: inner solve", -8: "diverged: local minimum",
    -9: "diverged: residual grew (dtol)",
    -10: "diverged: Jacobian domain", -11: "diverged: trust region delta",
    STAGNATED: "diverged: stagnating (residual fell less than 2x over the last "
               "solver.newton.stagnation_window iterations; 0 turns this test off)",
}

_prefix_counter = itertools.count()

DIRECT_OPTIONS: dict[str, object] = {"ksp_type": "preonly", "pc_type": "lu",
                                     "pc_factor_mat_solver_type": "mumps"}
# Krylov recipe for large problems (docs/iterative-solver.md): FGMRES on the whole Jacobian,
# preconditioned by the full Schur factorisation of [[A_uu, A_up], [A_pu, A_pp]] with the
# split "u" (velocity) | "p" (pressure and, on fully developed chutes, the end-stress
# multiplier). The blocks are the Jacobian's (diag/off_diag_use_amat); the inner solves are
# built from the preconditioning matrix ``GranularForms.preconditioner``: A_uu with the
# secant wall friction by one algebraic-multigrid cycle (Richardson/SOR smoothing, rigid-body
# near null space), the Schur complement by its 11 block ("a11"), A_pp plus the
# 1/(2 eta)-weighted pressure mass matrix, factorised (it has a ninth of the dofs).
ITERATIVE_OPTIONS: dict[str, object] = {
    "ksp_type": "fgmres", "ksp_rtol": 1e-8, "ksp_atol": 1e-14, "ksp_max_it": 400,
    "ksp_gmres_restart": 200,
    "pc_type": "fieldsplit", "pc_fieldsplit_type": "schur",
    "pc_fieldsplit_schur_fact_type": "full", "pc_fieldsplit_schur_precondition": "a11",
    "pc_fieldsplit_diag_use_amat": True, "pc_fieldsplit_off_diag_use_amat": True,
    "fieldsplit_u_ksp_type": "preonly", "fieldsplit_u_pc_type": "gamg",
    "fieldsplit_u_pc_gamg_threshold": 0.02, "fieldsplit_u_mg_levels_ksp_type": "richardson",
    "fieldsplit_u_mg_levels_pc_type": "sor",
    "fieldsplit_p_ksp_type": "preonly", "fieldsplit_p_pc_type": "lu",
    "fieldsplit_p_pc_factor_mat_solver_type": "mumps",
}


@dataclass(frozen=True, slots=True)
class NewtonOptions:
    """One Newton solve: SNES newtonls + line search, KSP preonly + LU (MUMPS); the keys
    and defaults are the case schema's ``solver.newton`` (``from_solver``).

    ``kernel_compile_flags`` (``solver.kernel_compile_flags``) compile the residual and
    Jacobian kernels of the problem.

    Convergence: the dimensionless residual below atol or below rtol times the first one;
    or, once the residual is below step_test_residual, a Newton update that changes no
    unknown by more than step_tolerance times its scale (sqrt(g d) for u, rho_p g d for p
    and lambda; intermediate_step_tolerance on continuation stages before the last), or
    by less than floor_tolerance when the residual no longer drops by 5x per iteration.
    Divergence: max_iterations, or (stagnation_window > 0) from iteration
    2 stagnation_window on, a residual above step_test_residual that fell by less than 2x
    over the last stagnation_window iterations: such a solve started outside Newton's
    basin, and the continuation's shorter step costs less than the rest of max_iterations
    (docs/decisions/newton-stagnation.md).
    The update tests are needed because at small eps the residual stalls at a round-off
    floor that grows like 1/eps (the plug viscosity ~ p mu_s / eps multiplies round-off in
    D(u)) while Newton converges quadratically down to it; after an update below
    step_tolerance the iterate is exact to O(step^2). step_test_residual keeps a damped
    step far from the solution from passing the update tests, and the line search refuses
    steps below min_lambda times the Newton step (docs/decisions/newton-convergence-test.md).
    """

    line_search: str
    max_iterations: int
    atol: float
    rtol: float
    step_tolerance: float
    intermediate_step_tolerance: float
    floor_tolerance: float
    step_test_residual: float
    min_lambda: float
    stagnation_window: int
    mumps_workspace_percent: int
    linear_solver: str
    kernel_compile_flags: tuple[str, ...]
    extra_options: dict[str, object] = field(default_factory=dict)

    @classmethod
    def from_solver(cls, s: SolverOptions) -> NewtonOptions:
        n = s.newton
        return cls(line_search=n.linesearch, max_iterations=n.max_iterations, atol=n.atol,
                   rtol=n.rtol, step_tolerance=n.step_tolerance,
                   intermediate_step_tolerance=n.intermediate_step_tolerance,
                   floor_tolerance=n.floor_tolerance, step_test_residual=n.step_test_residual,
                   min_lambda=n.min_lambda, stagnation_window=n.stagnation_window,
                   mumps_workspace_percent=n.mumps_workspace_percent,
                   linear_solver=s.linear_solver,
                   kernel_compile_flags=tuple(s.kernel_compile_flags),
                   extra_options=dict(s.petsc_options))

    def petsc_options(self) -> dict[str, object]:
        linear = ITERATIVE_OPTIONS if self.linear_solver == "iterative" else DIRECT_OPTIONS
        return {"snes_type": "newtonls", "snes_linesearch_type": self.line_search,
                "snes_linesearch_minlambda": self.min_lambda,
                "snes_max_it": self.max_iterations, "snes_atol": self.atol,
                "snes_rtol": self.rtol, **linear,
                "mat_mumps_icntl_14": self.mumps_workspace_percent,
                **self.extra_options}


def stagnating(norms: list[float], window: int, far: float) -> bool:
    """The residual norms of a Newton solve so far (first to last) show a solve far from
    its basin: after 2 ``window`` iterations (the first ``window`` are Newton's damped
    start, which may crawl and still converge), the last is above ``far`` and fell by less
    than 2x over the last ``window`` iterations (window 0: never). See NewtonOptions."""
    return (window > 0 and len(norms) > 2 * window and norms[-1] > far
            and norms[-1] > 0.5 * norms[-1 - window])


@dataclass(slots=True)
class IterationEvent:
    """One Newton iterate, as reported to the progress callback."""

    stage: int
    eps_hat: float
    eps_u_hat: float
    iteration: int
    residual_norm: float


@dataclass(slots=True)
class StageRecord:
    """One Newton solve at a fixed regularisation (failed attempts are kept too)."""

    stage: int
    eps_hat: float
    eps_u_hat: float
    converged: bool
    reason: int
    iterations: int
    residual_norm: float
    load: float | None = None   # position t in [0, 1] of the load path (None: eps walk)
    linear_iterations: list[int] = field(default_factory=list)   # KSP iterations per step

    @property
    def reason_text(self) -> str:
        return SNES_REASONS.get(self.reason, f"SNES reason {self.reason}")


def _check_compile_flags(mesh: dolfinx.mesh.Mesh, jit_options: dict[str, list[str]]) -> None:
    """Compile a one-term form with ``jit_options`` (cached after the first run): flags the
    C compiler refuses are the case's error (InvalidInput), found before the problem's
    forms are compiled."""
    one = dolfinx.fem.Constant(mesh, 1.0) * ufl.dx(domain=mesh)
    try:
        dolfinx.fem.form(one, jit_options=jit_options)
    except (cffi.VerificationError, RuntimeError):          # RuntimeError: on 2+ ranks
        flags = jit_options["cffi_extra_compile_args"]
        raise InvalidInput("solver.kernel_compile_flags",
                           f"the C compiler fails with {flags} (its message is above)") from None


class SnesProblem:
    """The NonlinearProblem of ``forms`` with granflow's options and convergence test."""

    def __init__(self, forms: GranularForms, newton: NewtonOptions) -> None:
        self.forms, self.newton = forms, newton
        self.prefix = f"granflow_{next(_prefix_counter)}_"
        iterative = newton.linear_solver == "iterative"
        jit_options = {"cffi_extra_compile_args": list(newton.kernel_compile_flags)}
        _check_compile_flags(forms.mesh, jit_options)
        try:
            self.problem = dolfinx.fem.petsc.NonlinearProblem(
                forms.residual, forms.unknowns, bcs=forms.bcs, kind="mpi", J=forms.jacobian,
                P=forms.preconditioner if iterative else None,
                petsc_options_prefix=self.prefix, petsc_options=newton.petsc_options(),
                jit_options=jit_options)
        except PETSc.Error as error:
            if not newton.extra_options:        # granflow's own options: a bug
                raise
            lines = [line.removeprefix("[0] ").strip() for line in str(error).splitlines()]
            raise InvalidInput("solver.petsc_options", f"PETSc refuses these options: "
                               f"{lines[-1]} ({lines[0]})") from None
        self._near_null: list[PETSc.Vec] = []
        if newton.petsc_options().get("pc_type") == "fieldsplit":
            self._split_fields()
        self.jacobian_assemblies = 0
        self._linear_iterations: list[int] = []
        self._wrap_jacobian()
        self._weights = self._unknown_weights()
        self._work = self._weights.duplicate()
        self._norms: list[float] = []      # this solve's residual norms, first to last
        self.stagnated = False
        self.final = True                 # strict (final) or intermediate step tolerance
        self.deadline, self.timed_out = math.inf, False
        self.max_iterations = newton.max_iterations
        self.on_iteration: Callable[[IterationEvent], None] | None = None
        self._stage = 0
        self.snes.setConvergenceTest(self._converged)
        self.snes.setMonitor(self._monitor)
        self.dual_initialized = False
        if forms.dual is not None:
            self.snes.setUpdate(self._update_dual)

    @property
    def snes(self) -> PETSc.SNES:
        return self.problem.solver

    def _wrap_jacobian(self) -> None:
        """Count Jacobian assemblies (= LU factorisations with ksp preonly + lu)."""
        J, P, (assemble, args, kargs) = self.snes.getJacobian()
        self._jacobian = (assemble, J, P, args, kargs)

        def counted(snes_, x, J_, P_, *a, **k):
            self.jacobian_assemblies += 1
            if self.forms.dual is not None:
                dolfinx.fem.petsc.assign(x, self.forms.unknowns)
                self.forms.dual.freeze()
            return assemble(snes_, x, J_, P_, *a, **k)
        self.snes.setJacobian(counted, J, P, args=args, kargs=kargs)

    def _split_fields(self) -> None:
        """Name the fields of the monolithic ("mpi") Jacobian for PCFIELDSPLIT: "u" the
        velocity dofs, "p" the rest (pressure, multiplier). Each rank owns a contiguous
        range [u, p, lambda] of the vector (dolfinx block layout). The velocity field
        carries the rigid-body modes as its near null space (for GAMG). dolfinx removes the
        options it was given once the SNES has read them; the fieldsplit sub-solvers read
        theirs later, at their set-up, so they are put back under this prefix (``close()``
        removes them)."""
        x = self.problem.x
        start = x.getOwnershipRange()[0]
        offsets = x.getAttr("_blocks")[0]
        u_is = PETSc.IS().createStride(offsets[1] - offsets[0], start + offsets[0], 1,
                                       comm=x.comm)
        p_is = PETSc.IS().createStride(offsets[-1] - offsets[1], start + offsets[1], 1,
                                       comm=x.comm)
        self._near_null = self._rigid_body_modes(u_is.getLocalSize(), u_is.getSize())
        u_is.compose("nearnullspace", PETSc.NullSpace().create(vectors=self._near_null,
                                                               comm=x.comm))
        options = PETSc.Options()
        for key, value in self.newton.petsc_options().items():
            options[f"{self.prefix}{key}"] = value
        self.snes.getKSP().getPC().setFieldSplitIS(("u", u_is), ("p", p_is))
        self.snes.setFromOptions()

    def _rigid_body_modes(self, local: int, size: int) -> list[PETSc.Vec]:
        """Orthonormal translations and rotation of the velocity's owned dofs (x, y
        interleaved, as in the "u" split)."""
        V = self.forms.velocity.function_space
        xy = V.tabulate_dof_coordinates()[:V.dofmap.index_map.size_local, :2]
        modes = [np.column_stack([np.ones(len(xy)), np.zeros(len(xy))]),
                 np.column_stack([np.zeros(len(xy)), np.ones(len(xy))]),
                 np.column_stack([-xy[:, 1], xy[:, 0]])]
        vectors = []
        for mode in modes:
            vec = PETSc.Vec().createMPI((local, size), comm=V.mesh.comm)
            vec.setArray(mode.ravel())
            for other in vectors:
                vec.axpy(-vec.dot(other), other)
            vec.normalize()
            vectors.append(vec)
        return vectors

    def _unknown_weights(self) -> PETSc.Vec:
        """1/scale of each unknown, laid out like the SNES solution vector."""
        weights = []
        for f, scale in zip(self.forms.unknowns, self.forms.unknown_scales(), strict=True):
            w = dolfinx.fem.Function(f.function_space)
            w.x.array[:] = 1.0 / scale
            weights.append(w)
        vec = self.problem.x.duplicate()
        dolfinx.fem.petsc.assign(weights, vec)
        return vec

    def _converged(self, snes: PETSc.SNES, iteration: int, norms: tuple[float, float, float]
                   ) -> int:
        """Residual tests, then the scaled update test (see NewtonOptions)."""
        reason = PETSc.SNES.ConvergedReason
        residual_norm, options = norms[2], self.newton
        if not math.isfinite(residual_norm):
            return reason.DIVERGED_FUNCTION_NANORINF
        if time.perf_counter() > self.deadline:
            self.timed_out = True
            return reason.DIVERGED_MAX_IT
        if iteration == 0:
            self._norms, self.stagnated = [residual_norm], False
            return reason.CONVERGED_FNORM_ABS if residual_norm <= options.atol \
                else reason.ITERATING
        self._norms.append(residual_norm)
        if residual_norm <= options.atol:
            return reason.CONVERGED_FNORM_ABS
        if residual_norm <= options.rtol * self._norms[0]:
            return reason.CONVERGED_FNORM_RELATIVE
        self._work.pointwiseMult(snes.getSolutionUpdate(), self._weights)
        update = self._work.norm(PETSc.NormType.NORM_INFINITY)
        stalled = residual_norm > 0.2 * self._norms[-2]    # far from quadratic decrease
        tolerance = options.step_tolerance if self.final else options.intermediate_step_tolerance
        if residual_norm <= options.step_test_residual and (
                update <= tolerance or (stalled and update <= options.floor_tolerance)):
            return reason.CONVERGED_SNORM_RELATIVE
        if iteration >= self.max_iterations:
            return reason.DIVERGED_MAX_IT
        if stagnating(self._norms, self.newton.stagnation_window,
                      self.newton.step_test_residual):
            self.stagnated = True
            return reason.DIVERGED_MAX_IT        # reported as STAGNATED by ``solve``
        return reason.ITERATING

    def _update_dual(self, snes: PETSc.SNES, iteration: int) -> None:
        """The dual stress direction after each Newton step (``solver.dual``)."""
        dolfinx.fem.petsc.assign(snes.getSolution(), self.forms.unknowns)
        if iteration == 0:
            self.forms.dual.start(initialize=not self.dual_initialized)
            self.dual_initialized = True
        else:
            self.forms.dual.after_step()

    def _monitor(self, snes: PETSc.SNES, iteration: int, residual_norm: float) -> None:
        if iteration > 0:
            self._linear_iterations.append(snes.getKSP().getIterationNumber())
        if self.on_iteration is not None:
            eps_hat, eps_u_hat = self.forms.regularization
            self.on_iteration(IterationEvent(self._stage, eps_hat, eps_u_hat, iteration,
                                             float(residual_norm)))

    def solve(self, stage: int = 0) -> StageRecord:
        """One Newton solve at the forms' current regularisation, from the current state."""
        eps_hat, eps_u_hat = self.forms.regularization
        self._stage, self._linear_iterations = stage, []
        self.problem.solve()
        snes = self.snes
        reason = snes.getConvergedReason()
        norm = float(snes.getFunctionNorm())
        if reason == PETSc.SNES.ConvergedReason.CONVERGED_SNORM_RELATIVE and not (
                norm <= self.newton.step_test_residual):
            # newtonls's own step test (snes_stol) fired on a negligible step from a state
            # that does not solve the problem (a singular Jacobian): not a convergence
            reason = PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH
        if self.stagnated and reason == PETSc.SNES.ConvergedReason.DIVERGED_MAX_IT:
            reason = STAGNATED
        return StageRecord(stage, eps_hat, eps_u_hat, reason > 0, reason,
                           snes.getIterationNumber(), norm,
                           linear_iterations=list(self._linear_iterations))

    def time_one_linear_solve(self, repeats: int = 3) -> float:
        """Wall time of one residual + Jacobian assembly + LU factorisation + solve at the
        current state: the unit of ``cost_in_linear_solves`` (the run's cost in it). The
        fastest of ``repeats`` (the slowest rank's time each): one sample on a shared
        machine varied by 2x between runs, the minimum is what the work itself takes."""
        problem, snes = self.problem, self.snes
        x, b, A = problem.x, problem.b, problem.A
        ksp = snes.getKSP()
        update = x.duplicate()
        comm = self.forms.mesh.comm
        times = []
        for _ in range(repeats):
            comm.Barrier()
            start = time.perf_counter()
            snes.computeFunction(x, b)
            snes.computeJacobian(x, A, problem.P_mat or A)
            ksp.setOperators(A, problem.P_mat or A)
            ksp.setUp()
            ksp.solve(b, update)
            times.append(comm.allreduce(time.perf_counter() - start, op=MPI.MAX))
        update.destroy()
        return min(times)

    def work(self) -> tuple[int, int]:
        """(linear iterations, residual evaluations) of the last solve."""
        return self.snes.getLinearSolveIterations(), self.snes.getFunctionEvaluations()

    def close(self) -> None:
        """Destroy the PETSc objects and remove any option left under this prefix."""
        options = PETSc.Options()
        for key in list(options.getAll()):
            if key.startswith(self.prefix):
                options.delValue(key)
        assemble, J, P, args, kargs = self._jacobian   # drop the callbacks that hold self
        self.snes.setJacobian(assemble, J, P, args=args, kargs=kargs)
        self.snes.setConvergenceTest("default")
        self.snes.cancelMonitor()
        if self.forms.dual is not None:
            self.snes.setUpdate(None)
        for vec in (self._weights, self._work, *self._near_null):
            vec.destroy()
        del self.problem, self._jacobian

    def __enter__(self) -> SnesProblem:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
