"""Meshes of granflow's built-in geometries: chute, silo and hopper (DESIGN.md §5).

All builders return a :class:`DomainMesh` distributed over ``comm``. A full domain
(``symmetry=False``) is the half domain plus its mirror image, meshed as an exact
mirror copy; ``symmetry=True`` keeps the half ``x >= 0`` with a "symmetry" boundary at
x = 0. Sizes: ``cell_size`` in the bulk, ``wall_cell_size`` at the walls, growing
linearly (slope :data:`sizing.GRADING`) in between. The chute can also be meshed as a
structured (transfinite) triangulation with x-nodes from :mod:`meshes.grading`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import gmsh
import numpy as np
from mpi4py import MPI

from . import grading, sizing
from .domain import BOUNDARY_IDS, DOMAIN_ID, DomainMesh
from .geometry import PolygonModel, mirror_x, shift_y
from .session import build_on_root


# -- argument checks ---------------------------------------------------------------
def _positive(where: str, **values: float) -> None:
    for name, v in values.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ValueError(f"{where}: {name} must be a number, got {v!r}")
        if not math.isfinite(v) or v <= 0:
            raise ValueError(f"{where}: {name} must be a positive finite length in m, got {v!r}")


def _sizes(where: str, cell_size: float, wall_cell_size: float, **extra: float | None) -> None:
    _positive(where, cell_size=cell_size, wall_cell_size=wall_cell_size)
    if wall_cell_size > cell_size:
        raise ValueError(
            f"{where}: wall_cell_size ({wall_cell_size:g} m) must not exceed "
            f"cell_size ({cell_size:g} m)"
        )
    for name, v in extra.items():
        if v is not None:
            _positive(where, **{name: v})
            if v > cell_size:
                raise ValueError(
                    f"{where}: {name} ({v:g} m) must not exceed cell_size ({cell_size:g} m)")


def _flag(where: str, symmetry: bool) -> None:
    if not isinstance(symmetry, (bool, np.bool_)):
        raise ValueError(f"{where}: symmetry must be true or false, got {symmetry!r}")


# -- shared model finishing ----------------------------------------------------------
def _finish(model: PolygonModel, groups: dict[str, list[int]], fields: list[int]) -> dict[str, int]:
    """Physical groups, size field, 2D mesh; returns the boundary map."""
    unknown = set(groups) - set(BOUNDARY_IDS)
    assert not unknown, f"internal error: unnamed boundary kinds {unknown}"
    for name, lines in groups.items():
        gmsh.model.addPhysicalGroup(1, lines, BOUNDARY_IDS[name], name=name)
    gmsh.model.addPhysicalGroup(2, model.surfaces, DOMAIN_ID, name="domain")
    sizing.set_background(fields)
    gmsh.model.mesh.generate(2)
    model.orient_cells()
    return {n: BOUNDARY_IDS[n] for n in sorted(groups, key=BOUNDARY_IDS.__getitem__)}


def _namer(tol: float, bottom: Callable[[float], str], height: float
           ) -> Callable[[np.ndarray, np.ndarray], str]:
    """Boundary name of a straight boundary line from its end points.

    Horizontal lines at y = 0 are named by ``bottom(x_mid)``, at y = height "top";
    vertical lines at x = 0 are "symmetry"; everything else is "wall".
    """

    def name_of(p: np.ndarray, q: np.ndarray) -> str:
        mid = 0.5 * (p + q)
        if abs(p[1] - q[1]) <= tol:
            if abs(mid[1]) <= tol:
                return bottom(float(mid[0]))
            if abs(mid[1] - height) <= tol:
                return "top"
        if abs(p[0]) <= tol and abs(q[0]) <= tol:
            return "symmetry"
        return "wall"

    return name_of


def _maps(symmetry: bool, shifts: list[float] | None = None) -> list[np.ndarray]:
    shifts = shifts or [0.0]
    maps = [shift_y(s) for s in shifts]
    if not symmetry:
        maps += [mirror_x() @ shift_y(s) for s in shifts]
    return maps


def _longest(model: PolygonModel, lines: list[int]) -> float:
    return max(model.line_length(t) for t in lines)


# -- builders ------------------------------------------------------------------------
def chute(comm: MPI.Comm, width: float, length: float, cell_size: float,
          wall_cell_size: float, symmetry: bool, *, tile_height: float | None = None,
          msh_path: str | Path | None = None, structured: bool = False,
          refinement_width: float | None = None, aligned_distances: Sequence[float] = (),
          ) -> DomainMesh:
    """Vertical chute ``|x| <= width/2``, ``0 <= y <= length`` (half: ``0 <= x <= width/2``).

    Boundaries: "wall" (x = ±width/2), "inlet" (y = length), "outlet" (y = 0) and, if
    ``symmetry``, "symmetry" (x = 0). The mesh is exactly invariant under a shift in y
    by ``tile_height`` (adjusted to divide ``length``), the inlet and outlet carry the
    same nodes, the cell sizes depend on the distance from the wall only, and a full
    chute (``symmetry=False``) is meshed mirror-symmetrically about x = 0.

    ``structured=False`` (default): unstructured triangles, a stack of identical tiles of
    height ``tile_height`` (default ``2 * cell_size``); ``wall_cell_size`` within
    ``refinement_width`` (default ``wall_cell_size``) of the walls, growing linearly
    (slope :data:`sizing.GRADING`) to ``cell_size``.
    ``structured=True``: vertical mesh lines at the x positions of
    :func:`grading.wall_graded_nodes` (cells exactly ``wall_cell_size`` wide within
    ``refinement_width`` of the wall, default ``max(4 * wall_cell_size, 0.4 * width/2)``,
    i.e. the widest shear band; then growing by at most :data:`grading.MAX_GROWTH` per
    cell to at most ``cell_size``), horizontal mesh lines every ``tile_height``
    (default ``cell_size``), each rectangle cut by one diagonal, the direction
    alternating from column to column (so no diagonal direction is preferred, and a
    shift by one row maps the mesh onto itself). The triangles are right triangles with
    smallest angle ``atan(min(dx, dy) / max(dx, dy))``: 14 deg at the wall for the
    default rows and ``cell_size = 4 * wall_cell_size``; ``tile_height <= 2.7 *
    wall_cell_size`` keeps every angle above 20 deg.

    ``aligned_distances``: distances from the wall (in ``[0, width/2]``) at which a
    vertical line of mesh edges must lie exactly (e.g. the yield line); structured: the
    nearest x-node is moved there and its neighbours re-spaced (see
    :mod:`meshes.grading`); unstructured: the tiles are split along these lines.
    ``msh_path``: also write the gmsh mesh there (rank 0).
    """
    half_w = 0.5 * width
    aligned = _check_chute("chute", width, length, cell_size, wall_cell_size, symmetry,
                           structured, tile_height, refinement_width, aligned_distances)
    if structured:
        row = cell_size if tile_height is None else tile_height
        n = max(1, round(length / row))
        fine = max(4.0 * wall_cell_size, 0.4 * half_w) if refinement_width is None \
            else refinement_width
        d = grading.wall_graded_nodes(half_w, cell_size, wall_cell_size, fine, aligned)
        xs = grading.full_width_nodes(d, half_w, symmetry)
        return build_on_root(comm, lambda: _structured_chute(xs, length, n, symmetry), msh_path)
    n = max(1, round(length / (2.0 * cell_size if tile_height is None else tile_height)))
    cuts = sorted({half_w - a for a in aligned if 0.0 < a < half_w})
    build = _tiled_chute(width, length, length / n, n, cuts, cell_size, wall_cell_size,
                         symmetry, refinement_width)
    return build_on_root(comm, build, msh_path)


def _check_chute(where: str, width: float, length: float, cell_size: float,
                 wall_cell_size: float, symmetry: bool, structured: bool,
                 tile_height: float | None, refinement_width: float | None,
                 aligned_distances: Sequence[float]) -> list[float]:
    """Validate :func:`chute`'s arguments; the aligned distances, sorted."""
    _positive(where, width=width, length=length)
    _sizes(where, cell_size, wall_cell_size)
    _flag(where, symmetry)
    if not isinstance(structured, (bool, np.bool_)):
        raise ValueError(f"{where}: structured must be true or false, got {structured!r}")
    if tile_height is not None:
        _positive(where, tile_height=tile_height)
    if refinement_width is not None:
        _positive(where, refinement_width=refinement_width)
    return _distances(where, aligned_distances, 0.5 * width)


