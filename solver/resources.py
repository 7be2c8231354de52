"""Resource guard: the cells, unknowns and memory of a run, estimated before it meshes.

A typo in a mesh size (``mesh.cell_size: 1.0e-7``) asks for ~1e11 cells: gmsh would
run for hours and the LU factors would need petabytes. ``estimate(case)`` predicts the
cell count from the geometry and the size field of the builders in ``meshes/``
(``wall_cell_size`` at the refined curves and points, growing linearly to ``cell_size``)
without meshing, in microseconds: validation rejects a case above ``mesh.max_cells``
(``solver.case.physical_checks``) and every run prints the estimate first
(``check_resources``). A ``.msh`` file's cells are counted instead (on rank 0, by gmsh).

Cells of an unstructured gmsh mesh: ``GMSH_CELLS_PER_AREA`` times the integral of 1/h^2
over the domain, h the target size. The integral is the area over ``cell_size``^2 plus,
for every refined curve, its length times the integral of 1/h^2 - 1/cell_size^2 across
its ramp (and around a refined point, the same in polar coordinates): closed forms, so
the estimate costs the same for 1e3 and 1e11 cells. Where two ramps overlap (corners)
it counts twice; against the exact integral on the committed silo and hopper that
overestimates by 2-8 %. A structured chute is counted column by column like
``meshes.grading`` does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from solver.case import Case

GMSH_CELLS_PER_AREA = 2.4
"""Triangles per h^2 of area in gmsh's Frontal-Delaunay meshes with granflow's size fields
(an equilateral triangle of side h: 4/sqrt(3) = 2.31). Measured: cells over the integral
of 1/h^2 of the committed silo 2.45, hopper 2.30, a finer silo 2.52, a coarser one 2.41,
an unstructured chute 2.42, a uniform one 2.12."""

GRADING = 0.25
"""Slope of gmsh's size ramps (``meshes.sizing.GRADING``)."""

STRUCTURED_MAX_GROWTH = 1.2
"""Largest cell-width ratio of a structured chute (``meshes.grading.MAX_GROWTH``)."""

UNKNOWNS_PER_CELL = {"taylor_hood": 4.7, "p1p1": 1.6}
"""Unknowns per triangle, measured on the four committed cases: P2/P1 4.63-4.76 (4.5 on
large meshes: 2 x P2 nodes + P1 nodes per cell), P1/P1 1.58-1.66."""

BYTES_PER_UNKNOWN = 5.3e3
"""Peak memory per unknown of a MUMPS run, mostly the LU factors (docs/scaling.md: 5.3 kB
at 8.7e5 unknowns; two ranks use 27-30 % more in all)."""

BASE_BYTES = 3.2e8
"""Python, dolfinx and PETSc before any mesh (docs/benchmarks: ~320 MB of a run's RSS)."""


@dataclass(frozen=True)
class Estimate:
    """What a run will need: cells (counted for a .msh file), unknowns, memory [bytes]."""

    cells: float
    unknowns: float
    memory_bytes: float
    counted: bool = False

    def describe(self, max_cells: int) -> str:
        """One line for the start of a run."""
        kind = "counted" if self.counted else "estimated"
        return (f"resources: {self.cells:.3g} cells ({kind}), {self.unknowns:.3g} unknowns, "
                f"{self.memory_bytes / 1e9:.3g} GB of memory; mesh.max_cells = {max_cells}")

    def excess(self, max_cells: int) -> str | None:
        """Why a run is refused (None if ``cells <= max_cells``)."""
        if self.cells <= max_cells:
            return None
        return (f"about {self.cells:.3g} cells, {self.unknowns:.3g} unknowns and "
                f"{self.memory_bytes / 1e9:.3g} GB of memory ({BYTES_PER_UNKNOWN / 1e3:g} kB "
                f"per unknown), above mesh.max_cells = {max_cells}: check the mesh sizes, or "
                "raise mesh.max_cells")


