"""gmsh on rank 0 only, and the hand-over of a gmsh model to dolfinx on all ranks."""

from __future__ import annotations

import signal
import threading
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import dolfinx.io.gmsh
import gmsh
import numpy as np
from mpi4py import MPI

from .domain import DomainMesh

# Options every granflow gmsh session sets (and restores afterwards if the caller
# had gmsh initialized already).
MESH_OPTIONS: dict[str, float] = {
    "General.Terminal": 0,
    "Mesh.MeshSizeExtendFromBoundary": 0,
    "Mesh.MeshSizeFromPoints": 0,
    "Mesh.MeshSizeFromCurvature": 0,
    "Mesh.Algorithm": 6,  # Frontal-Delaunay
    "Mesh.ElementOrder": 1,
    "Mesh.RecombineAll": 0,
    "Mesh.SaveAll": 0,
    "Mesh.MshFileVersion": 4.1,
}


@contextmanager
def gmsh_model(name: str = "granflow") -> Iterator[None]:
    """A fresh current gmsh model with granflow's options; leaves gmsh as found.

    If gmsh was not initialized it is initialized (without config files, without
    touching SIGINT, and keeping Python's SIGTERM handler) and finalized on exit.
    Otherwise the caller's current model and the options in ``MESH_OPTIONS`` are restored.
    """
    was_initialized = gmsh.isInitialized()
    if not was_initialized:
        _initialize()
        saved, previous = {}, None
    else:
        saved = {k: gmsh.option.getNumber(k) for k in MESH_OPTIONS}
        previous = gmsh.model.getCurrent()
    try:
        for key, value in MESH_OPTIONS.items():
            gmsh.option.setNumber(key, value)
        gmsh.model.add(f"{name}-{uuid.uuid4().hex[:8]}")
        try:
            yield
        finally:
            gmsh.model.remove()
    finally:
        if was_initialized:
            for key, value in saved.items():
                gmsh.option.setNumber(key, value)
            if previous is not None:
                gmsh.model.setCurrent(previous)
        else:
            gmsh.finalize()


def _initialize() -> None:
    """gmsh.initialize, keeping Python's SIGTERM handler: gmsh resets SIGTERM to its
    default action, which would kill a run instead of letting it end cleanly
    (``solver.faults``)."""
    handler = signal.getsignal(signal.SIGTERM)
    gmsh.initialize(readConfigFiles=False, interruptible=False)
    if handler is not None and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, handler)


def build_on_root(
    comm: MPI.Comm,
    build: Callable[[], dict[str, int]],
    msh_path: str | Path | None = None,
) -> DomainMesh:
    """Run ``build`` on rank 0 inside :func:`gmsh_model`, then distribute the mesh.

    ``build`` creates and meshes the current gmsh model (physical groups included)
    and returns the boundary name -> facet tag map. An exception in ``build`` is
    raised on every rank (ValueError/OSError keep their type, anything else becomes
    RuntimeError), so no rank waits forever. If ``msh_path`` is given, rank 0 writes
    the meshed model there.
    """
    if comm.rank != 0:
        error, boundaries = comm.bcast(None, root=0)
        if error is not None:
            kind, message = error
            raise kind(f"{message} (raised on rank 0)")
        return _domain(dolfinx.io.gmsh.model_to_mesh(None, comm, 0, gdim=2,
                                                       partitioner=_PARTITIONER), boundaries)

    with gmsh_model():
        try:
            boundaries = build()
            if msh_path is not None:
                Path(msh_path).parent.mkdir(parents=True, exist_ok=True)
                gmsh.write(str(msh_path))
        except Exception as exc:
            keep = isinstance(exc, (ValueError, OSError))
            kind = type(exc) if keep else RuntimeError
            comm.bcast(((kind, str(exc) if keep else f"gmsh: {exc}"), None), root=0)
            if keep:
                raise
            raise RuntimeError(f"gmsh: {exc}") from exc
        comm.bcast((None, boundaries), root=0)
        data = dolfinx.io.gmsh.model_to_mesh(gmsh.model, comm, 0, gdim=2,
                                              partitioner=_PARTITIONER)
    return _domain(data, boundaries)


# Ghost the cells across shared facets: interior-facet (dS) integrals need them in parallel.
_PARTITIONER = dolfinx.mesh.create_cell_partitioner(dolfinx.mesh.GhostMode.shared_facet, 2)


def _domain(data: dolfinx.io.gmsh.MeshData, boundaries: dict[str, int]) -> DomainMesh:
    tags = data.facet_tags
    if tags is None:  # no tagged facet at all (model_to_mesh returns None then)
        empty = np.empty(0, dtype=np.int32)
        tags = dolfinx.mesh.meshtags(data.mesh, data.mesh.topology.dim - 1, empty, empty)
    return DomainMesh(data.mesh, tags, boundaries)
