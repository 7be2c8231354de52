"""The mesh container handed to the solver: mesh, facet tags and boundary names."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import dolfinx
import numpy as np
import ufl
from mpi4py import MPI

# One fixed facet-tag value per granflow boundary name, used by every builder and by
# from_msh, so a name means the same tag value in every mesh and on every rank.
BOUNDARY_IDS: dict[str, int] = {
    "wall": 1,
    "inlet": 2,
    "outlet": 3,
    "symmetry": 4,
    "floor": 5,
    "orifice": 6,
    "top": 7,
    "axis": 8,
}
DOMAIN_ID = 1  # cell tag value of the (single) domain


@dataclass
class DomainMesh:
    """A 2D mesh with named boundaries.

    ``boundaries`` maps a boundary name to its value in ``facet_tags``; it holds only
    the boundaries this mesh has and is identical on every rank.
    """

    mesh: dolfinx.mesh.Mesh
    facet_tags: dolfinx.mesh.MeshTags
    boundaries: dict[str, int]

    @property
    def comm(self) -> MPI.Comm:
        return self.mesh.comm

    def tag(self, name: str) -> int:
        """Facet tag value of boundary ``name`` (ValueError if the mesh lacks it)."""
        try:
            return self.boundaries[name]
        except KeyError:
            raise ValueError(
                f"mesh has no boundary {name!r}; it has {sorted(self.boundaries)}"
            ) from None

    def ds(
        self, name: str | Iterable[str], metadata: dict | None = None
    ) -> ufl.Measure:
        """``ufl`` exterior-facet measure restricted to one boundary or a union of them."""
        names = [name] if isinstance(name, str) else list(name)
        ids = tuple(self.tag(n) for n in names)
        return ufl.Measure(
            "ds",
            domain=self.mesh,
            subdomain_data=self.facet_tags,
            subdomain_id=ids[0] if len(ids) == 1 else ids,
            metadata=metadata or {},
        )

    def facets(self, name: str) -> np.ndarray:
        """Local indices (owned and ghost) of the facets of boundary ``name``."""
        return self.facet_tags.find(self.tag(name))

    def _owned_segments(self, name: str) -> np.ndarray:
        """End points (n x 2 x 2) of the straight facets of boundary ``name`` this rank owns."""
        fdim = self.mesh.topology.dim - 1
        f = self.facets(name)
        f = f[f < self.mesh.topology.index_map(fdim).size_local]
        nodes = dolfinx.mesh.entities_to_geometry(self.mesh, fdim, f)
        x = self.mesh.geometry.x[:, :2]
        return np.stack([x[nodes[:, 0]], x[nodes[:, 1]]], axis=1).reshape(-1, 2, 2)

    def length(self, name: str) -> float:
        """Length of boundary ``name``, summed over ranks (straight facets; no JIT)."""
        segments = self._owned_segments(name)
        local = float(np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1).sum())
        return self.comm.allreduce(local, op=MPI.SUM)

    def mean_facet_length(self, name: str) -> float:
        """Mean cell size along boundary ``name``: its length over its number of facets."""
        return self.length(name) / self.num_facets(name)

    def distance(self, name: str, points: np.ndarray) -> np.ndarray:
        """Distance from each of ``points`` (n x 2 or n x 3, this rank's) to boundary
        ``name``, the nearest of its straight facets. Every rank gathers all of the
        boundary's facets (a line of the mesh: few next to the points)."""
        segments = np.concatenate(self.comm.allgather(self._owned_segments(name)))
        a, ab = segments[:, 0], segments[:, 1] - segments[:, 0]
        distances = np.empty(len(points))
        for start in range(0, len(points), 4096):      # bounded memory on fine meshes
            q = points[start:start + 4096, None, :2] - a[None]
            s = np.clip(np.sum(q * ab, axis=2) / np.sum(ab * ab, axis=1), 0.0, 1.0)
            distances[start:start + 4096] = np.min(
                np.linalg.norm(q - s[..., None] * ab, axis=2), axis=1)
        return distances

    def corners(self, name: str, others: Iterable[str]) -> np.ndarray:
        """The points (k x 2, on every rank) where boundary ``name`` meets any of
        ``others``: the end points its facets share with theirs."""
        def gathered(n: str) -> np.ndarray:
            return np.concatenate(self.comm.allgather(self._owned_segments(n))).reshape(-1, 2)
        own = np.unique(gathered(name), axis=0)
        theirs = np.concatenate([gathered(n) for n in others] or [np.empty((0, 2))])
        if len(theirs) == 0:
            return np.empty((0, 2))
        tol = 1e-9 * float(np.ptp(own, axis=0).max() or 1.0)
        shared = [np.min(np.linalg.norm(theirs - p, axis=1)) <= tol for p in own]
        return own[np.asarray(shared, dtype=bool)]

    def corner_distance(self, name: str, others: Iterable[str], points: np.ndarray
                        ) -> np.ndarray:
        """Distance from each of ``points`` (n x 2 or n x 3) to the nearest of
        ``corners(name, others)``; inf where there are none."""
        corners = self.corners(name, others)
        if len(corners) == 0:
            return np.full(len(points), np.inf)
        return np.min(np.linalg.norm(points[:, None, :2] - corners[None], axis=2), axis=1)

    def num_facets(self, name: str) -> int:
        """Global number of facets of boundary ``name``."""
        fdim = self.mesh.topology.dim - 1
        f = self.facets(name)
        return self.comm.allreduce(int(np.sum(f < self.mesh.topology.index_map(fdim).size_local)),
                                   op=MPI.SUM)

    def area(self) -> float:
        """Area of the domain, summed over ranks (straight-sided cells; no JIT)."""
        tdim = self.mesh.topology.dim
        n = self.mesh.topology.index_map(tdim).size_local
        x = self.mesh.geometry.x
        dofs = self.mesh.geometry.dofmaps[0][:n]
        if self.mesh.topology.cell_type == dolfinx.mesh.CellType.quadrilateral:
            tris = [dofs[:, [0, 1, 3]], dofs[:, [0, 3, 2]]]  # dolfinx's tensor-product order
        else:
            tris = [dofs[:, :3]]
        total = 0.0
        for c in tris:
            a, b, d = x[c[:, 0]], x[c[:, 1]], x[c[:, 2]]
            cross = ((b[:, 0] - a[:, 0]) * (d[:, 1] - a[:, 1])
                     - (d[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]))
            total += float(0.5 * np.abs(cross).sum())
        return self.comm.allreduce(total, op=MPI.SUM)

    def untagged_boundary_facets(self) -> np.ndarray:
        """Local exterior facets that carry no boundary tag (should be empty)."""
        fdim = self.mesh.topology.dim - 1
        self.mesh.topology.create_connectivity(fdim, fdim + 1)
        exterior = dolfinx.mesh.exterior_facet_indices(self.mesh.topology)
        named = np.isin(self.facet_tags.values, list(self.boundaries.values()))
        tagged = self.facet_tags.indices[named]
        return np.setdiff1d(exterior, tagged)

    def num_cells(self) -> int:
        """Global number of cells."""
        return self.mesh.topology.index_map(self.mesh.topology.dim).size_global


def with_axis(domain: DomainMesh) -> DomainMesh:
    """The same mesh with its symmetry line x = 0 named "axis": the (r, z) half plane of an
    axisymmetric case, x read as r (DESIGN.md §3). The builders' half domains (``symmetry``)
    are exactly that half plane; the axis is a boundary of its own (u_r = 0, no traction
    condition), not a symmetry line. ValueError if the mesh has no symmetry line."""
    symmetry, axis = domain.tag("symmetry"), BOUNDARY_IDS["axis"]
    values = domain.facet_tags.values.copy()
    values[values == symmetry] = axis
    tags = dolfinx.mesh.meshtags(domain.mesh, domain.mesh.topology.dim - 1,
                                 domain.facet_tags.indices, values)
    names = {n: t for n, t in domain.boundaries.items() if n != "symmetry"} | {"axis": axis}
    return DomainMesh(domain.mesh, tags, dict(sorted(names.items(), key=lambda item: item[1])))
