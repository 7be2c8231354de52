"""Straight-sided gmsh geometry made of copies of polygons, meshed as exact copies.

A domain is described by a few root polygons (counter-clockwise vertex lists) and,
for each, the affine maps (identity first) that place its copies: a mirror in x = 0
for a full domain built from its right half, translations in y for a chute made of
identical tiles. Shared vertices and edges are merged, and gmsh periodicity
constraints make the mesh of every copy the exact image of the root's mesh, so a full
domain's mesh is mirror-symmetric and a tiled chute's mesh is invariant under the
tile translation.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gmsh
import numpy as np

Affine = np.ndarray  # 3x3 homogeneous 2D map


def identity() -> Affine:
    return np.eye(3)


def mirror_x() -> Affine:
    """Reflection in the line x = 0."""
    return np.diag([-1.0, 1.0, 1.0])


def shift_y(dy: float) -> Affine:
    m = np.eye(3)
    m[1, 2] = dy
    return m


def _gmsh_affine(m: Affine) -> list[float]:
    """3x3 homogeneous 2D map -> gmsh's row-major 4x4 list."""
    a = np.eye(4)
    a[:2, :2] = m[:2, :2]
    a[:2, 3] = m[:2, 2]
    return [float(v) for v in a.ravel()]


class PolygonModel:
    """Plane surfaces in the current gmsh model (``gmsh.model.geo`` kernel)."""

    def __init__(self, length_scale: float):
        self.tol = 1e-9 * length_scale
        self._xy = np.empty((0, 2))
        self._point_tags: list[int] = []
        self._lines: dict[tuple[int, int], int] = {}  # (start, end) point tags -> line
        self.line_points: dict[int, tuple[int, int]] = {}
        self._line_faces: dict[int, int] = {}  # line -> number of adjacent surfaces
        self._parent: dict[int, tuple[int, Affine]] = {}  # line = A(parent)
        self.surfaces: list[int] = []
        self._surface_master: dict[int, tuple[int, Affine]] = {}
        self._synced = False

    # -- construction -------------------------------------------------------------
    def point(self, x: float, y: float) -> int:
        """Tag of the point at (x, y), created if absent."""
        if len(self._xy):
            d = np.abs(self._xy - (x, y)).max(axis=1)
            i = int(np.argmin(d))
            if d[i] <= self.tol:
                return self._point_tags[i]
        tag = gmsh.model.geo.addPoint(x, y, 0.0)
        self._xy = np.vstack([self._xy, (x, y)])
        self._point_tags.append(tag)
        return tag

    def xy(self, point: int) -> np.ndarray:
        return self._xy[self._point_tags.index(point)]

    def _line(self, p: int, q: int) -> int:
        """Signed tag of the line p -> q, created if absent."""
        if (p, q) in self._lines:
            return self._lines[(p, q)]
        if (q, p) in self._lines:
            return -self._lines[(q, p)]
        tag = gmsh.model.geo.addLine(p, q)
        self._lines[(p, q)] = tag
        self.line_points[tag] = (p, q)
        self._line_faces[tag] = 0
        return tag

    def _find(self, line: int) -> tuple[int, Affine]:
        """(root, A) with line = A(root) as point sets."""
        a = identity()
        while line in self._parent:
            line, step = self._parent[line]
            a = a @ step
        return line, a

    def _unite(self, a: int, b: int, m: Affine) -> None:
        """Record a = m(b)."""
        ra, ma = self._find(a)
        rb, mb = self._find(b)
        if ra != rb:
            self._parent[ra] = (rb, np.linalg.inv(ma) @ m @ mb)

    def add_polygon(self, vertices: Sequence[tuple[float, float]],
                    maps: Sequence[Affine]) -> list[int]:
        """Add a counter-clockwise polygon and its images under ``maps`` (identity first).

        Returns the surface tags, one per map.
        """
        if not np.allclose(maps[0], identity()):
            raise ValueError("the first map of a polygon must be the identity")
        root_lines: list[int] = []
        root_surface = 0
        tags = []
        for k, m in enumerate(maps):
            xy = [m[:2, :2] @ v + m[:2, 2] for v in np.asarray(vertices, dtype=float)]
            pts = [self.point(float(x), float(y)) for x, y in xy]
            n = len(pts)
            lines = [self._line(pts[i], pts[(i + 1) % n]) for i in range(n)]
            loop = lines if np.linalg.det(m[:2, :2]) > 0 else [-t for t in reversed(lines)]
            surface = gmsh.model.geo.addPlaneSurface([gmsh.model.geo.addCurveLoop(loop)])
            for t in lines:
                self._line_faces[abs(t)] += 1
            if k == 0:
                root_lines, root_surface = [abs(t) for t in lines], surface
            else:
                for t, r in zip(lines, root_lines, strict=True):
                    self._unite(abs(t), r, m)
                self._surface_master[surface] = (root_surface, m)
            self.surfaces.append(surface)
            tags.append(surface)
        return tags

    def synchronize(self) -> None:
        """Synchronize the geo kernel and declare the periodic (copied) meshes."""
        gmsh.model.geo.synchronize()
        for line in self.line_points:
            root, a = self._find(line)
            if root != line:
                gmsh.model.mesh.setPeriodic(1, [line], [root], _gmsh_affine(a))
        for surface, (master, m) in self._surface_master.items():
            gmsh.model.mesh.setPeriodic(2, [surface], [master], _gmsh_affine(m))
        self._synced = True

    def orient_cells(self) -> None:
        """After meshing: make every triangle counter-clockwise (mirror copies are not)."""
        for surface, (_, m) in self._surface_master.items():
            if np.linalg.det(m[:2, :2]) < 0:
                gmsh.model.mesh.reverse([(2, surface)])

    # -- queries --------------------------------------------------------------------
    def boundary_lines(self) -> list[int]:
        """Lines bounding exactly one surface."""
        return [t for t, n in self._line_faces.items() if n == 1]

    def line_length(self, line: int) -> float:
        p, q = self.line_points[line]
        return float(np.linalg.norm(self.xy(p) - self.xy(q)))

    def classify(self, name_of: Callable[[np.ndarray, np.ndarray], str]) -> dict[str, list[int]]:
        """Group boundary lines by ``name_of(start_xy, end_xy)``."""
        groups: dict[str, list[int]] = {}
        for t in self.boundary_lines():
            p, q = self.line_points[t]
            groups.setdefault(name_of(self.xy(p), self.xy(q)), []).append(t)
        return groups
