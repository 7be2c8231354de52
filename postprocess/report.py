"""`granflow figures`: the paper's chute results from the 2D solver, with the 1D references.

Series of fully developed vertical chutes (cases/chute_fully_developed.yaml, with the
width W, the wall friction angle delta and the flow rate Mdot changed) are solved by the
2D solver; every run is read back from its folder (``chute_result``: summary.json and
profile_across.csv, a line across the half width at mid-length), so the figures can be
redrawn from old runs. Beside each run, the exact 1D solution (``solver.reference``,
DESIGN.md §4) and the paper's quasistatic closed form (eqs. phiprof, velprof):

* like the paper's fig. shearboh: scaled velocity (eq. shearbandw) and solid fraction
  against the distance from the wall for W = 20 d ... 100 d at delta = 25 deg, and band
  width against W with its least-squares line (the model: linear);
* like fig. shearbuh: the same at W = 50 d against delta (the model: growing towards
  the quasistatic asymptote b (1 - mu_s/mu_2) as tan(delta) -> mu_2);
* flow-rate independence at W = 50 d, delta = 25 deg: scaled profiles at several flow
  rates above the threshold (slip branch: they collapse) and below it (stuck wall:
  the band narrows with Mdot), band width against Mdot across the threshold;
* well-posedness: each run's ``ill_posed_fraction`` (Barker-Gray, solver.wellposedness)
  beside the 1D solution's, and pictures of the 2D fields of a chute and of the silo
  (cases/silo_flat.yaml) as fields.png is drawn (postprocess.pictures).

Band widths (postprocess.bands), measured from the wall: the velocity band (u~ rises
from 0 to 0.99), the main one (robust: the velocity is continuous, P2), and the
solid-fraction band (phi < phi_max - 1e-3 (phi_max - phi_min)); the 1D references add
the yielded zone b - y_s. Flow rates are given as multiples of the threshold flow rate
at which the wall starts to slip (``threshold_mass_flow_rate``) of the chute they
belong to.

The report (report.md), its figures (PNG) and its numbers (results.json) go into one
folder; the runs into another (``runs``, default results/paper).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from postprocess.bands import (
    LinearFit,
    ReferenceBands,
    linear_fit,
    reference_bands,
    solid_fraction_band,
    velocity_band,
)
from postprocess.pictures import PANELS, draw_fields
from postprocess.plots import (
    BandCurve,
    ProfileCurve,
    plot_band_widths,
    plot_profiles,
    profile_curve,
    reference_curve,
)
from postprocess.profiles import Profile, load_run, scaled_velocity
from solver.case import Case, load_case
from solver.reference import (
    ChuteReference,
    exact_chute,
    quasistatic_chute,
    threshold_mass_flow_rate,
)
from solver.runs import chute_reference
from solver.wellposedness import ill_posed_fraction, well_posed_intervals

ROOT = Path(__file__).resolve().parents[1]
CHUTE_CASE = ROOT / "cases" / "chute_fully_developed.yaml"
SILO_CASE = ROOT / "cases" / "silo_flat.yaml"
PROFILE = "across"
FIELDS = (*(panel for panel in PANELS if panel[0] != "pressure"),
          ("ill_posed", "ill-posed (1) / well-posed or jammed (0)"))
"""The field figures' panels: fields.png's without the pressure, with the ill-posed region."""


@dataclass(frozen=True)
class Settings:
    """What the report runs. Widths in grain diameters, angles in degrees, flow rates as
    multiples of the threshold flow rate; mesh sizes [m] (None: the case file's)."""

    widths_d: tuple[float, ...] = (20.0, 40.0, 60.0, 80.0, 100.0)
    angles_deg: tuple[float, ...] = (22.0, 23.5, 25.0, 26.5, 28.0)
    slip_factors: tuple[float, ...] = (1.25, 1.5, 2.0, 3.0)
    stuck_factors: tuple[float, ...] = (0.3, 0.5, 0.75)
    width_d: float = 50.0          # of the angle and flow-rate series
    angle_deg: float = 25.0        # of the width and flow-rate series
    flow_factor: float = 2.0       # of the width and angle series
    cell_size: float | None = None
    wall_cell_size: float | None = None
    profile_points: int = 1001
    reference_points: int = 6      # 1D points besides the runs' (each costs ~1 s)
    length: float | None = None    # chute length [m] (fully developed: any)
    silo: bool = True


FULL = Settings()
QUICK = Settings(widths_d=(20.0, 35.0, 50.0), angles_deg=(22.0, 25.0, 28.0),
                 slip_factors=(2.0, 3.0), stuck_factors=(0.4, 0.8), cell_size=2e-3,
                 wall_cell_size=5e-4, profile_points=401, reference_points=0, length=0.01,
                 silo=False)
"""Coarse meshes and few points: the tests' sweeps (about a minute); no silo."""


# --- one chute run, read back from its folder --------------------------------------------

@dataclass(frozen=True)
class ChuteResult:
    """A fully developed chute run (its folder's files) and its 1D reference."""

    directory: Path
    case: Case
    summary: dict[str, Any]
    profile: Profile
    reference: ChuteReference
    velocity_band: float
    solid_fraction_band: float
    reference_bands: ReferenceBands

    @property
    def grain_diameter(self) -> float:
        return self.case.material.grain_diameter

    @property
    def width_d(self) -> float:
        return self.case.geometry.width / self.grain_diameter

    @property
    def angle_deg(self) -> float:
        return self.case.walls.friction_angle_deg

    @property
    def mass_flow_rate(self) -> float:
        return self.case.flow.mass_flow_rate

    def reference_ill_posed_fraction(self, points: int = 20001) -> float:
        """The 1D solution's share of its sheared zone where the law is ill-posed."""
        y = np.linspace(0.0, self.reference.half_width, points)
        return ill_posed_fraction(self.case.material.rheology.build(),
                                  self.reference.inertial_number(y))


def chute_result(directory: str | Path, profile: str = PROFILE) -> ChuteResult:
    """Read a fully developed chute run and measure its band widths at the wall end of
    the profile line (x = b)."""
    run = load_run(directory)
    if run.status != "converged":
        raise ValueError(f"{directory}: run did not converge ({run.summary.get('reason')})")
    case = run.case()
    rheology = case.material.rheology.build()
    line = run.profiles[profile]
    ref = chute_reference(case)
    return ChuteResult(Path(directory), case, run.summary, line, ref,
                       velocity_band(line).end,
                       solid_fraction_band(line, rheology.phi_max, rheology.phi_min).end,
                       reference_bands(ref))


def threshold_of(case: Case, width: float, angle_deg: float) -> float:
    """Flow rate [kg/(m s)] at which the Coulomb wall of that chute starts to slip."""
    m = case.material
    return threshold_mass_flow_rate(m.rheology.build(), m.grain_diameter, m.grain_density,
                                    case.gravity_magnitude, 0.5 * width,
                                    math.tan(math.radians(angle_deg)))


def chute_case(base: Case, width_d: float, angle_deg: float, mass_flow_rate: float,
               settings: Settings, name: str) -> Case:
    """``base`` with W = width_d d, delta, Mdot [kg/(m s)], the settings' mesh sizes and
    one profile line across the half width at mid-length."""
    data = base.model_dump(mode="json")
    width = width_d * base.material.grain_diameter
    length = settings.length or base.geometry.length
    data["name"] = name
    data["geometry"].update(width=width, length=length)
    data["walls"] = {"friction_angle_deg": angle_deg}
    data["flow"]["mass_flow_rate"] = mass_flow_rate
    for key in ("cell_size", "wall_cell_size"):
        if getattr(settings, key) is not None:
            data["mesh"][key] = getattr(settings, key)
    data["output"] = {"vtk": True, "pictures": False, "profiles": [    # the report draws its own
        {"name": PROFILE, "start": [0.0, 0.5 * length], "end": [0.5 * width, 0.5 * length],
         "points": settings.profile_points}]}
    return Case.model_validate(data)


# --- running the series ------------------------------------------------------------------

def _key(case: Case) -> str:
    return json.dumps(case.model_dump(mode="json"), sort_keys=True)


@dataclass
class ReportRuns:
    """The report's runs. Each series is one ``solver.sweep.run_sweep`` into
    ``runs/<series>/`` (a folder per run, and sweep.csv); a case that an earlier series
    solved, or, with ``reuse``, that a converged run anywhere under ``runs`` holds, is
    not solved again. (Fully developed chutes start from their exact 1D solution, so
    ``run_sweep`` does not warm-start them.)"""

    runs: Path
    say: Callable[[str], None] = print
    reuse: bool = False
    solved: dict[str, Path] = field(default_factory=dict)
    reused: set[Path] = field(default_factory=set)
    """folders of earlier runs that were taken"""

    def __post_init__(self) -> None:
        if not self.reuse:
            return
        for path in sorted(self.runs.glob("**/summary.json")):
            summary = json.loads(path.read_text())
            if summary.get("status") == "converged":
                case = Case.model_validate(summary["parameters"])
                self.solved.setdefault(_key(case), path.parent)
        self._earlier = set(self.solved.values())

    def run(self, series: str, cases: Sequence[tuple[dict[str, Any], Case]]) -> list[Path]:
        """The run folder of each (label values, case); SolveFailed if one fails."""
        import solver.environment  # noqa: F401  (MPI before dolfinx)

        from mpi4py import MPI

        from solver.simulate import SolveFailed
        from solver.sweep import run_sweep

        new = [(combo, case) for combo, case in cases if _key(case) not in self.solved]
        if self.reuse:
            self.reused |= {self.solved.get(_key(c)) for _, c in cases} & self._earlier

        def on_run(index: int, row: dict[str, Any]) -> None:
            self.say(f"{series} {row['run']}: {row['status']}, {row.get('newton_iterations')} "
                     f"Newton iterations, {row.get('dofs')} dofs, {row['wall_time_s']:.1f} s")

        if new:
            rows = run_sweep(list(new), self.runs / series, MPI.COMM_WORLD, on_run=on_run)
            for (_, case), row in zip(new, rows, strict=True):
                if row["status"] != "converged":
                    raise SolveFailed({"status": "failed",
                                       "reason": f"{case.name}: {row.get('reason')}"})
                self.solved[_key(case)] = self.runs / series / row["run"]
        return [self.solved[_key(case)] for _, case in cases]


@dataclass
class ChuteSeries:
    """Chute runs at (W/d, delta, Mdot / threshold), read back as ChuteResults."""

    base: Case
    settings: Settings
    runs: ReportRuns
    results: dict[str, ChuteResult] = field(default_factory=dict)

    def threshold(self, width_d: float, angle_deg: float) -> float:
        return threshold_of(self.base, width_d * self.base.material.grain_diameter, angle_deg)

    def run(self, series: str, points: Sequence[tuple[float, float, float]]
            ) -> list[ChuteResult]:
        """Runs at (W/d, delta, factor), Mdot = factor x that chute's threshold flow rate."""
        cases = []
        for width_d, angle_deg, factor in points:
            mdot = factor * self.threshold(width_d, angle_deg)
            name = f"chute_W{width_d:g}d_delta{angle_deg:g}_M{mdot:.4g}"
            cases.append(({"W_d": width_d, "delta_deg": angle_deg, "Mdot": float(f"{mdot:.4g}")},
                          chute_case(self.base, width_d, angle_deg, mdot, self.settings, name)))
        folders = self.runs.run(series, cases)
        for (_, case), folder in zip(cases, folders, strict=True):
            if _key(case) not in self.results:
                self.results[_key(case)] = chute_result(folder)
        return [self.results[_key(case)] for _, case in cases]


# --- measurements ------------------------------------------------------------------------

def band_table(results: Sequence[ChuteResult]) -> list[dict[str, Any]]:
    """One row per run: parameters, 2D and 1D band widths [m], well-posedness."""
    rows = []
    for r in results:
        rb = r.reference_bands
        rows.append({
            "run": f"{r.directory.parent.name}/{r.directory.name}", "width_d": r.width_d,
            "angle_deg": r.angle_deg, "mass_flow_rate": r.mass_flow_rate,
            "branch": r.reference.branch, "dofs": r.summary["dofs"],
            "wall_time_s": r.summary["wall_time_s"],
            "velocity_band": r.velocity_band, "velocity_band_1d": rb.velocity,
            "solid_fraction_band": r.solid_fraction_band,
            "solid_fraction_band_1d": rb.solid_fraction, "yielded_1d": rb.yielded,
            "ill_posed_fraction": r.summary.get("ill_posed_fraction"),
            "ill_posed_fraction_1d": r.reference_ill_posed_fraction()})
    return rows


def profile_difference(a: ChuteResult, b: ChuteResult) -> dict[str, float]:
    """Largest differences between two runs' scaled velocity and scaled solid fraction
    (phi_max - phi)/(phi_max - phi_min) on the same profile points."""
    rheology = a.case.material.rheology.build()
    span = rheology.phi_max - rheology.phi_min
    if not np.allclose(a.profile["x"], b.profile["x"]):
        raise ValueError("profiles at different points")
    return {"scaled_velocity": float(np.max(np.abs(scaled_velocity(a.profile)
                                                   - scaled_velocity(b.profile)))),
            "scaled_solid_fraction": float(np.max(np.abs(a.profile["solid_fraction"]
                                                         - b.profile["solid_fraction"])) / span)}


def width_fit(results: Sequence[ChuteResult]) -> dict[str, Any]:
    """Velocity band against W: the 2D runs' line and the exact 1D one, same widths."""
    W = np.array([r.case.geometry.width for r in results])
    fit_2d = linear_fit(W, [r.velocity_band for r in results])
    fit_1d = linear_fit(W, [r.reference_bands.velocity for r in results])
    return {"fem": asdict(fit_2d), "exact_1d": asdict(fit_1d),
            "slope_relative_difference": fit_2d.slope / fit_1d.slope - 1}


def ill_posed_split(directory: Path, rheology: Any) -> dict[str, float]:
    """Shares of the sheared area (I > 1e-4) where the law is ill-posed at I below and
    above its well-posed range, from solution.pvd: point fields averaged over each VTK
    cell, cell areas as weights (the edges of the regions to within a cell)."""
    from postprocess.profiles import read_solution
    from solver.wellposedness import SHEARED_INERTIAL_NUMBER

    (low, high), = well_posed_intervals(rheology)
    grid = read_solution(directory).point_data_to_cell_data()
    area = np.asarray(grid.compute_cell_sizes(length=False, volume=False)["Area"])
    I = np.asarray(grid.cell_data["inertial_number"])
    ill = np.asarray(grid.cell_data["ill_posed"])
    sheared = I > SHEARED_INERTIAL_NUMBER
    total = np.sum(area[sheared])
    return {"ill_posed_share_low_I": float(np.sum((area * ill)[sheared & (I < low)]) / total),
            "ill_posed_share_high_I": float(np.sum((area * ill)[sheared & (I > high)]) / total),
            "sheared_area_share": float(total / np.sum(area))}


# --- figures -----------------------------------------------------------------------------

_COLORS = [f"C{k}" for k in range(10)]


def _from_wall(curve: ProfileCurve, half_width: float, d: float) -> ProfileCurve:
    return replace(curve, position=(1 - curve.position) * half_width / d)


def _profiles(results: Sequence[ChuteResult], labels: Sequence[str], path: Path,
              title: str) -> Path:
    """Each run (markers) and its exact 1D solution (dashed), against the distance from
    the wall in grain diameters."""
    curves = []
    for k, (r, label) in enumerate(zip(results, labels, strict=True)):
        b, d, color = r.reference.half_width, r.grain_diameter, _COLORS[k % 10]
        curves.append(replace(_from_wall(profile_curve(f"{label} (2D)", r.profile, b), b, d),
                              color=color))
        curves.append(replace(_from_wall(reference_curve(f"{label} (1D)", r.reference), b, d),
                              color=color))
    reach = max(1.5 * r.reference_bands.yielded / r.grain_diameter for r in results)
    return plot_profiles(curves, path, title=title, xlabel="distance from the wall / d",
                         xlim=(0.0, reach))


def _reference_band_curves(runs: Sequence[tuple[float, ChuteResult]],
                           extra: Sequence[tuple[float, ChuteReference]],
                           d: float, with_quasistatic: bool) -> list[BandCurve]:
    """Dashed lines of the 1D bands (and of the closed form's) over a parameter: the
    runs' references and ``extra`` ones."""
    points = sorted([(x, r.reference, r.reference_bands) for x, r in runs]
                    + [(x, ref, reference_bands(ref)) for x, ref in extra], key=lambda p: p[0])
    x = np.array([p[0] for p in points])
    references = [(p[0], p[1]) for p in points]
    bands = [p[2] for p in points]
    curves = [BandCurve("1D exact: velocity band", x, np.array([b.velocity for b in bands]) / d,
                        reference=True, color="C0"),
              BandCurve("1D exact: solid-fraction band", x,
                        np.array([b.solid_fraction for b in bands]) / d, reference=True,
                        color="C1"),
              BandCurve("1D exact: yielded zone b - y_s", x,
                        np.array([b.yielded for b in bands]) / d, reference=True, color="C2")]
    if with_quasistatic:
        rheology = references[0][1].rheology
        closed = [quasistatic_chute(rheology, ref.half_width, ref.tan_delta).band_width
                  for _, ref in references]
        curves.append(BandCurve("quasistatic b (1 - mu_s / tan delta)", x,
                                np.array(closed) / d, reference=True, color="C3"))
    return curves


def _run_band_curves(x: Sequence[float], results: Sequence[ChuteResult],
                     fit: LinearFit | None = None) -> list[BandCurve]:
    d = results[0].grain_diameter
    x = np.asarray(x, dtype=float)
    label = "2D: velocity band"
    curves = [BandCurve(label, x, np.array([r.velocity_band for r in results]) / d, color="C0"),
              BandCurve("2D: solid-fraction band", x,
                        np.array([r.solid_fraction_band for r in results]) / d, color="C1")]
    if fit is not None:
        line = np.array([x.min(), x.max()])
        curves.append(BandCurve(f"2D fit: slope {fit.slope:.4f}, R$^2$ = {fit.r_squared:.6f}",
                                line, fit.slope * line + fit.intercept,
                                reference=True, color="grey"))
    return curves


def _exact(case: Case, width: float, angle_deg: float, factor: float) -> ChuteReference:
    """The exact 1D chute at Mdot = factor x its threshold flow rate."""
    m = case.material
    return exact_chute(m.rheology.build(), grain_diameter=m.grain_diameter,
                       grain_density=m.grain_density, gravity=case.gravity_magnitude,
                       half_width=0.5 * width, tan_delta=math.tan(math.radians(angle_deg)),
                       mass_flow_rate=factor * threshold_of(case, width, angle_deg))


# --- the report --------------------------------------------------------------------------

def make_report(out: str | Path, settings: Settings = FULL, runs: str | Path | None = None,
                say: Callable[[str], None] = print, reuse: bool = False) -> dict[str, Any]:
    """Solve the series, write the figures, report.md and results.json into ``out``
    (``reuse``: take the runs already in ``runs`` that match, see ChuteSeries)."""
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = Path(runs) if runs is not None else ROOT / "results" / "paper"
    base = load_case(CHUTE_CASE)
    d = base.material.grain_diameter
    report_runs = ReportRuns(runs, say, reuse)
    series = ChuteSeries(base, settings, report_runs)
    s = settings
    results: dict[str, Any] = {"settings": asdict(s), "commit": _commit()}  # before writing
    figures: dict[str, str] = {}

    # fig. shearboh: band width against W
    by_width = series.run("width", [(w, s.angle_deg, s.flow_factor) for w in s.widths_d])
    results["width"] = {"runs": band_table(by_width), "fit": width_fit(by_width)}
    figures["width_profiles"] = _profiles(
        by_width, [f"W = {w:g} d" for w in s.widths_d], out / "width_profiles.png",
        f"delta = {s.angle_deg:g} deg, Mdot = {s.flow_factor:g} x threshold").name
    fit = linear_fit([r.width_d for r in by_width], [r.velocity_band / d for r in by_width])
    # (the 1D bands are proportional to W: the runs' references draw the lines)
    figures["width_bands"] = plot_band_widths(
        _run_band_curves(s.widths_d, by_width, fit)
        + _reference_band_curves(list(zip(s.widths_d, by_width)), [], d, True),
        out / "width_bands.png", "chute width W / d", "band width / d").name

    # fig. shearbuh: band width against delta
    by_angle = series.run("angle", [(s.width_d, a, s.flow_factor) for a in s.angles_deg])
    increasing = bool(np.all(np.diff([r.velocity_band for r in by_angle]) > 0))
    rheology = base.material.rheology.build()
    asymptote = 0.5 * s.width_d * (1 - rheology.mu_s / rheology.mu_2)
    results["angle"] = {"runs": band_table(by_angle), "velocity_band_increasing": increasing,
                        "quasistatic_asymptote_d": asymptote}
    figures["angle_profiles"] = _profiles(
        by_angle, [f"delta = {a:g} deg" for a in s.angles_deg], out / "angle_profiles.png",
        f"W = {s.width_d:g} d, Mdot = {s.flow_factor:g} x threshold").name
    mu_2_deg = math.degrees(math.atan(rheology.mu_2))
    # up to 31 deg: towards mu_2 (32.76 deg) the wall's phi -> phi_min and below
    angles = np.linspace(math.degrees(math.atan(rheology.mu_s)) + 0.2, 31.0,
                         2 * s.reference_points)
    refs = [(a, _exact(base, s.width_d * d, a, s.flow_factor)) for a in angles]
    figures["angle_bands"] = plot_band_widths(
        _run_band_curves(s.angles_deg, by_angle)
        + _reference_band_curves(list(zip(s.angles_deg, by_angle)), refs, d, True)
        + [BandCurve("asymptote b (1 - mu_s / mu_2)",
                     np.array([min([*s.angles_deg, *angles]), mu_2_deg]),
                     np.array([asymptote, asymptote]), reference=True, color="C4")],
        out / "angle_bands.png", "wall friction angle delta [deg]", "band width / d").name

    # flow-rate independence
    threshold = series.threshold(s.width_d, s.angle_deg)
    chute = (s.width_d, s.angle_deg)
    slip = series.run("flow_slip", [(*chute, f) for f in s.slip_factors])
    stuck = series.run("flow_stuck", [(*chute, f) for f in s.stuck_factors])
    results["flow_rate"] = {
        "threshold_mass_flow_rate": threshold,
        "runs": band_table(stuck + slip),
        "slip_difference": [profile_difference(slip[0], r) for r in slip[1:]],
        "stuck_difference": [profile_difference(stuck[0], r) for r in stuck[1:]]}
    for name, group, factors in (("slip", slip, s.slip_factors), ("stuck", stuck, s.stuck_factors)):
        figures[f"flow_{name}_profiles"] = _profiles(
            group, [f"Mdot = {f:g} x threshold" for f in factors],
            out / f"flow_{name}_profiles.png",
            f"{name} branch: W = {s.width_d:g} d, delta = {s.angle_deg:g} deg").name
    factors = np.append(np.linspace(0.2, 1.0, s.reference_points, endpoint=False), 1.0)
    refs = [(f, _exact(base, s.width_d * d, s.angle_deg, f)) for f in factors]
    figures["flow_bands"] = plot_band_widths(
        _run_band_curves(s.stuck_factors + s.slip_factors, stuck + slip)
        + _reference_band_curves(list(zip(s.stuck_factors + s.slip_factors, stuck + slip)),
                                 refs, d, False), out / "flow_bands.png",
        "Mdot / threshold flow rate", "band width / d", markers={"threshold": 1.0}).name

    # 2D fields and well-posedness
    chute_run = series.run("flow_slip", [(*chute, s.flow_factor)])[0]
    draw_fields(chute_run.directory, out / "chute_fields.png", mirror=True, panels=FIELDS)
    figures["chute_fields"] = "chute_fields.png"
    if s.silo:
        silo = load_case(SILO_CASE)
        silo_run = report_runs.run("silo", [({"case": silo.name}, silo)])[0]
        summary = load_run(silo_run).summary
        results["silo"] = {k: summary[k] for k in ("mass_flow_rate", "dofs", "wall_time_s",
                                                   "ill_posed_fraction")}
        results["silo"].update(ill_posed_split(silo_run, rheology))
        draw_fields(silo_run, out / "silo_fields.png", mirror=True, panels=FIELDS)
        figures["silo_fields"] = "silo_fields.png"
    results["well_posed_inertial_numbers"] = well_posed_intervals(rheology)
    results["figures"] = figures
    results["reused_runs"] = len(report_runs.reused)
    results["wall_time_s"] = time.perf_counter() - start
    results["load_average"] = os.getloadavg()
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
    (out / "report.md").write_text(render(results))
    return results


def _commit() -> str:
    """The git commit of the code that made the report, "+ changes" if the tree is dirty."""
    import subprocess

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True,
                              text=True).stdout.strip()

    head = git("rev-parse", "--short", "HEAD") or "unknown"
    return head + (" + changes" if git("status", "--porcelain", "--untracked-files=no") else "")