@dataclass(frozen=True)
class Ramp:
    """Target size ``size`` up to distance ``plateau``, then growing with ``slope`` to ``cell``."""

    size: float
    cell: float
    plateau: float
    slope: float

    @property
    def length(self) -> float:
        """Where the size reaches ``cell``."""
        return self.plateau + (self.cell - self.size) / self.slope

    def size_at(self, distance: float) -> float:
        return min(self.cell, self.size + self.slope * max(distance - self.plateau, 0.0))

    def cells_across(self, depth: float) -> float:
        """Integral of 1/h from 0 to ``depth``: cells along a graded line."""
        plateau = min(depth, self.plateau)
        ramp_end = min(depth, self.length)
        total = plateau / self.size
        if ramp_end > self.plateau:
            total += math.log(self.size_at(ramp_end) / self.size) / self.slope
        return total + max(depth - self.length, 0.0) / self.cell

    def excess_across(self, depth: float) -> float:
        """Integral of 1/h^2 - 1/cell^2 from 0 to ``depth`` (per unit length of a curve)."""
        depth = min(depth, self.length)
        plateau = min(depth, self.plateau)
        total = plateau / self.size / self.size
        if depth > self.plateau:
            total += (1 / self.size - 1 / self.size_at(depth)) / self.slope
        return total - depth / self.cell / self.cell

    def excess_around(self, angle: float) -> float:
        """Integral of (1/h^2 - 1/cell^2) over a sector of ``angle`` round a point."""
        w, p, g, end = self.size, self.plateau, self.slope, self.length
        ramp = ((p - w / g) * (1 / w - 1 / self.cell) + math.log(self.cell / w) / g) / g
        return angle * (_half_square(p / w) + ramp - _half_square(end / self.cell))


def _half_square(x: float) -> float:
    """x^2 / 2, inf rather than OverflowError (sizes of 1e-300 m are valid input)."""
    return 0.5 * x * x


def _ceil(x: float) -> float:
    """math.ceil, keeping inf (which math.ceil refuses)."""
    return float(math.ceil(x)) if math.isfinite(x) else x


def _round(x: float) -> float:
    """round, keeping inf."""
    return float(round(x)) if math.isfinite(x) else x


def _bulk_cells(area: float, cell: float, curves: list[tuple[float, float, Ramp]],
                points: list[tuple[float, Ramp]]) -> float:
    """gmsh triangles of a domain: ``curves`` as (length, depth, ramp), ``points`` as
    (interior angle, ramp); see the module docstring."""
    integral = area / cell / cell
    integral += sum(length * ramp.excess_across(depth) for length, depth, ramp in curves)
    integral += sum(ramp.excess_around(angle) for angle, ramp in points)
    return GMSH_CELLS_PER_AREA * integral


def _chute_band(case: Case) -> float:
    """The shear band's width, from the quasistatic 1D solution b (1 - mu_s / tan delta)
    (DESIGN.md §4), standing in for the exact one that sizes a chute's fine zone
    (``solver.scenes.chute_refinement``); a no-slip wall shears across the half width."""
    b, tan_delta = 0.5 * case.geometry.width, case.walls.tan_delta
    if tan_delta is None:
        return b
    return max(0.0, b * (1 - case.material.rheology.coefficient("mu_s") / tan_delta))


def _chute_cells(case: Case) -> float:
    """Cells of a chute's half domain, structured (``meshes.grading``) or not."""
    g, m = case.geometry, case.mesh
    b, w, c = 0.5 * g.width, m.wall_cell_size, m.cell_size
    fine = m.refinement_width or min(b, 1.25 * _chute_band(case) + 4 * w)
    if not m.structured:
        ramp = Ramp(w, c, fine, GRADING)
        return _bulk_cells(b * g.length, c, [(g.length, b, ramp)], [])
    plateau = _ceil(fine / w - 1e-9) * w
    slope = min(math.log(STRUCTURED_MAX_GROWTH), (c - w) / fine) if c > w else 1.0
    columns = _ceil(Ramp(w, c, plateau, slope).cells_across(b) - 1e-9)
    return 2.0 * columns * max(1.0, _round(g.length / c))