def _tiled_chute(width: float, length: float, h: float, n: int, cuts: list[float],
                 cell_size: float, wall_cell_size: float, symmetry: bool,
                 refinement_width: float | None) -> Callable[[], dict[str, int]]:
    """The unstructured chute's gmsh model: ``n`` identical tiles of height ``h``, split
    at the x positions ``cuts``."""
    half_w = 0.5 * width

    def build() -> dict[str, int]:
        model = PolygonModel(max(width, length))
        maps = _maps(symmetry, [k * h for k in range(n)])
        xs = [0.0, *cuts, half_w]
        for x0, x1 in zip(xs[:-1], xs[1:]):
            model.add_polygon([(x0, 0.0), (x1, 0.0), (x1, h), (x0, h)], maps)
        model.synchronize()
        groups = model.classify(_namer(model.tol, lambda x: "outlet", length))
        groups["inlet"] = groups.pop("top")
        walls = groups["wall"]
        fields = [sizing.ramp(wall_cell_size, cell_size, curves=walls,
                              longest_curve=_longest(model, walls), plateau=refinement_width)]
        return _finish(model, groups, fields)
    return build


def _distances(where: str, values: Sequence[float], half_w: float) -> list[float]:
    """Validated aligned distances from the wall (0 <= d <= half_w), sorted."""
    if isinstance(values, (str, bytes)) or not isinstance(values, (Sequence, np.ndarray)):
        raise ValueError(
            f"{where}: aligned_distances must be a list of distances in m, got {values!r}")
    out = []
    for v in values:
        number = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
        if not number or not math.isfinite(v):
            raise ValueError(f"{where}: aligned_distances must hold finite numbers, got {v!r}")
        if not 0.0 <= v <= half_w:
            raise ValueError(
                f"{where}: aligned distance {v:g} m lies outside the half width [0, {half_w:g}] m"
            )
        out.append(float(v))
    return sorted(out)


