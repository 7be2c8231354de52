"""Post-processing on synthetic results with known answers (no finite-element solve).

Profiles come from the 1D references or from piecewise-linear fields, written and read
back with solver.output; solutions are P2 Lagrange .vtu pieces written with pyvista
(one piece, or two pieces with a layer of ghost cells as dolfinx writes under MPI).
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from postprocess.bands import linear_fit, reference_bands, solid_fraction_band, velocity_band
from postprocess.flux import line_normal, profile_flux, solution_flux
from postprocess.plots import plot_band_fit, plot_profiles, profile_curve, reference_curve
from postprocess.profiles import load_run, read_solution, sample_line, scaled_velocity
from solver.case import load_case
from solver.output import PROFILE_COLUMNS, profile_points, read_profile, write_profile
from solver.reference import exact_chute, quasistatic_chute
from solver.runs import reference_profile

from conftest import jop
from granflow_cli import ROOT

B = 0.025                       # half-width [m]
LENGTH = 0.02
RHO_P = 2500.0
U0 = 0.8                        # centreline speed of the synthetic solution [m/s]
TAN25 = math.tan(math.radians(25.0))
CHUTE = {"grain_diameter": 1e-3, "grain_density": RHO_P, "gravity": 9.81, "half_width": B}


@functools.cache
def chute(mass_flow_rate: float = 20.0):
    """The exact 1D chute, delta = 25 deg (slip branch for these flow rates)."""
    return exact_chute(jop(), **CHUTE, tan_delta=TAN25, mass_flow_rate=mass_flow_rate)


# --- synthetic solution.pvd --------------------------------------------------------------

def known_fields(points: np.ndarray) -> dict[str, np.ndarray]:
    """Quadratic fields, exact in P2 cells: u = (0, -U0 (1 - s^2)), s = x/b, and so on."""
    s, y = points[:, 0] / B, points[:, 1]
    zero = np.zeros(len(points))
    return {"velocity": np.column_stack([zero, -U0 * (1 - s**2), zero]),
            "pressure": 100.0 + 1000.0 * y,
            "solid_fraction": 0.6 - 0.04 * s**2,
            "inertial_number": 0.1 * s**2 + 0.01 * y / LENGTH}


def p2_rectangle(nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """Points and 6-node Lagrange triangles (vertices, then edge midpoints 01, 12, 20)."""
    X, Y = np.meshgrid(np.linspace(-B, B, 2 * nx + 1), np.linspace(0, LENGTH, 2 * ny + 1),
                       indexing="ij")
    points = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])

    def node(i: int, j: int) -> int:
        return i * (2 * ny + 1) + j

    cells = []
    for i in range(0, 2 * nx, 2):
        for j in range(0, 2 * ny, 2):
            a, b, c, d = (i, j), (i + 2, j), (i + 2, j + 2), (i, j + 2)
            for tri in ((a, b, c), (a, c, d)):
                edges = [((tri[m][0] + tri[n][0]) // 2, (tri[m][1] + tri[n][1]) // 2)
                         for m, n in ((0, 1), (1, 2), (2, 0))]
                cells.append([node(*v) for v in tri] + [node(*e) for e in edges])
    return points, np.array(cells)


def write_solution(directory: Path, pieces: int) -> Path:
    """solution.pvd -> solution.pvtu -> one .vtu per piece, split at x = 0 with ghost cells."""
    import pyvista as pv

    directory.mkdir(parents=True, exist_ok=True)
    points, cells = p2_rectangle(8, 3)
    centre = points[cells[:, :3], 0].mean(axis=1)
    owners = [centre < 0, centre >= 0] if pieces == 2 else [np.ones(len(cells), bool)]
    sources = []
    for k, owned in enumerate(owners):
        ghost = (np.abs(centre) < B / 8) & ~owned
        keep = owned | ghost
        grid = pv.UnstructuredGrid({pv.CellType.LAGRANGE_TRIANGLE: cells[keep]}, points)
        for name, values in known_fields(points).items():
            grid.point_data[name] = values
        grid.cell_data["vtkGhostType"] = ghost[keep].astype(np.uint8)
        grid.save(directory / f"solution_p{k}_000000.vtu")
        sources.append(f'<Piece Source="solution_p{k}_000000.vtu"/>')
    arrays = "".join(f'<PDataArray type="Float64" Name="{name}" '
                     f'NumberOfComponents="{1 if values.ndim == 1 else values.shape[1]}"/>'
                     for name, values in known_fields(points[:1]).items())
    (directory / "solution000000.pvtu").write_text(
        '<?xml version="1.0"?><VTKFile type="PUnstructuredGrid" version="1.0">'
        f'<PUnstructuredGrid GhostLevel="1"><PPointData>{arrays}</PPointData>'
        '<PCellData><PDataArray type="UInt8" Name="vtkGhostType"/></PCellData>'
        '<PPoints><PDataArray type="Float64" NumberOfComponents="3"/></PPoints>'
        f'{"".join(sources)}</PUnstructuredGrid></VTKFile>')
    pvd = directory / "solution.pvd"
    pvd.write_text('<?xml version="1.0"?><VTKFile type="Collection" version="1.0"><Collection>'
                   '<DataSet timestep="0" part="0" file="solution000000.pvtu"/>'
                   '</Collection></VTKFile>')
    return pvd


@pytest.fixture(scope="module", params=[1, 2], ids=["serial", "two-pieces"])
def solution(request, tmp_path_factory) -> Path:
    return write_solution(tmp_path_factory.mktemp(f"run{request.param}"), request.param)


# --- reading runs and sampling lines -----------------------------------------------------

def test_sample_line_gives_profile_columns_of_the_known_fields(solution):
    """Across the chute, along the wall and on the bottom edge: exact for quadratic fields."""
    for start, end in (((-B, 0.01), (B, 0.01)), ((B, 0.0), (B, LENGTH)), ((-B, 0.0), (B, 0.0))):
        profile = sample_line(solution.parent, start, end, 37)
        assert list(profile)[:6] == list(PROFILE_COLUMNS)
        assert list(profile)[6:] == ["inertial_number"]
        points = profile_points(start, end, 37)
        expected = known_fields(np.column_stack([points, np.zeros(37)]))
        np.testing.assert_allclose(profile["x"], points[:, 0])
        np.testing.assert_allclose(profile["u_x"], 0.0, atol=1e-10)
        np.testing.assert_allclose(profile["u_y"], expected["velocity"][:, 1], atol=1e-10)
        for name in ("pressure", "solid_fraction", "inertial_number"):
            np.testing.assert_allclose(profile[name], expected[name], rtol=1e-10)


def test_sample_line_selects_fields_and_rejects_points_outside(solution):
    grid = read_solution(solution)
    assert set(grid.point_data) == {"velocity", "pressure", "solid_fraction", "inertial_number"}
    assert list(sample_line(grid, (0, 0.01), (B, 0.01), 5, fields=()))[6:] == []
    with pytest.raises(ValueError, match="outside the mesh"):
        sample_line(grid, (0, 0.01), (2 * B, 0.01), 5)


def test_load_run_reads_summary_and_profiles(tmp_path):
    case = load_case(ROOT / "cases" / "chute_fully_developed.yaml")
    summary = {"status": "converged", "mass_flow_rate": 20.0,
               "parameters": case.model_dump(mode="json")}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    ref = chute()
    write_profile(tmp_path / "profile_mid.csv",
                  reference_profile(ref, profile_points((0, 0.01), (B, 0.01), 11)))
    run = load_run(tmp_path)
    assert run.status == "converged" and run.mass_flow_rate == 20.0
    assert list(run.profiles) == ["mid"] and run.solution is None
    assert run.case().name == case.name
    np.testing.assert_allclose(run.profiles["mid"]["u_y"], -ref.velocity(np.linspace(0, B, 11)))


def test_scaled_velocity_from_either_end():
    ref = chute()
    profile = reference_profile(ref, profile_points((0, 0.01), (B, 0.01), 51))
    y = np.linspace(0, B, 51)
    np.testing.assert_allclose(scaled_velocity(profile, "end"), ref.scaled_velocity(y), atol=1e-12)
    flipped = {k: v[::-1] for k, v in profile.items()}
    np.testing.assert_allclose(scaled_velocity(flipped, "start"), ref.scaled_velocity(y)[::-1],
                               atol=1e-12)


# --- band widths --------------------------------------------------------------------------

def linear_profile(distance_start: float, distance_end: float, points: int = 201):
    """Full-width line x = -b..b; u and phi linear in the distance d from the nearer wall,
    saturating at d = delta: u~ = min(1, d/delta), phi = phi_max - 0.05 max(0, 1 - d/delta)."""
    x = np.linspace(-B, B, points)
    d_start, d_end = x + B, B - x
    ramp = np.where(x < 0, np.minimum(1, d_start / distance_start),
                    np.minimum(1, d_end / distance_end))
    slip = np.where(x < 0, 0.1, 0.3)     # different slip at each wall
    u = slip + (1.0 - slip) * ramp
    return {"x": x, "y": np.full(points, 0.01), "u_x": 0 * x, "u_y": -u,
            "pressure": np.full(points, 50.0), "solid_fraction": 0.6 - 0.05 * (1 - ramp)}


def test_bands_of_piecewise_linear_profiles():
    """u~ = d/delta reaches 0.99 at 0.99 delta; phi < 0.6 - 1e-4 up to delta (1 - 1e-4/0.05)."""
    h = 2 * B / 200
    delta_start, delta_end = 10 * h, 17 * h
    profile = linear_profile(delta_start, delta_end)
    bands = velocity_band(profile, "both")
    assert bands.start == pytest.approx(0.99 * delta_start, rel=1e-12)
    assert bands.end == pytest.approx(0.99 * delta_end, rel=1e-12)
    assert bands.mean == pytest.approx(0.99 * (delta_start + delta_end) / 2, rel=1e-12)
    phi_bands = solid_fraction_band(profile, 0.6, 0.5, "both")
    assert phi_bands.start == pytest.approx(delta_start * (1 - 1e-4 / 0.05), rel=1e-12)
    assert phi_bands.end == pytest.approx(delta_end * (1 - 1e-4 / 0.05), rel=1e-12)
    half = {k: v[100:] for k, v in profile.items()}                   # centre -> wall
    assert velocity_band(half, "end").end == pytest.approx(0.99 * delta_end, rel=1e-12)
    assert velocity_band(half, "end").start is None
    reversed_half = {k: v[::-1] for k, v in half.items()}            # wall -> centre
    assert velocity_band(reversed_half, "start").start == pytest.approx(0.99 * delta_end, rel=1e-12)


def test_sliding_plug_and_fully_sheared_limits():
    plug = linear_profile(B, B)
    plug["u_y"] = np.full_like(plug["x"], -0.5)
    assert velocity_band(plug, "both").mean == 0.0
    sheared = linear_profile(B, B)
    sheared["solid_fraction"] = 0.55 + 0.0 * sheared["x"]           # never near phi_max
    half = {k: v[100:] for k, v in sheared.items()}
    assert solid_fraction_band(half, 0.6, 0.5).end == pytest.approx(B)


@pytest.mark.parametrize("points", [101, 201])
def test_bands_of_the_exact_reference(tmp_path, points):
    """Profiles of the exact 1D chute (written, read back): bands within the sampling step;
    the solid-fraction band is the sheared zone b - y_s to within one step."""
    h = B / (points - 1)
    ref = chute()
    exact = reference_bands(ref)
    assert exact.yielded == pytest.approx(ref.band_width, rel=1e-14)
    assert ref.scaled_velocity(B - exact.velocity) == pytest.approx(0.99, abs=1e-12)
    half, full = tmp_path / "half.csv", tmp_path / "full.csv"
    write_profile(half, reference_profile(ref, profile_points((0, 0.01), (B, 0.01), points)))
    wall_to_wall = profile_points((B, 0.01), (-B, 0.01), 2 * points - 1)
    write_profile(full, reference_profile(ref, wall_to_wall))
    half, full = read_profile(half), read_profile(full)
    solid = solid_fraction_band(half, 0.6, 0.5).end
    assert velocity_band(half).end == pytest.approx(exact.velocity, abs=0.2 * h)
    assert solid == pytest.approx(exact.solid_fraction, abs=0.2 * h)
    assert solid == pytest.approx(ref.band_width, abs=h)
    for bands, value in ((velocity_band(full, "both"), exact.velocity),
                         (solid_fraction_band(full, 0.6, 0.5, "both"), exact.solid_fraction)):
        assert bands.start == pytest.approx(value, abs=0.2 * h)
        assert bands.end == pytest.approx(bands.start, rel=1e-9)


def test_reference_bands_do_not_depend_on_flow_rate_while_the_wall_slips():
    """Paper §3: with Coulomb walls the scaled profiles, hence the bands, ignore Mdot."""
    bands = [reference_bands(chute(m))
             for m in (20.0, 100.0, 500.0)]
    for other in bands[1:]:
        assert other.velocity == pytest.approx(bands[0].velocity, rel=1e-9)
        assert other.solid_fraction == pytest.approx(bands[0].solid_fraction, rel=1e-9)


def test_bands_of_the_quasistatic_closed_form():
    """Band b (1 - mu_s/tan delta); phit = I0 (y - a)/(c - y) = t at y = (a I0 + c t)/(I0 + t)."""
    rheology = jop()
    qs = quasistatic_chute(rheology, B, TAN25)
    bands = reference_bands(qs, relative_tolerance=1e-3)
    assert bands.yielded == pytest.approx(B * (1 - rheology.mu_s / TAN25), rel=1e-14)
    a, c, t = rheology.mu_s * B / TAN25, rheology.mu_2 * B / TAN25, 1e-3
    assert bands.solid_fraction == pytest.approx(B - (a * rheology.I0 + c * t) / (rheology.I0 + t),
                                                 rel=1e-12)
    y = np.linspace(0, B, 401)
    profile = {"x": y, "y": 0 * y + 0.01, "u_x": 0 * y,
               "u_y": -(0.2 + 0.5 * qs.scaled_velocity(y)), "pressure": 0 * y + 50.0,
               "solid_fraction": rheology.phi_max - 0.1 * qs.phit(y)}
    assert velocity_band(profile).end == pytest.approx(bands.velocity, abs=0.2 * B / 400)
    assert solid_fraction_band(profile, 0.6, 0.5).end == pytest.approx(bands.solid_fraction,
                                                                        abs=0.2 * B / 400)


def test_linear_fit():
    x = np.array([0.01, 0.02, 0.03, 0.05])
    fit = linear_fit(x, 0.12 * x + 1e-3)
    assert (fit.slope, fit.intercept, fit.r_squared) == pytest.approx((0.12, 1e-3, 1.0))
    noisy = linear_fit([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 1.0, 3.0])    # by hand: y = 0.9x - 0.1
    assert (noisy.slope, noisy.intercept) == pytest.approx((0.9, -0.1))
    assert noisy.r_squared == pytest.approx(1 - 0.7 / 4.75)


# --- flow rate --------------------------------------------------------------------------

def test_flux_of_the_known_field(solution):
    """int rho_p phi u.n ds = rho_p U0 b int_-1^1 (0.6 - 0.04 s^2)(1 - s^2) ds on any wall-to-wall
    line (the field is divergence-free); the reversed line counts it negative."""
    expected = RHO_P * U0 * B * (0.6 * 4 / 3 - 0.04 * 4 / 15)
    for start, end, sign in (((-B, 0.01), (B, 0.01), 1), ((-B, 0.002), (B, 0.018), 1),
                             ((B, 0.0), (-B, 0.0), -1)):
        flux = solution_flux(solution, start, end, RHO_P)
        assert flux == pytest.approx(sign * expected, rel=1e-6)
    np.testing.assert_allclose(line_normal((0, 0), (2, 0)), [0, -1])


def test_profile_flux_of_the_reference_is_half_the_flow_rate():
    ref = chute()
    profile = reference_profile(ref, profile_points((0, 0.01), (B, 0.01), 4001))
    assert profile_flux(profile, RHO_P) == pytest.approx(10.0, rel=1e-5)


# --- figures ------------------------------------------------------------------------------

def assert_png(path: Path) -> None:
    from matplotlib.image import imread

    image = imread(path)
    assert image.ndim == 3 and image.shape[0] > 100 and np.ptp(image[..., :3]) > 0.5


def test_profile_and_fit_figures(tmp_path):
    rheology = jop()
    ref = chute()
    run = reference_profile(ref, profile_points((0, 0.01), (B, 0.01), 41))
    curves = [profile_curve("run", run, B), reference_curve("exact 1D", ref),
              reference_curve("quasistatic", quasistatic_chute(rheology, B, TAN25), rheology)]
    np.testing.assert_allclose(curves[0].position, np.linspace(0, 1, 41))
    assert_png(plot_profiles(curves, tmp_path / "profiles.png", title="chute"))
    widths = [reference_bands(quasistatic_chute(rheology, b, TAN25)).velocity
              for b in (0.01, 0.02, 0.03)]
    fit = plot_band_fit([0.02, 0.04, 0.06], widths, tmp_path / "fit.png", xlabel="W [m]")
    assert fit.r_squared == pytest.approx(1.0, abs=1e-12)     # closed form: band proportional to b
    assert fit.intercept == pytest.approx(0.0, abs=1e-12)
    assert_png(tmp_path / "fit.png")


