"""Tests of meshes/: exact boundary lengths and areas, tagging, refinement, from_msh.

Every test also runs under ``mpirun -n 2`` (quantities are summed over ranks);
those marked ``mpi`` are the ones worth running in parallel:
``mpirun -n 2 python -m pytest -m mpi tests/test_meshes.py``.
"""

import dolfinx_solver  # noqa: F401  (loads MPI before dolfinx)

import math
import warnings

import dolfinx
import dolfinx.fem
import gmsh
import numpy as np
import pytest
import ufl
from mpi4py import MPI
from scipy.spatial import cKDTree

import meshes
from meshes.grading import ALIGN_WINDOW, MAX_GROWTH, wall_graded_nodes
from meshes.sizing import GRADING

COMM = MPI.COMM_WORLD

# Small versions of the typical cases (a few thousand cells at most).
CHUTE = dict(width=0.05, length=0.012, cell_size=2e-3, wall_cell_size=5e-4)
SILO = dict(width=0.1, height=0.1, orifice_width=0.02, cell_size=5e-3, wall_cell_size=1.5e-3)
HOPPER = dict(
    width=0.1,
    height=0.12,
    outlet_width=0.02,
    half_angle_deg=30.0,
    cell_size=5e-3,
    wall_cell_size=1.5e-3,
)
# The structured chute of the solver verification, shortened (W = 0.05, cell 1e-3, wall 2.5e-4).
STRUCTURED = dict(
    width=0.05,
    length=0.004,
    cell_size=1e-3,
    wall_cell_size=2.5e-4,
    structured=True,
    refinement_width=0.008,
    aligned_distances=[0.00456],
)


def build(kind: str, symmetry: bool, **kw) -> meshes.DomainMesh:
    args = {"chute": CHUTE, "structured": STRUCTURED, "silo": SILO, "hopper": HOPPER}[kind]
    return getattr(meshes, "chute" if kind == "structured" else kind)(
        COMM, symmetry=symmetry, **(args | kw)
    )


def exact(kind: str, symmetry: bool) -> tuple[dict[str, float], float]:
    """Exact boundary lengths and area."""
    f = 0.5 if symmetry else 1.0
    if kind in ("chute", "structured"):
        p = CHUTE if kind == "chute" else STRUCTURED
        w, l = p["width"], p["length"]
        lengths = {"wall": l * (1 if symmetry else 2), "inlet": f * w, "outlet": f * w}
        area, height = f * w * l, l
    elif kind == "silo":
        w, h, d = SILO["width"], SILO["height"], SILO["orifice_width"]
        lengths = {
            "wall": h * (1 if symmetry else 2),
            "floor": f * (w - d),
            "orifice": f * d,
            "top": f * w,
        }
        area, height = f * w * h, h
    else:
        w, h, d, a = (HOPPER[k] for k in ("width", "height", "outlet_width", "half_angle_deg"))
        yt = 0.5 * (w - d) / math.tan(math.radians(a))
        side = 0.5 * (w - d) / math.sin(math.radians(a)) + (h - yt)
        lengths = {"wall": side * (1 if symmetry else 2), "outlet": f * d, "top": f * w}
        area, height = f * (0.5 * (w + d) * yt + w * (h - yt)), h
    if symmetry:
        lengths["symmetry"] = height
    return lengths, area


def integrate(dm: meshes.DomainMesh, measure) -> float:
    one = dolfinx.fem.Constant(dm.mesh, 1.0)
    return COMM.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(one * measure)), op=MPI.SUM)


def gather(a: np.ndarray) -> np.ndarray:
    parts = COMM.allgather(np.asarray(a))
    return np.concatenate(parts) if parts else a