def _structured_chute(xs: np.ndarray, length: float, rows: int, symmetry: bool) -> dict[str, int]:
    """Transfinite chute: one column of ``rows`` rectangles between neighbouring ``xs``,
    each rectangle cut by one diagonal, alternating from column to column and mirrored
    about x = 0."""
    geo = gmsh.model.geo
    bottom = [geo.addPoint(float(x), 0.0, 0.0) for x in xs]
    top = [geo.addPoint(float(x), length, 0.0) for x in xs]
    outlet = [geo.addLine(bottom[i], bottom[i + 1]) for i in range(len(xs) - 1)]
    inlet = [geo.addLine(top[i], top[i + 1]) for i in range(len(xs) - 1)]
    sides = [geo.addLine(bottom[i], top[i]) for i in range(len(xs))]
    surfaces = [
        geo.addPlaneSurface([geo.addCurveLoop([outlet[i], sides[i + 1], -inlet[i], -sides[i]])])
        for i in range(len(xs) - 1)
    ]
    geo.synchronize()
    mesh = gmsh.model.mesh
    for line in outlet + inlet:
        mesh.setTransfiniteCurve(line, 2)
    for line in sides:
        mesh.setTransfiniteCurve(line, rows + 1)
    last = len(xs) - 2
    for i, s in enumerate(surfaces):
        # column index counted from the nearer wall; "Right" = "/" diagonal, "Left" = "\"
        right_half = xs[i] >= 0.0
        from_wall = last - i if right_half else i
        slash = (from_wall % 2 == 0) == right_half
        corners = [bottom[i], bottom[i + 1], top[i + 1], top[i]]
        mesh.setTransfiniteSurface(s, "Right" if slash else "Left", corners)
    walls = [sides[-1]] if symmetry else [sides[0], sides[-1]]
    groups = {"wall": walls, "inlet": inlet, "outlet": outlet}
    if symmetry:
        groups["symmetry"] = [sides[0]]
    for name, lines in groups.items():
        gmsh.model.addPhysicalGroup(1, lines, BOUNDARY_IDS[name], name=name)
    gmsh.model.addPhysicalGroup(2, surfaces, DOMAIN_ID, name="domain")
    mesh.generate(2)
    return {n: BOUNDARY_IDS[n] for n in sorted(groups, key=BOUNDARY_IDS.__getitem__)}


def silo(
    comm: MPI.Comm,
    width: float,
    height: float,
    orifice_width: float,
    cell_size: float,
    wall_cell_size: float,
    symmetry: bool,
    *,
    edge_cell_size: float | None = None,
    msh_path: str | Path | None = None,
) -> DomainMesh:
    """Flat-bottomed silo ``|x| <= width/2``, ``0 <= y <= height`` (half: ``x >= 0``).

    Boundaries: "floor" (y = 0, ``|x| >= orifice_width/2``), "orifice" (y = 0,
    ``|x| <= orifice_width/2``), "wall" (x = ±width/2), "top" (y = height) and, if
    ``symmetry``, "symmetry" (x = 0). Walls and floor get ``wall_cell_size``, and so
    does everything within ``orifice_width/2`` of the orifice; the orifice edges
    (±orifice_width/2, 0) get ``edge_cell_size`` (default ``wall_cell_size / 4``).
    ``msh_path``: also write the gmsh mesh there (rank 0).
    """
    where = "silo"
    _positive(where, width=width, height=height, orifice_width=orifice_width)
    edge = wall_cell_size / 4 if edge_cell_size is None else edge_cell_size
    _sizes(where, cell_size, wall_cell_size, edge_cell_size=edge)
    _flag(where, symmetry)
    if orifice_width >= width:
        raise ValueError(
            f"{where}: orifice_width ({orifice_width:g} m) must be smaller than width ({width:g} m)"
        )
    half_w, half_d = 0.5 * width, 0.5 * orifice_width

    def build() -> dict[str, int]:
        model = PolygonModel(max(width, height))
        outline = [(0.0, 0.0), (half_d, 0.0), (half_w, 0.0), (half_w, height), (0.0, height)]
        model.add_polygon(outline, _maps(symmetry))
        model.synchronize()
        tol = model.tol
        def bottom(x: float) -> str:
            return "orifice" if abs(x) < half_d else "floor"
        groups = model.classify(_namer(tol, bottom, height))
        solid = groups["wall"] + groups["floor"]
        edges = [model.point(half_d, 0.0)] + ([] if symmetry else [model.point(-half_d, 0.0)])
        fields = [
            sizing.ramp(wall_cell_size, cell_size, curves=solid,
                        longest_curve=_longest(model, solid)),
            sizing.ramp(wall_cell_size, cell_size, curves=groups["orifice"], plateau=half_d,
                        longest_curve=_longest(model, groups["orifice"])),
            sizing.ramp(edge, cell_size, points=edges),
        ]
        return _finish(model, groups, fields)

    return build_on_root(comm, build, msh_path)


