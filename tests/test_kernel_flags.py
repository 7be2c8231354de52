"""The kernels' compile flags (``solver.kernel_compile_flags``) change the residual and the
Jacobian by round-off only: assembled with the schema's default flags and with dolfinx's own
(-O2) at the same, non-trivial state of a planar hopper (Coulomb walls, a free outlet and
top) and of a round silo (the axis, the hoop terms), they agree to 1e-12 of their size."""

from __future__ import annotations

import numpy as np
import pytest
import ufl
from dolfinx import fem
from dolfinx.fem.forms import derivative_block
from dolfinx.fem.petsc import assemble_matrix, assemble_vector
from mpi4py import MPI
from petsc4py import PETSc

from solver.case import Case, SolverOptions, load_case
from solver.progress import Progress
from solver.simulate import _set_up
from studies.kernel_blocks import DOLFINX_FLAGS

from granflow_cli import ROOT


def coarse_case(name: str) -> Case:
    """The case file ``name`` on a mesh twice as coarse."""
    data = load_case(ROOT / "cases" / name).model_dump(mode="json")
    data["mesh"].update(cell_size=2 * data["mesh"]["cell_size"],
                        wall_cell_size=2 * data["mesh"]["wall_cell_size"])
    return Case.model_validate(data)


def perturbed(forms, seed: int = 0) -> None:
    """Each unknown set to its scale times a pseudo-random value in [-1, 1]: shear rates,
    pressures and floors of every size across the mesh."""
    rng = np.random.default_rng(seed)
    for f, scale in zip(forms.unknowns, forms.unknown_scales(), strict=True):
        f.x.array[:] = scale * rng.uniform(-1.0, 1.0, f.x.array.size)
        f.x.scatter_forward()


def assembled(forms, flags: list[str]) -> tuple[PETSc.Vec, PETSc.Mat]:
    options = {"cffi_extra_compile_args": flags}
    trials = [ufl.TrialFunction(f.function_space) for f in forms.unknowns]
    jacobian = derivative_block(forms.residual, forms.unknowns, trials)
    F = assemble_vector(fem.form(forms.residual, jit_options=options), kind="mpi")
    J = assemble_matrix(fem.form(jacobian, jit_options=options), kind="mpi")
    J.assemble()
    return F, J


@pytest.mark.parametrize("name", ["hopper.yaml", "silo_axisymmetric.yaml"])
def test_default_flags_change_only_round_off(name: str):
    default = SolverOptions().kernel_compile_flags
    assert default != DOLFINX_FLAGS
    run = _set_up(coarse_case(name), MPI.COMM_WORLD, Progress(), lambda text: None)
    perturbed(run.forms)
    F_fast, J_fast = assembled(run.forms, default)
    F_ref, J_ref = assembled(run.forms, DOLFINX_FLAGS)
    size_F, size_J = F_ref.norm(PETSc.NormType.NORM_INFINITY), J_ref.norm(PETSc.NormType.FROBENIUS)
    assert size_F > 1.0 and np.isfinite(size_J)
    F_fast.axpy(-1.0, F_ref)
    J_fast.axpy(-1.0, J_ref, PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
    assert F_fast.norm(PETSc.NormType.NORM_INFINITY) <= 1e-12 * size_F
    assert J_fast.norm(PETSc.NormType.FROBENIUS) <= 1e-12 * size_J
    run.solver.close()