def cell_data(dm: meshes.DomainMesh) -> tuple[np.ndarray, np.ndarray]:
    """Diameters and midpoints of all owned cells, gathered on every rank."""
    n = dm.mesh.topology.index_map(2).size_local
    cells = np.arange(n, dtype=np.int32)
    return gather(dm.mesh.h(2, cells)), gather(
        dolfinx.mesh.compute_midpoints(dm.mesh, 2, cells)[:, :2]
    )


CASES = [(k, s) for k in ("chute", "structured", "silo", "hopper") for s in (True, False)]


@pytest.mark.mpi
@pytest.mark.parametrize("kind,symmetry", CASES)
def test_lengths_area_and_tags(kind, symmetry):
    dm = build(kind, symmetry)
    lengths, area = exact(kind, symmetry)
    assert set(dm.boundaries) == set(lengths)
    assert dm.boundaries == {n: meshes.BOUNDARY_IDS[n] for n in dm.boundaries}
    assert COMM.allgather(dm.boundaries) == [dm.boundaries] * COMM.size
    for name, length in lengths.items():
        assert integrate(dm, dm.ds(name)) == pytest.approx(length, rel=1e-12), name
        assert dm.length(name) == pytest.approx(length, rel=1e-12), name
    assert integrate(dm, ufl.dx(domain=dm.mesh)) == pytest.approx(area, rel=1e-12)
    assert dm.area() == pytest.approx(area, rel=1e-12)
    # every boundary facet tagged: tagged length == perimeter, nothing left over
    perimeter = integrate(dm, ufl.ds(domain=dm.mesh))
    assert integrate(dm, dm.ds(list(dm.boundaries))) == pytest.approx(perimeter, rel=1e-12)
    assert sum(lengths.values()) == pytest.approx(perimeter, rel=1e-12)
    assert COMM.allreduce(len(dm.untagged_boundary_facets())) == 0
    # all cells counter-clockwise (mirror copies were reversed)
    x = dm.mesh.geometry.x
    c = dm.mesh.geometry.dofmaps[0]
    a, b, d = x[c[:, 0]], x[c[:, 1]], x[c[:, 2]]
    cross = (b[:, 0] - a[:, 0]) * (d[:, 1] - a[:, 1]) - (d[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    assert np.all(cross > 0)


@pytest.mark.mpi
@pytest.mark.parametrize("symmetry", [True, False])
def test_distance_to_a_boundary(symmetry):
    """DomainMesh.distance against the silo's exact distances, at every vertex of every
    rank: to the top y = H, H - y; to the orifice |y| = 0, |x| <= D/2, the distance to
    that segment (the facets are gathered from all ranks, so 2 ranks agree with 1)."""
    dm = build("silo", symmetry)
    x = dm.mesh.geometry.x
    assert np.allclose(dm.distance("top", x), SILO["height"] - x[:, 1], rtol=0, atol=1e-12)
    beyond_edge = np.maximum(np.abs(x[:, 0]) - 0.5 * SILO["orifice_width"], 0.0)
    assert np.allclose(dm.distance("orifice", x), np.hypot(beyond_edge, x[:, 1]),
                       rtol=0, atol=1e-12)


@pytest.mark.mpi
@pytest.mark.parametrize("symmetry", [True, False])
def test_corners_of_the_orifice(symmetry):
    """DomainMesh.corners: the orifice meets the floor at its edges (+-D/2, 0) (only
    +D/2 on the half domain, whose orifice ends on the symmetry line), and
    corner_distance is the distance to the nearer edge, on every rank; a boundary that
    touches none of the others has no corners (distance inf)."""
    dm = build("silo", symmetry)
    half_d = 0.5 * SILO["orifice_width"]
    edges = [[half_d, 0.0]] if symmetry else [[-half_d, 0.0], [half_d, 0.0]]
    corners = dm.corners("orifice", ["floor", "wall"])
    assert np.allclose(corners[np.argsort(corners[:, 0])], edges, rtol=0, atol=1e-12)
    x = dm.mesh.geometry.x
    nearest = np.hypot(np.abs(x[:, 0]) - half_d, x[:, 1]) if not symmetry \
        else np.hypot(x[:, 0] - half_d, x[:, 1])
    assert np.allclose(dm.corner_distance("orifice", ["floor"], x), nearest, rtol=0, atol=1e-12)
    assert len(dm.corners("orifice", ["top"])) == 0
    assert np.all(np.isinf(dm.corner_distance("orifice", ["top"], x)))


@pytest.mark.parametrize("kind", ["chute", "structured", "silo", "hopper"])
def test_full_domain_is_mirror_symmetric(kind):
    full, half = build(kind, False), build(kind, True)
    assert full.num_cells() == 2 * half.num_cells()
    _, mid = cell_data(full)
    d, _ = cKDTree(mid).query(mid * [-1.0, 1.0])
    assert d.max() < 1e-12


def test_chute_is_invariant_along_y():
    dm = build("chute", True)
    x = dm.mesh.geometry.x
    xin = np.sort(
        gather(
            x[np.unique(dolfinx.mesh.entities_to_geometry(dm.mesh, 1, dm.facets("inlet")))][:, 0]
        )
    )
    xout = np.sort(
        gather(
            x[np.unique(dolfinx.mesh.entities_to_geometry(dm.mesh, 1, dm.facets("outlet")))][:, 0]
        )
    )
    assert np.allclose(np.unique(xin), np.unique(xout), rtol=0, atol=1e-12 * CHUTE["width"])
    # the cells, shifted by one tile, land on cells
    h, mid = cell_data(dm)
    tile = CHUTE["length"] / round(CHUTE["length"] / (2 * CHUTE["cell_size"]))  # default tile
    lower = mid[mid[:, 1] < CHUTE["length"] - tile]
    d, _ = cKDTree(mid).query(lower + [0.0, tile])
    assert d.max() < 1e-12


def test_chute_wall_refinement():
    w, cell = 2.5e-4, 1e-3
    dm = meshes.chute(COMM, 0.05, 0.004, cell, w, True)
    h, mid = cell_data(dm)
    dist = 0.025 - mid[:, 0]
    near = h[dist < w]
    far = h[dist > w + (cell - w) / GRADING + cell]
    assert w / 1.5 < near.min() and np.median(near) < 1.5 * w
    assert cell / 1.5 < np.median(far) < 1.5 * cell and far.max() < 1.5 * cell
    # the size depends on the distance from the wall only
    assert np.ptp(mid[:, 1]) > 0.003


def test_chute_refinement_width_and_aligned_lines_unstructured():
    w, cell, fine, a, length = 2.5e-4, 1e-3, 3e-3, 0.0071, 0.004
    dm = meshes.chute(
        COMM, 0.05, length, cell, w, True, refinement_width=fine, aligned_distances=[a]
    )
    h, mid = cell_data(dm)
    dist = 0.025 - mid[:, 0]
    near = h[dist < fine]
    assert w / 1.5 < near.min() and np.median(near) < 1.5 * w and near.max() < 2.0 * w
    # the mesh edges on x = 0.025 - a make up a whole vertical line
    owned = np.arange(dm.mesh.topology.index_map(1).size_local, dtype=np.int32)
    edges = dolfinx.mesh.entities_to_geometry(dm.mesh, 1, owned)
    x = dm.mesh.geometry.x
    on = np.all(np.abs(x[edges, 0] - (0.025 - a)) < 1e-12 * 0.025, axis=1)
    total = COMM.allreduce(float(np.abs(x[edges[on, 1], 1] - x[edges[on, 0], 1]).sum()))
    assert total == pytest.approx(length, rel=1e-12)


def structured_columns(dm: meshes.DomainMesh) -> tuple[np.ndarray, np.ndarray]:
    """Distinct vertex x coordinates and y coordinates (gathered)."""
    x = gather(dm.mesh.geometry.x[: dm.mesh.geometry.index_map().size_local])
    return np.unique(x[:, 0]), np.unique(np.round(x[:, 1], 14))


def test_structured_chute_nodes():
    p = STRUCTURED | dict(length=0.002)
    b, w, fine = p["width"] / 2, p["wall_cell_size"], p["refinement_width"]
    aligned = [0.00456, 0.0119, 0.0185, 0.0187]  # fine zone, graded zone, bulk; a close pair
    dm = meshes.chute(COMM, symmetry=True, **(p | dict(aligned_distances=aligned)))
    xs, ys = structured_columns(dm)
    d = b - xs[::-1]  # distances from the wall, increasing
    for a in aligned:
        assert np.abs(d - a).min() <= 1e-12 * a, a
    widths = np.diff(d)
    assert widths.max() <= p["cell_size"] * (1 + 0.5 / ALIGN_WINDOW)  # moved nodes stretch cells
    # wall_cell_size exactly over refinement_width, except ALIGN_WINDOW cells around 0.00456
    k = int(np.argmin(np.abs(d - aligned[0])))
    fine_cells = np.arange(round(fine / w))
    away = np.abs(fine_cells - k) > ALIGN_WINDOW + 1
    assert away.sum() > 20
    assert np.allclose(widths[fine_cells[away]], w, rtol=1e-9, atol=0)
    near = widths[fine_cells[~away]]
    assert np.all(np.abs(near / w - 1) <= 0.5 / ALIGN_WINDOW + 1e-9)
    # without aligned lines: every cell of the refinement band is wall_cell_size wide
    plain = wall_graded_nodes(b, p["cell_size"], w, fine)
    assert np.allclose(np.diff(plain)[: round(fine / w)], w, rtol=1e-9, atol=0)
    assert plain[round(fine / w)] == pytest.approx(fine, rel=1e-12)
    # gradual growth beyond (away from aligned lines)
    assert np.diff(plain).max() <= p["cell_size"] * (1 + 1e-12)
    ratio = np.diff(plain)[1:] / np.diff(plain)[:-1]
    assert ratio.max() <= MAX_GROWTH * (1 + 1e-9) and ratio.min() >= 1 - 1e-9
    # uniform rows of height cell_size (default)
    dy = np.diff(ys)
    assert np.allclose(dy, p["cell_size"], rtol=1e-9)


def test_graded_nodes_edge_cases():
    b, cell, w = 0.025, 1e-3, 2.5e-4
    # aligned distances closer than a cell to the wall, the centre line or each other: a
    # node is inserted, the neighbouring cells keep their widths
    for aligned in (
        [1e-5],
        [b - 1e-5],
        [0.00456, 0.00458],
        [0.012, 0.0121, 0.0122],
        [0.0, b, 0.003],
    ):
        d = wall_graded_nodes(b, cell, w, 0.008, aligned)
        assert d[0] == 0.0 and d[-1] == b and np.all(np.diff(d) > 0)
        for a in aligned:
            assert np.abs(d - a).min() <= 1e-12 * b
    d = wall_graded_nodes(b, cell, w, 0.008, [1e-5])
    assert np.allclose(np.diff(d)[1:5], w, rtol=0.02)
    # refinement band wider than the half width: uniform, at most wall_cell_size
    d = wall_graded_nodes(b, cell, w, 0.03)
    assert np.allclose(np.diff(d), b / 100, rtol=1e-12)
    # wall_cell_size == cell_size: uniform
    d = wall_graded_nodes(b, cell, cell, 0.004)
    assert np.allclose(np.diff(d), cell, rtol=1e-9)


def cell_angles(dm: meshes.DomainMesh) -> tuple[np.ndarray, list[np.ndarray]]:
    """Vertex coordinates (cells x 3 x 2) and the three angles (deg) of the owned cells."""
    x = dm.mesh.geometry.x
    c = dm.mesh.geometry.dofmaps[0][: dm.mesh.topology.index_map(2).size_local]
    p = x[c][:, :, :2]
    angles = []
    for i in range(3):
        e1, e2 = p[:, (i + 1) % 3] - p[:, i], p[:, (i + 2) % 3] - p[:, i]
        cos = (
            np.einsum("ij,ij->i", e1, e2) / np.linalg.norm(e1, axis=1) / np.linalg.norm(e2, axis=1)
        )
        angles.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return p, angles


def test_structured_chute_cells():
    """Minimum angle, alternating diagonals, invariance under a shift by one row."""
    w, cell = STRUCTURED["wall_cell_size"], STRUCTURED["cell_size"]
    # default rows (cell_size): no triangle thinner than its wall-cell rectangle
    _, angles = cell_angles(build("structured", False))
    smallest = math.degrees(math.atan(w / cell))
    assert COMM.allreduce(float(np.min(angles)), op=MPI.MIN) > math.degrees(
        math.atan(0.85 * w / cell)
    )
    assert COMM.allreduce(float(np.min(angles)), op=MPI.MIN) < smallest + 1e-6
    # rows of 2 wall cells: every angle above 20 deg (the aligned line moved no node by much)
    dm = build("structured", False, tile_height=2 * w)
    p, angles = cell_angles(dm)
    assert COMM.allreduce(float(np.min(angles)), op=MPI.MIN) > 20.0
    assert COMM.allreduce(float(np.max(angles)), op=MPI.MAX) == pytest.approx(90.0, abs=1e-6)
    # the hypotenuse of each right triangle: its direction (sign of dx * dy) per column
    hyp = np.argmax(np.stack(angles, axis=1), axis=1)  # vertex at the right angle
    a = p[np.arange(len(p)), (hyp + 1) % 3]
    b = p[np.arange(len(p)), (hyp + 2) % 3]
    slash = gather(np.sign((b[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])))
    left = gather(np.minimum(a[:, 0], b[:, 0]))
    xs = np.unique(left)
    column = np.searchsorted(xs, left)
    per_column = [np.unique(slash[column == j]) for j in range(len(xs))]
    assert all(len(u) == 1 for u in per_column)  # one direction in each column
    directions = np.array([u[0] for u in per_column])
    assert np.all(directions[1:] == -directions[:-1])  # alternating
    # the cells, shifted by one row, land on cells
    _, ys = structured_columns(dm)
    row = ys[1] - ys[0]
    _, mid = cell_data(dm)
    lower = mid[mid[:, 1] < STRUCTURED["length"] - row]
    d, _ = cKDTree(mid).query(lower + [0.0, row])
    assert d.max() < 1e-12


@pytest.mark.parametrize("kind", ["silo", "hopper"])
def test_wall_and_edge_refinement(kind):
    p = SILO if kind == "silo" else HOPPER
    w, cell = p["wall_cell_size"], p["cell_size"]
    dm = build(kind, True)
    h, mid = cell_data(dm)
    half_d = 0.5 * (p["orifice_width"] if kind == "silo" else p["outlet_width"])
    height = p["height"]
    # vertical side wall, away from the bottom and the top
    side = (
        (p["width"] / 2 - mid[:, 0] < w) & (mid[:, 1] > 0.3 * height) & (mid[:, 1] < 0.7 * height)
    )
    assert side.sum() > 10
    assert w / 1.5 < h[side].min() and np.median(h[side]) < 1.5 * w
    # bulk, far from everything
    far = (
        (mid[:, 0] > w + (cell - w) / GRADING + cell)
        & (p["width"] / 2 - mid[:, 0] > w + (cell - w) / GRADING + cell)
        & (mid[:, 1] > 0.6 * height)
        & (height - mid[:, 1] > cell)
    )
    assert far.sum() > 10
    assert cell / 1.5 < np.median(h[far]) < 1.5 * cell and h[far].max() < 1.5 * cell
    # orifice / outlet edge: strongly refined
    edge = np.hypot(mid[:, 0] - half_d, mid[:, 1]) < w / 4
    assert edge.sum() > 0 and h[edge].max() < 1.5 * w / 4
    # above the orifice / outlet: wall_cell_size within half its width
    above = (mid[:, 0] < 0.5 * half_d) & (mid[:, 1] < 0.5 * half_d)
    assert h[above].max() < 1.5 * w


@pytest.mark.mpi
def test_from_msh_round_trip(tmp_path):
    path = COMM.bcast(str(tmp_path / "silo.msh"), root=0)
    built = build("silo", True, msh_path=path)
    names = {n: [n] for n in built.boundaries}
    read = meshes.from_msh(COMM, path, names)
    assert read.boundaries == built.boundaries
    assert read.num_cells() == built.num_cells()
    for name in built.boundaries:
        assert integrate(read, read.ds(name)) == pytest.approx(built.length(name), rel=1e-12)
    assert read.area() == pytest.approx(built.area(), rel=1e-12)
    # merging groups into one granflow name, and a group given by its tag
    merged = meshes.from_msh(
        COMM,
        path,
        {
            "wall": ["wall", "floor"],
            "outlet": "orifice",
            "top": [meshes.BOUNDARY_IDS["top"]],
            "symmetry": ["symmetry"],
        },
    )
    assert set(merged.boundaries) == {"wall", "outlet", "top", "symmetry"}
    assert integrate(merged, merged.ds("wall")) == pytest.approx(
        built.length("wall") + built.length("floor"), rel=1e-12
    )
    assert merged.length("outlet") == pytest.approx(built.length("orifice"), rel=1e-12)


@pytest.mark.mpi
def test_from_msh_errors(tmp_path):
    path = COMM.bcast(str(tmp_path / "chute.msh"), root=0)
    build("chute", True, msh_path=path)
    with pytest.raises(
        ValueError, match=r"no physical group 'walls'.*'wall' \(curve group 1\).*'inlet'"
    ):
        meshes.from_msh(COMM, path, {"wall": ["walls"]})
    with pytest.raises(ValueError, match="not a curve group"):
        meshes.from_msh(COMM, path, {"wall": ["domain"]})
    with pytest.raises(ValueError, match="unknown granflow boundary name 'side'"):
        meshes.from_msh(COMM, path, {"side": ["wall"]})
    with pytest.raises(ValueError, match="claimed by both"):
        meshes.from_msh(COMM, path, {"wall": ["wall"], "inlet": ["wall"]})
    with pytest.raises(FileNotFoundError):
        meshes.from_msh(COMM, path + ".missing", {"wall": ["wall"]})


def test_from_msh_warns_on_untagged_facets(tmp_path):
    path = COMM.bcast(str(tmp_path / "chute.msh"), root=0)
    build("chute", True, msh_path=path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        dm = meshes.from_msh(COMM, path, {"wall": ["wall"]})
    assert dm.boundaries == {"wall": 1}
    if COMM.rank == 0:
        assert any("belong to none of ['wall']" in str(w.message) for w in caught)


def test_bad_arguments():
    with pytest.raises(ValueError, match="orifice_width .* must be smaller than width"):
        meshes.silo(COMM, 0.1, 0.2, 0.1, 5e-3, 1e-3, True)
    with pytest.raises(ValueError, match="inclined walls reach the bin width at y = 0.1559"):
        meshes.hopper(COMM, 0.2, 0.15, 0.02, 30.0, 5e-3, 1e-3, True)
    with pytest.raises(ValueError, match="outlet_width .* must be smaller than width"):
        meshes.hopper(COMM, 0.2, 0.4, 0.3, 30.0, 5e-3, 1e-3, True)
    for angle in (0.0, 90.0, -10.0):
        with pytest.raises(ValueError, match="half_angle_deg must lie strictly between 0 and 90"):
            meshes.hopper(COMM, 0.2, 0.4, 0.02, angle, 5e-3, 1e-3, True)
    with pytest.raises(ValueError, match="wall_cell_size .* must not exceed cell_size"):
        meshes.chute(COMM, 0.05, 0.02, 1e-3, 2e-3, True)
    with pytest.raises(ValueError, match="width must be a positive"):
        meshes.chute(COMM, -0.05, 0.02, 1e-3, 2.5e-4, True)
    with pytest.raises(ValueError, match="cell_size must be a number"):
        meshes.chute(COMM, 0.05, 0.02, "1e-3", 2.5e-4, True)
    with pytest.raises(ValueError, match="symmetry must be true or false"):
        meshes.chute(COMM, 0.05, 0.02, 1e-3, 2.5e-4, "false")
    with pytest.raises(ValueError, match="structured must be true or false"):
        meshes.chute(COMM, 0.05, 0.02, 1e-3, 2.5e-4, True, structured="yes")
    with pytest.raises(ValueError, match="refinement_width must be a positive"):
        meshes.chute(COMM, 0.05, 0.02, 1e-3, 2.5e-4, True, structured=True, refinement_width=0.0)
    with pytest.raises(
        ValueError, match=r"aligned distance 0.03 m lies outside the half width \[0, 0.025\]"
    ):
        meshes.chute(
            COMM, 0.05, 0.02, 1e-3, 2.5e-4, True, structured=True, aligned_distances=[0.01, 0.03]
        )
    with pytest.raises(ValueError, match="aligned_distances must be a list"):
        meshes.chute(COMM, 0.05, 0.02, 1e-3, 2.5e-4, True, aligned_distances=0.01)
    with pytest.raises(ValueError, match="aligned_distances must hold finite numbers"):
        meshes.chute(COMM, 0.05, 0.02, 1e-3, 2.5e-4, True, aligned_distances=[float("nan")])
    dm = build("chute", True)
    with pytest.raises(ValueError, match="no boundary 'floor'.*'inlet'"):
        dm.ds("floor")


def test_gmsh_left_as_found():
    assert not gmsh.isInitialized()
    build("chute", True)
    assert not gmsh.isInitialized()
    gmsh.initialize(readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("caller")
        gmsh.model.occ.addRectangle(0, 0, 0, 1, 1)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.Algorithm", 5)
        gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 1)
        build("silo", False)
        assert gmsh.isInitialized()
        assert gmsh.model.getCurrent() == "caller"
        assert gmsh.model.list() == ["", "caller"]
        assert gmsh.model.getEntities(2) == [(2, 1)]
        assert gmsh.option.getNumber("Mesh.Algorithm") == 5
        assert gmsh.option.getNumber("Mesh.MeshSizeFromPoints") == 1
    finally:
        gmsh.finalize()


@pytest.mark.mpi
@pytest.mark.parametrize("kind", ["hopper", "structured"])
def test_partitioned(kind):
    """On several ranks, every rank owns part of the mesh and the boundaries agree."""
    dm = build(kind, False)
    owned = dm.mesh.topology.index_map(2).size_local
    assert COMM.allreduce(owned) == dm.num_cells()
    if COMM.size > 1:
        assert min(COMM.allgather(owned)) > 0
    assert (
        COMM.allgather(sorted(dm.boundaries.items())) == [sorted(dm.boundaries.items())] * COMM.size
    )
    if kind == "structured":  # two triangles per rectangle, columns from the graded nodes
        p = STRUCTURED
        d = wall_graded_nodes(
            p["width"] / 2,
            p["cell_size"],
            p["wall_cell_size"],
            p["refinement_width"],
            p["aligned_distances"],
        )
        rows = round(p["length"] / p["cell_size"])
        assert dm.num_cells() == 2 * 2 * (len(d) - 1) * rows
        xs, _ = structured_columns(dm)
        assert len(xs) == 2 * len(d) - 1
