"""A user's gmsh ``.msh`` file as a :class:`DomainMesh`."""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import gmsh
import numpy as np
from mpi4py import MPI

from .domain import BOUNDARY_IDS, DOMAIN_ID, DomainMesh
from .session import build_on_root, gmsh_model


class MshFileError(ValueError):
    """A .msh file that gmsh cannot read or that holds no usable 2D mesh."""

    case_key = "geometry.file"


class MshBoundaryError(ValueError):
    """Boundary names that do not match the physical groups of a .msh file."""

    case_key = "geometry.boundaries"


def _normalize(boundaries: Mapping[str, Sequence[str | int] | str | int]
               ) -> dict[str, list[str | int]]:
    if not isinstance(boundaries, Mapping) or not boundaries:
        raise ValueError("from_msh: boundaries must map granflow boundary names to lists of "
                         "physical-group names")
    out: dict[str, list[str | int]] = {}
    for name, groups in boundaries.items():
        if name not in BOUNDARY_IDS:
            raise ValueError(f"from_msh: unknown granflow boundary name {name!r}; "
                             f"use one of {list(BOUNDARY_IDS)}")
        groups = [groups] if isinstance(groups, (str, int)) else list(groups)
        named = all(isinstance(g, (str, int)) and not isinstance(g, bool) for g in groups)
        if not groups or not named:
            raise ValueError(
                f"from_msh: boundary {name!r} needs a non-empty list of physical-group names, "
                f"got {groups!r}"
            )
        out[name] = groups
    return out


def _describe(groups: list[tuple[int, int, str]]) -> str:
    kinds = {0: "point", 1: "curve", 2: "surface", 3: "volume"}
    return ", ".join(f"{n!r} ({kinds[d]} group {t})" if n else f"{t} (unnamed {kinds[d]} group)"
                     for d, t, n in groups)


def from_msh(
    comm: MPI.Comm,
    path: str | Path,
    boundaries: Mapping[str, Sequence[str | int]],
) -> DomainMesh:
    """Read a 2D gmsh mesh (planar in z) and name its boundaries.

    ``boundaries`` maps granflow names ("wall", "inlet", "outlet", "symmetry",
    "floor", "orifice", "top", "axis") to the curve physical groups of the file to merge
    into each, given by name (or by integer tag for unnamed groups). All surfaces of the
    file form the domain; physical groups not listed are ignored. Raises ValueError
    for an unknown or non-curve group (naming it and listing the file's groups) or a
    curve claimed by two granflow names; warns if some boundary facets stay untagged.
    """
    mapping = _normalize(boundaries)
    path = Path(path)

    def build() -> dict[str, int]:
        _merge(path)
        _check_planar(path)
        found = [(d, t, gmsh.model.getPhysicalName(d, t))
                 for d, t in gmsh.model.getPhysicalGroups()]
        curves = _curves_of(path, mapping, found)
        if not any(len(tags) for tags in gmsh.model.mesh.getElements(2)[1]):
            raise MshFileError(
                f"from_msh: {path} holds no 2D cells; gmsh only writes the elements of physical "
                "groups, so add a physical surface (or set Mesh.SaveAll = 1) before writing it"
            )
        _rename_groups(found, curves)
        return {n: BOUNDARY_IDS[n] for n in sorted(curves, key=BOUNDARY_IDS.__getitem__)}

    domain = build_on_root(comm, build)
    _warn_untagged(domain, path)
    return domain


def _check_planar(path: Path) -> None:
    """MshFileError unless the current model is a 2D mesh in the xy-plane."""
    if gmsh.model.getDimension() != 2:
        raise MshFileError(f"from_msh: {path} holds a {gmsh.model.getDimension()}D mesh; "
                           "granflow needs 2D")
    _, xyz, _ = gmsh.model.mesh.getNodes()
    z = xyz[2::3]
    if len(z) and np.ptp(z) > 1e-12 * max(np.ptp(xyz[0::3]), np.ptp(xyz[1::3]), 1e-300):
        raise MshFileError(f"from_msh: {path} is not a mesh in the xy-plane (z varies)")


def _curves_of(path: Path, mapping: dict[str, list[str | int]],
               found: list[tuple[int, int, str]]) -> dict[str, list[int]]:
    """The curve entities of each granflow boundary; MshBoundaryError for a group the file
    lacks, a group that is not a curve group, or a curve claimed twice."""
    by_key: dict[str | int, tuple[int, int]] = {}
    for d, t, n in found:
        if n:
            by_key.setdefault(n, (d, t))
        if d == 1:
            by_key.setdefault(t, (d, t))
    owner: dict[int, str] = {}
    curves: dict[str, list[int]] = {}
    for name, groups in mapping.items():
        curves[name] = []
        for g in groups:
            if g not in by_key:
                raise MshBoundaryError(
                    f"from_msh: {path} has no physical group {g!r} (asked for boundary {name!r}); "
                    f"its physical groups are: {_describe(found) or 'none'}")
            d, t = by_key[g]
            if d != 1:
                raise MshBoundaryError(
                    f"from_msh: physical group {g!r} of {path} is not a curve group (dimension "
                    f"{d}); boundary {name!r} needs curve groups; the file has: {_describe(found)}")
            for e in (int(e) for e in gmsh.model.getEntitiesForPhysicalGroup(1, t)):
                if owner.setdefault(e, name) != name:
                    raise MshBoundaryError(f"from_msh: curve {e} of {path} (group {g!r}) is "
                                           f"claimed by both {owner[e]!r} and {name!r}")
                if e not in curves[name]:
                    curves[name].append(e)
    return curves


def _rename_groups(found: list[tuple[int, int, str]], curves: dict[str, list[int]]) -> None:
    """Replace the file's physical groups by granflow's boundaries and one domain."""
    surfaces = [t for _, t in gmsh.model.getEntities(2)]
    for _, _, n in found:  # names outlive removePhysicalGroups()
        if n:
            gmsh.model.removePhysicalName(n)
    gmsh.model.removePhysicalGroups()
    for name, lines in curves.items():
        gmsh.model.addPhysicalGroup(1, lines, BOUNDARY_IDS[name], name=name)
    gmsh.model.addPhysicalGroup(2, surfaces, DOMAIN_ID, name="domain")


def _merge(path: Path) -> None:
    """Read ``path`` into the current gmsh model; MshFileError if gmsh cannot."""
    if not path.is_file():
        raise FileNotFoundError(f"from_msh: no such mesh file: {path}")
    try:
        gmsh.merge(str(path))
    except Exception as exc:
        raise MshFileError(f"gmsh cannot read {path}: {exc}") from exc


def count_cells(path: str | Path) -> int:
    """Number of 2D cells in a .msh file, read by gmsh in this process (no MPI); the
    resource guard's count before a run distributes the mesh (``solver.resources``).
    MshFileError if gmsh cannot read it."""
    with gmsh_model():
        _merge(Path(path))
        return sum(len(tags) for tags in gmsh.model.mesh.getElements(2)[1])


def _warn_untagged(domain: DomainMesh, path: Path) -> None:
    fdim = domain.mesh.topology.dim - 1
    f = domain.untagged_boundary_facets()
    f = f[f < domain.mesh.topology.index_map(fdim).size_local]
    n = domain.comm.allreduce(len(f), op=MPI.SUM)
    if n and domain.comm.rank == 0:
        warnings.warn(
            f"from_msh: {n} boundary facets of {path} belong to none of "
            f"{sorted(domain.boundaries)}; "
            "they get no boundary condition",
            stacklevel=3,
        )
