"""Finite-element fields out of a solve: interpolation, point sampling (MPI), VTK output."""

from __future__ import annotations

import solver.environment  # noqa: F401  (MPI before dolfinx)

from pathlib import Path

import basix.ufl
import dolfinx.mesh
import numpy as np
import ufl
from dolfinx import fem, geometry, io
from mpi4py import MPI


def interpolate(expression: ufl.core.expr.Expr, space: fem.FunctionSpace,
                name: str) -> fem.Function:
    """A named Function holding a UFL expression interpolated at the space's nodes."""
    function = fem.Function(space, name=name)
    function.interpolate(fem.Expression(expression, space.element.interpolation_points))
    function.x.scatter_forward()
    return function


def output_spaces(mesh, degree: int) -> tuple[fem.FunctionSpace, fem.FunctionSpace]:
    """Scalar and vector Lagrange spaces of one degree: VTKFile writes one element per file."""
    cell = mesh.basix_cell()
    scalar = fem.functionspace(mesh, basix.ufl.element("Lagrange", cell, degree))
    vector = fem.functionspace(mesh, basix.ufl.element("Lagrange", cell, degree,
                                                       shape=(mesh.geometry.dim,)))
    return scalar, vector


def write_vtk(path: Path, functions: list[fem.Function]) -> None:
    """solution.pvd (+ .vtu/.pvtu pieces): every field as a named point array."""
    mesh = functions[0].function_space.mesh
    with io.VTKFile(mesh.comm, str(path), "w") as vtk:
        vtk.write_function(functions, 0.0)


def _containing_cell(mesh: dolfinx.mesh.Mesh, cells: np.ndarray, point: np.ndarray) -> int:
    """The cell of ``cells`` (those the point collides with, within dolfinx's tolerance)
    nearest to ``point``: a point on a boundary facet also collides with the cells that
    only touch it at a vertex within the tolerance, and evaluating there extrapolates a
    steep field (the pressure beside a free outlet's p = 0) past its own cell."""
    if len(cells) == 1:
        return int(cells[0])
    distances = geometry.squared_distance(mesh, mesh.topology.dim, cells,
                                          np.tile(point, (len(cells), 1)))
    return int(cells[np.argmin(distances)])


def sample(functions: list[fem.Function], points: np.ndarray, comm: MPI.Comm) -> list[np.ndarray]:
    """Values of each function at 2D points, gathered on every rank (NaN outside the mesh).

    Each point is evaluated by the lowest rank that owns a cell containing it, in the cell
    nearest to it (``_containing_cell``).
    """
    mesh = functions[0].function_space.mesh
    xyz = np.zeros((len(points), 3))
    xyz[:, :2] = points
    tree = geometry.bb_tree(mesh, mesh.topology.dim)
    candidates = geometry.compute_collisions_points(tree, xyz)
    colliding = geometry.compute_colliding_cells(mesh, candidates, xyz)
    local = [i for i in range(len(points)) if len(colliding.links(i)) > 0]
    cells = np.array([_containing_cell(mesh, colliding.links(i), xyz[i]) for i in local],
                     dtype=np.int32)
    found = np.full(len(points), comm.size, dtype=np.int32)
    found[local] = comm.rank
    owner = np.empty_like(found)
    comm.Allreduce(found, owner, op=MPI.MIN)
    results = []
    for function in functions:
        size = function.function_space.value_size if function.ufl_shape else 1
        values = np.zeros((len(points), size))
        if local:
            values[local] = function.eval(xyz[local], cells).reshape(len(local), size)
        mine = (owner == comm.rank)[:, None]
        total = np.empty_like(values)
        comm.Allreduce(np.where(mine, values, 0.0), total, op=MPI.SUM)
        total[owner == comm.size] = np.nan
        results.append(total if function.ufl_shape else total[:, 0])
    return results