def _silo_cells(case: Case) -> float:
    """Cells of a silo's half domain: walls and floor, the orifice (fine within D/2 of
    it) and its edge point (``meshes.silo``)."""
    g, m = case.geometry, case.mesh
    hw, hd, w, c = 0.5 * g.width, 0.5 * g.orifice_width, m.wall_cell_size, m.cell_size
    solid = Ramp(w, c, w, GRADING)
    curves = [(hw - hd, g.height, solid), (g.height, hw, solid),
              (hd, g.height, Ramp(w, c, hd, GRADING))]
    return _bulk_cells(hw * g.height, c, curves, [(math.pi, Ramp(w / 4, c, w / 4, GRADING))])


def _hopper_cells(case: Case) -> float:
    """Cells of a hopper's half domain: inclined and vertical walls, the outlet and its
    edge point (``meshes.hopper``)."""
    g, m = case.geometry, case.mesh
    hw, hd, w, c = 0.5 * g.width, 0.5 * g.outlet_width, m.wall_cell_size, m.cell_size
    rise = (hw - hd) / math.tan(math.radians(g.half_angle_deg))
    solid = Ramp(w, c, w, GRADING)
    curves = [(math.hypot(hw - hd, rise), hw, solid), (g.height - rise, hw, solid),
              (hd, g.height, Ramp(w, c, hd, GRADING))]
    edge = (math.pi / 2 + math.radians(g.half_angle_deg), Ramp(w / 4, c, w / 4, GRADING))
    area = hw * g.height - 0.5 * (hw - hd) * rise
    return _bulk_cells(area, c, curves, [edge])


def estimate_cells(case: Case) -> float:
    """Cells of a chute, silo or hopper mesh, before meshing (the whole domain)."""
    builders = {"chute": _chute_cells, "silo": _silo_cells, "hopper": _hopper_cells}
    half = builders[case.geometry.kind](case)
    return half if case.geometry.symmetry else 2.0 * half


def estimate(case: Case, cells: float | None = None) -> Estimate:
    """Cells (``cells`` if counted), unknowns and memory of ``case``'s run."""
    counted = cells is not None
    cells = estimate_cells(case) if cells is None else float(cells)
    unknowns = UNKNOWNS_PER_CELL[case.solver.element] * cells
    return Estimate(cells, unknowns, BASE_BYTES + BYTES_PER_UNKNOWN * unknowns, counted)


def check_resources(case: Case, comm: Any) -> Estimate:
    """The run's estimate; ``InvalidInput`` (on every rank) above ``mesh.max_cells``, or
    for a .msh file gmsh cannot read. A .msh file's cells are counted on rank 0."""
    from solver.case import InvalidInput

    cells = None
    if case.geometry.kind == "msh":
        cells = _count_msh_cells(case.geometry.file, comm)
    result = estimate(case, cells)
    problem = result.excess(case.mesh.max_cells)
    if problem:
        raise InvalidInput("geometry.file" if result.counted else "mesh", problem)
    return result


def _count_msh_cells(path: Any, comm: Any) -> int:
    """2D cells of a .msh file, read by gmsh on rank 0; InvalidInput (every rank) if
    gmsh cannot read it."""
    from solver.case import InvalidInput

    outcome: tuple[int | None, str | None] = (None, None)
    if comm.rank == 0:
        from meshes.msh import MshFileError, count_cells

        try:
            outcome = (count_cells(path), None)
        except MshFileError as err:
            outcome = (None, str(err))
    cells, error = comm.bcast(outcome, root=0)
    if error is not None:
        raise InvalidInput("geometry.file", error)
    return cells