def hopper_transition_height(width: float, outlet_width: float, half_angle_deg: float) -> float:
    """Height at which a hopper's inclined walls reach the bin width."""
    return 0.5 * (width - outlet_width) / math.tan(math.radians(half_angle_deg))


def hopper(
    comm: MPI.Comm,
    width: float,
    height: float,
    outlet_width: float,
    half_angle_deg: float,
    cell_size: float,
    wall_cell_size: float,
    symmetry: bool,
    *,
    edge_cell_size: float | None = None,
    msh_path: str | Path | None = None,
) -> DomainMesh:
    """Hopper: outlet ``|x| <= outlet_width/2`` at y = 0, walls inclined at
    ``half_angle_deg`` from the vertical up to ``|x| = width/2``, then vertical to
    y = ``height`` (half: ``x >= 0``).

    Boundaries: "outlet", "wall" (inclined and vertical), "top" and, if ``symmetry``,
    "symmetry". Walls get ``wall_cell_size``, and so does everything within
    ``outlet_width/2`` of the outlet; the outlet edges get
    ``edge_cell_size`` (default ``wall_cell_size / 4``). ``msh_path``: also write the
    gmsh mesh there (rank 0).
    """
    edge = wall_cell_size / 4 if edge_cell_size is None else edge_cell_size
    y_t = _check_hopper("hopper", width, height, outlet_width, half_angle_deg, cell_size,
                        wall_cell_size, edge, symmetry)
    half_w, half_d = 0.5 * width, 0.5 * outlet_width

    def build() -> dict[str, int]:
        model = PolygonModel(max(width, height))
        model.add_polygon([(0.0, 0.0), (half_d, 0.0), (half_w, y_t), (half_w, height),
                           (0.0, height)], _maps(symmetry))
        model.synchronize()
        groups = model.classify(_namer(model.tol, lambda x: "outlet", height))
        walls, outlet = groups["wall"], groups["outlet"]
        edges = [model.point(half_d, 0.0)] + ([] if symmetry else [model.point(-half_d, 0.0)])
        fields = [
            sizing.ramp(wall_cell_size, cell_size, curves=walls,
                        longest_curve=_longest(model, walls)),
            sizing.ramp(wall_cell_size, cell_size, curves=outlet, plateau=half_d,
                        longest_curve=_longest(model, outlet)),
            sizing.ramp(edge, cell_size, points=edges),
        ]
        return _finish(model, groups, fields)

    return build_on_root(comm, build, msh_path)


def _check_hopper(where: str, width: float, height: float, outlet_width: float,
                  half_angle_deg: float, cell_size: float, wall_cell_size: float,
                  edge: float, symmetry: bool) -> float:
    """Validate :func:`hopper`'s arguments; the height where the walls reach the bin width."""
    _positive(where, width=width, height=height, outlet_width=outlet_width)
    _sizes(where, cell_size, wall_cell_size, edge_cell_size=edge)
    _flag(where, symmetry)
    if outlet_width >= width:
        raise ValueError(
            f"{where}: outlet_width ({outlet_width:g} m) must be smaller than width ({width:g} m)"
        )
    if (
        isinstance(half_angle_deg, bool)
        or not isinstance(half_angle_deg, (int, float, np.integer, np.floating))
        or not 0.0 < half_angle_deg < 90.0
    ):
        raise ValueError(f"{where}: half_angle_deg must lie strictly between 0 and 90, "
                         f"got {half_angle_deg!r}")
    y_t = hopper_transition_height(width, outlet_width, half_angle_deg)
    if y_t >= height * (1.0 - 1e-9):
        raise ValueError(
            f"{where}: the inclined walls reach the bin width at y = {y_t:.4g} m, not below "
            f"height = {height:g} m; increase height or half_angle_deg, or reduce "
            "width - outlet_width"
        )
    return y_t