# --- markdown ----------------------------------------------------------------------------

def _table(rows: Sequence[dict[str, Any]], d: float) -> list[str]:
    lines = ["| W / d | delta [deg] | Mdot [kg/(m s)] | branch | velocity band / d: 2D | 1D | "
             "rel. diff. | solid-fraction band / d: 2D | 1D | yielded / d (1D) | "
             "ill-posed fraction: 2D | 1D | dofs | run time [s] |",
             "|" + "---|" * 14]
    for r in rows:
        lines.append(
            f"| {r['width_d']:g} | {r['angle_deg']:g} | {r['mass_flow_rate']:.4g} | "
            f"{r['branch']} | {r['velocity_band'] / d:.4f} | {r['velocity_band_1d'] / d:.4f} | "
            f"{r['velocity_band'] / r['velocity_band_1d'] - 1:.1e} | "
            f"{r['solid_fraction_band'] / d:.4f} | {r['solid_fraction_band_1d'] / d:.4f} | "
            f"{r['yielded_1d'] / d:.4f} | {r['ill_posed_fraction']:.4f} | "
            f"{r['ill_posed_fraction_1d']:.4f} | {r['dofs']} | {r['wall_time_s']:.1f} |")
    return lines


def render(results: dict[str, Any]) -> str:
    """report.md from results.json's content."""
    s = results["settings"]
    d = load_case(CHUTE_CASE).material.grain_diameter
    fig = results["figures"]
    fit = results["width"]["fit"]
    angle = results["angle"]
    flow = results["flow_rate"]
    low, high = results["well_posed_inertial_numbers"][0]
    steps = np.diff([r["velocity_band"] / d for r in angle["runs"]])
    mesh = ("the case file's mesh" if s["cell_size"] is None else
            f"cell size {s['cell_size']:g} m, {s['wall_cell_size']:g} m at the wall")

    def worst(key: str, group: str) -> float:
        return max(r[key] for r in flow[f"{group}_difference"])

    lines = [
        "# The paper's chute results from the 2D solver",
        "",
        "Generated by `granflow figures` (postprocess/report.py) from runs of the code at "
        f"commit {results['commit']}: {results['wall_time_s']:.0f} s in all on this 2-core "
        "machine"
        + (f", {results['reused_runs']} runs reused from earlier"
           if results["reused_runs"] else "")
        + f" (load average "
        f"{results['load_average'][0]:.1f} at the end), {mesh}, profiles of "
        f"{s['profile_points']} points across the half width at mid-length. Every number "
        "below is in results.json. 2D: the finite-element solution; 1D: the exact fully "
        "developed solution (solver/reference.py) of the same chute; quasistatic: the paper's "
        "closed form (eqs. phiprof, velprof).",
        "",
        "Band widths, from the wall: *velocity band*, where (u - u_slip)/(u_max - u_slip) "
        "(eq. shearbandw) reaches 0.99; *solid-fraction band*, where phi < phi_max - 1e-3 "
        "(phi_max - phi_min); *yielded zone* (1D), b - y_s, where G exceeds mu_s. Flow rates "
        "as multiples of the threshold at which the wall starts to slip.",
        "",
        "## Band width against the chute width (fig. 2 of the paper), "
        f"delta = {s['angle_deg']:g} deg",
        "",
        f"![profiles]({fig['width_profiles']})",
        "",
        f"![bands]({fig['width_bands']})",
        "",
        f"Velocity band against W: slope {fit['fem']['slope']:.5f} (2D), "
        f"{fit['exact_1d']['slope']:.5f} (1D exact), relative difference "
        f"{fit['slope_relative_difference']:.1e}; R^2 = {fit['fem']['r_squared']:.8f} (2D). "
        "Linear, as the paper finds: in the slip branch the 1D profiles depend on y/b only, "
        "so every band is proportional to W.",
        "",
        *_table(results["width"]["runs"], d),
        "",
        f"## Band width against the wall friction angle (fig. 3), W = {s['width_d']:g} d",
        "",
        f"![profiles]({fig['angle_profiles']})",
        "",
        f"![bands]({fig['angle_bands']})",
        "",
        "Velocity band increasing with delta: "
        f"{'yes' if angle['velocity_band_increasing'] else 'NO'}, by "
        + ", ".join(f"{step:.3f}" for step in steps)
        + " d from one angle to the next (2D)"
        + (": the growth slows" if np.all(np.diff(steps) < 0) else "")
        + ". The quasistatic band "
        f"b (1 - mu_s/tan delta) is bounded by b (1 - mu_s/mu_2) = "
        f"{angle['quasistatic_asymptote_d']:.2f} d, reached as tan delta -> mu_2 (no "
        "Coulomb-slip solution beyond).",
        "",
        *_table(angle["runs"], d),
        "",
        f"## Flow-rate independence, W = {s['width_d']:g} d, delta = {s['angle_deg']:g} deg",
        "",
        f"Threshold flow rate {flow['threshold_mass_flow_rate']:.4g} kg/(m s). Largest "
        "difference from the first profile of each branch, scaled velocity / scaled solid "
        f"fraction: slip branch {worst('scaled_velocity', 'slip'):.1e} / "
        f"{worst('scaled_solid_fraction', 'slip'):.1e} (the profiles collapse), stuck branch "
        f"{worst('scaled_velocity', 'stuck'):.1e} / {worst('scaled_solid_fraction', 'stuck'):.1e} "
        "(they do not: the wall sticks and the band narrows with Mdot).",
        "",
        f"![slip]({fig['flow_slip_profiles']})",
        "",
        f"![stuck]({fig['flow_stuck_profiles']})",
        "",
        f"![bands]({fig['flow_bands']})",
        "",
        *_table(flow["runs"], d),
        "",
        "## Well-posedness and 2D fields",
        "",
        "Barker-Gray criterion of the local mu(I) law (solver/wellposedness.py): with these "
        f"parameters well-posed only for {low:.4g} < I < {high:.4g}. Each run writes the "
        "fields `barker_gray` (C) and `ill_posed` (1 where sheared, I > 1e-4, and C >= 0) "
        "and, in summary.json, `ill_posed_fraction`, the share of the sheared area where "
        "C >= 0 (tables above, beside the 1D solution's share of its sheared zone). In the "
        "chutes the ill-posed part is the slowly sheared edge of the band next to the "
        "jammed core (I < "
        f"{low:.3g}): results there may depend on the mesh.",
        "",
        f"![chute]({fig['chute_fields']})",
        "",
    ]
    if "silo_fields" in fig:
        silo = results["silo"]
        lines += [f"Silo (cases/silo_flat.yaml): discharge {silo['mass_flow_rate']:.4g} kg/(m s), "
                  f"ill-posed fraction of the sheared area {silo['ill_posed_fraction']:.3f}, "
                  f"{silo['dofs']} dofs, {silo['wall_time_s']:.0f} s. The sheared region "
                  f"(I > 1e-4) covers {silo['sheared_area_share']:.2f} of the half silo; of it "
                  f"{silo['ill_posed_share_low_I']:.3f} is ill-posed at I below the well-posed "
                  f"range and {silo['ill_posed_share_high_I']:.4f} above it (at the orifice), "
                  "by cell averages of the fields.", "",
                  f"![silo]({fig['silo_fields']})", ""]
    return "\n".join(lines)
