"""Work-precision benchmark on the fully developed chute (issue 4), outside the test run.

    python -m studies.work_precision [--out docs/benchmarks] [--quick]
                                              [--no-baselines | --baselines-only]
                                              [--starts ...] [--methods ...] [--time-cap S]

* Newton grid: ``granflow run``'s pipeline (``solver.simulate.run_case``) on
  cases/chute_fully_developed.yaml over mesh size x wall refinement x element x final
  regularisation (``GRID``). Per run: velocity L2 and pressure errors against the exact
  1D solution (summary.json ``chute_vs_1d``), run and Newton wall times, Newton
  iterations, dofs, peak memory (``ru_maxrss`` of a subprocess per run). Writes
  ``work_precision.csv`` and ``work_precision.png`` (log-log error vs the Newton solve's
  wall time and vs the whole run's, each with its Pareto front marked) and prints the
  fronts. The run's time carries ~1.5 s of mesh, forms and output at every size, so
  its front is the noisier one on a loaded machine.
* Baselines (``studies.baselines``) on the default case, in one subprocess after its
  Newton run: Picard and pseudo-time stepping (``BASELINES``), each at the case's final
  regularisation (or walked to it) from the same initial states as Newton (the
  pipeline's guess, the interpolated exact 1D solution, a jammed plug:
  ``baseline_rows``), stopped when the velocity on the mid section is within
  ``TOLERANCE`` x (Newton's error) of Newton's, so that its error against the 1D
  solution equals Newton's to 10 %, or at the time cap. Writes ``baselines.csv`` with
  time(baseline) / time(fastest Newton from that start).

Times are wall times on a shared machine: each row carries the load average at its start.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CASE = ROOT / "cases" / "chute_fully_developed.yaml"
GRID = {"cell_size": (2e-3, 1e-3, 5e-4), "wall_refinement": (1, 4),
        "element": ("taylor_hood", "p1p1"), "shear_rate_eps": (1e-4, 1e-6)}
QUICK_GRID = {"cell_size": (2e-3,), "wall_refinement": (1,), "element": ("taylor_hood", "p1p1"),
              "shear_rate_eps": (1e-3,)}
SLIP_EPS_RATIO = 10.0          # slip_eps / shear_rate_eps, as in the case defaults (1e-5 / 1e-6)
TOLERANCE = 0.1                # baselines stop within 0.1 x Newton's error of Newton's velocity
PROFILE_POINTS = 401
BASELINES = {"picard": {}, "picard_continuation": {"walk": True},
             "pseudo_time_ser": {"cfl": 1.0, "max_growth": 2.0},
             "pseudo_time_cfl": {"cfl": 1.0, "max_growth": 1.0},
             "pseudo_time_ac": {"cfl": 1.0, "max_growth": 2.0, "sound_speed": 1.0},
             "pseudo_time_ac_continuation": {"cfl": 1.0, "max_growth": 2.0, "sound_speed": 1.0,
                                             "walk": True}}
"""Baseline variants: ``walk`` = the eps continuation inside the iteration
(``studies.baselines.EpsWalk``, from the case's continuation start), ``sound_speed`` = the
artificial compressibility of pseudo time, in units of sqrt(|g| d); ``max_growth`` = 1 (the
``pseudo_time_cfl`` march) keeps the CFL-like first step dt = h_min / max|u| throughout,
a march in (pseudo) time without SER's acceleration. The walks run from
the plug only: the other starts are already close to the solution at the final eps."""
STARTS = ("guess", "exact", "plug")
CSV_COLUMNS = ("element", "cell_size", "wall_cell_size", "shear_rate_eps", "slip_eps", "status",
               "dofs", "newton_iterations", "velocity_l2_relative_error",
               "pressure_relative_error", "slip_velocity_error", "solve_time_s", "wall_time_s",
               "peak_memory_mb", "load_average", "pareto_solve_time", "pareto_wall_time")
BASELINE_COLUMNS = ("start", "method", "reached", "linear_solves", "solve_time_s",
                    "time_ratio_to_newton",
                    "velocity_l2_relative_error", "distance_to_newton", "target_distance",
                    "time_cap_s", "message", "dofs", "load_average")


def configure(config: dict[str, Any], name: str):
    """The default chute case with one grid point's mesh, element and regularisation."""
    from solver.case import Case, load_case

    data = load_case(DEFAULT_CASE).model_dump(mode="json")
    data["name"] = name
    data["mesh"]["cell_size"] = config["cell_size"]
    data["mesh"]["wall_cell_size"] = config["cell_size"] / config["wall_refinement"]
    data["solver"]["element"] = config["element"]
    data["solver"]["regularization"]["shear_rate_eps"] = config["shear_rate_eps"]
    data["solver"]["regularization"]["slip_eps"] = SLIP_EPS_RATIO * config["shear_rate_eps"]
    b, y = 0.5 * data["geometry"]["width"], 0.5 * data["geometry"]["length"]
    data["output"] = {"vtk": False, "profiles": [
        {"name": "mid", "start": [0.0, y], "end": [b, y], "points": PROFILE_POINTS}]}
    return Case.model_validate(data)


def _peak_memory_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # kB on Linux


def newton_row(config: dict[str, Any], out: Path) -> dict[str, Any]:
    """One Newton run of the grid (in this process)."""
    from solver.simulate import SolveFailed, run_case

    case = configure(config, "work_precision")
    row = {"element": config["element"], "cell_size": case.mesh.cell_size,
           "wall_cell_size": case.mesh.wall_cell_size,
           "shear_rate_eps": case.solver.regularization.shear_rate_eps,
           "slip_eps": case.solver.regularization.slip_eps, "load_average": os.getloadavg()[0]}
    try:
        summary = run_case(case, out)
    except SolveFailed as err:
        summary = err.summary
    row.update(status=summary["status"], dofs=summary.get("dofs"),
               newton_iterations=summary.get("newton_iterations"),
               solve_time_s=summary.get("newton", {}).get("solve_time_s"),
               wall_time_s=summary.get("wall_time_s"))
    if summary["status"] == "converged":
        check = summary["chute_vs_1d"]
        row.update({key: check[key] for key in ("velocity_l2_relative_error",
                                                "pressure_relative_error", "slip_velocity_error")})
    row["peak_memory_mb"] = _peak_memory_mb()
    return row


def plug_state(forms, ref) -> None:
    """A start that knows no profile: a jammed plug (phi_max) at the speed that carries the
    flow rate, under the 1D pressure."""
    phi_max = ref.rheology.phi_max          # the jammed plug's solid fraction
    speed = ref.mass_flow_rate / (ref.grain_density * phi_max * 2 * ref.half_width)
    forms.velocity.interpolate(
        lambda x: np.vstack([np.zeros_like(x[0]), np.full_like(x[0], -speed)]))
    forms.pressure.x.array[:] = ref.pressure
    if forms.multiplier is not None:
        forms.multiplier.x.array[:] = ref.pressure


def exact_state(forms, ref) -> None:
    """The exact (eps = 0) 1D solution, interpolated: no plug creep, the 1D pressure."""
    b = ref.half_width
    forms.velocity.interpolate(lambda x: np.vstack(
        [np.zeros_like(x[0]), -ref.velocity(np.minimum(np.abs(x[0]), b))]))
    forms.pressure.x.array[:] = ref.pressure
    if forms.multiplier is not None:
        forms.multiplier.x.array[:] = ref.pressure


def baseline_rows(config: dict[str, Any], out: Path, time_cap_s: float) -> list[dict[str, Any]]:
    """Newton and the baselines on ``config`` from three initial states (in this process).

    ``guess``: the run pipeline's initial guess (``solver.guess.initial_guess``); Newton's
    reference solution is the pipeline's run (``run_case``, converged to its tolerances),
    and Newton is timed again through the baselines' loop under their stop test (equal
    error). ``exact``: ``exact_state``; Newton is the pipeline's continuation
    (``solver.newton``, converged to its tolerances) with the start as its eps = 0 anchor
    (``initial_state_is_limit``, as the pipeline did before the regularised guess), and
    plain Newton at the final eps under the stop test. ``plug``: ``plug_state``; Newton is
    the pipeline's continuation from there. Each start's ratios are to its fastest Newton
    row that got there.
    """
    import solver.environment  # noqa: F401

    from mpi4py import MPI

    from solver.fields import sample
    from solver.guess import initial_guess
    from solver.newton import ContinuationSolver, EpsSchedule
    from solver.output import read_profile
    from solver.quantities import chute_check
    from solver.runs import chute_reference
    from solver.scenes import build_scene
    from solver.simulate import build_forms, run_case
    from solver.snes import NewtonOptions
    from studies import baselines

    comm = MPI.COMM_WORLD
    case = configure(config, "baselines")
    summary = run_case(case, out)
    newton_error = summary["chute_vs_1d"]["velocity_l2_relative_error"]
    profile = read_profile(out / "profile_mid.csv")
    x = profile["x"]
    points = np.column_stack([x, profile["y"]])
    ref = chute_reference(case)
    speed_norm = float(np.sqrt(np.trapezoid(ref.velocity(x) ** 2, x)))
    target = TOLERANCE * newton_error
    scene = build_scene(case, comm, ref)
    regularization = case.solver.regularization
    rows = []

    def add(start: str, method: str, reached: bool, solves: int, seconds: float, forms,
            measure: float, message: str, load: float, cap: float = math.nan) -> None:
        rows.append({"start": start, "method": method, "reached": reached, "linear_solves": solves,
                     "solve_time_s": seconds,
                     "velocity_l2_relative_error":
                         chute_check(case, ref, forms)["velocity_l2_relative_error"],
                     "distance_to_newton": measure, "target_distance": target,
                     "time_cap_s": cap, "message": message, "dofs": forms.dofs,
                     "load_average": load})

    def fresh(start: str):
        forms = build_forms(case, scene)
        if start == "guess":
            initial_guess(case, scene, forms, ref)
        else:
            (exact_state if start == "exact" else plug_state)(forms, ref)
        return forms

    rows.append({"start": "guess", "method": "newton_pipeline", "reached": True,
                 "linear_solves": summary["newton_iterations"],
                 "solve_time_s": summary["newton"]["solve_time_s"],
                 "velocity_l2_relative_error": newton_error, "distance_to_newton": 0.0,
                 "target_distance": target, "time_cap_s": math.nan,
                 "message": summary["newton"]["message"], "dofs": summary["dofs"],
                 "load_average": os.getloadavg()[0]})
    walk = case.solver.continuation
    for start in config.get("starts", STARTS):
        if start != "guess":
            load, forms = os.getloadavg()[0], fresh(start)
            with ContinuationSolver(forms, NewtonOptions.from_solver(case.solver),
                                    EpsSchedule.from_solver(case.solver)) as solver:
                result = solver.solve(initial_state_is_limit=start == "exact")
            u = sample([forms.velocity], points, comm)[0][:, 1]
            distance = float(np.sqrt(np.trapezoid((u - profile["u_y"]) ** 2, x))) / speed_norm
            add(start, "newton_continuation", result.converged, result.total_iterations,
                result.wall_time_s, forms, distance, result.message, load)
        methods = {"newton": (baselines.newton, {})} if start != "plug" else {}
        methods.update({name: (baselines.picard if name.startswith("picard")
                               else baselines.pseudo_time, options)
                        for name, options in BASELINES.items()
                        if (start == "plug" or not options.get("walk"))
                        and name in config.get("methods", BASELINES)})
        for method, (solve, options) in methods.items():
            load, forms = os.getloadavg()[0], fresh(start)
            forms.set_regularization(regularization.shear_rate_eps, regularization.slip_eps)

            def stop() -> tuple[bool, float]:
                u = sample([forms.velocity], points, comm)[0][:, 1]
                distance = float(np.sqrt(np.trapezoid((u - profile["u_y"]) ** 2, x))) / speed_norm
                return distance <= target, distance

            if options.get("walk"):
                options = {**options, "walk": baselines.EpsWalk(
                    (walk.start, walk.start), (regularization.shear_rate_eps,
                                               regularization.slip_eps), walk.step_decades)}
            result = solve(forms, stop, NewtonOptions.from_solver(case.solver),
                           time_cap_s=time_cap_s, **options)
            add(start, method, result.reached, result.iterations, result.solve_time_s, forms,
                result.measure, result.message, load, time_cap_s)
    for row in rows:     # to the fastest Newton that got there from the same start
        newton_row = min((r for r in rows if r["start"] == row["start"] and r["reached"]
                          and r["method"].startswith("newton")),
                         key=lambda r: r["solve_time_s"])
        row["time_ratio_to_newton"] = row["solve_time_s"] / newton_row["solve_time_s"]
    return rows


def pareto_front(rows: list[dict[str, Any]], time_key: str) -> list[int]:
    """Indices of the converged rows that no other row beats in both time and error."""
    done = [i for i, r in enumerate(rows) if r["status"] == "converged"]
    done.sort(key=lambda i: (rows[i][time_key], rows[i]["velocity_l2_relative_error"]))
    front, best = [], math.inf
    for i in done:
        if rows[i]["velocity_l2_relative_error"] < best:
            front.append(i)
            best = rows[i]["velocity_l2_relative_error"]
    return front


def label(row: dict[str, Any]) -> str:
    element = "P2/P1" if row["element"] == "taylor_hood" else "P1/P1"
    return (f"{element} h={row['cell_size']:.0e} h_w={row['wall_cell_size']:.2g} "
            f"eps={row['shear_rate_eps']:.0e}")


TIMES = {"solve_time_s": "Newton solve wall time [s] (assembly + LU, the guess's Newton)",
         "wall_time_s": "run wall time [s] (mesh + forms + guess + Newton + checks + output)"}


def plot(rows: list[dict[str, Any]], fronts: dict[str, list[int]], path: Path) -> None:
    """Log-log error vs each time of ``TIMES``: one marker per element, one colour per eps,
    filled when the wall is refined; the Pareto front joined and labelled."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(1, 2, figsize=(14, 6), sharey=True)
    markers = {"taylor_hood": ("o", "P2/P1"), "p1p1": ("s", "P1/P1")}
    epsilons = sorted({r["shear_rate_eps"] for r in rows})
    colours = dict(zip(epsilons, plt.cm.viridis(np.linspace(0.1, 0.8, len(epsilons)))))
    done = [r for r in rows if r["status"] == "converged"]
    for ax, (key, text) in zip(axes, TIMES.items()):
        for (element, eps), group in itertools.groupby(
                sorted(done, key=lambda r: (r["element"], r["shear_rate_eps"])),
                key=lambda r: (r["element"], r["shear_rate_eps"])):
            group = list(group)
            marker, name = markers[element]
            for refined in (False, True):
                pts = [r for r in group if (r["wall_cell_size"] < r["cell_size"]) == refined]
                if pts:
                    ax.scatter([r[key] for r in pts],
                               [r["velocity_l2_relative_error"] for r in pts],
                               marker=marker, s=45, edgecolors=colours[eps],
                               facecolors=colours[eps] if refined else "none",
                               label=f"{name}, eps={eps:.0e}, "
                                     f"{'wall-refined' if refined else 'uniform'}")
        ordered = [rows[i] for i in fronts[key]]
        ax.plot([r[key] for r in ordered], [r["velocity_l2_relative_error"] for r in ordered],
                "k--", lw=1, label="Pareto front")
        for r in ordered:
            ax.annotate(label(r), (r[key], r["velocity_l2_relative_error"]), fontsize=6,
                        xytext=(4, 4), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel(text)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("velocity L2 error vs exact 1D solution (relative)")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle("Work-precision, fully developed chute W = 50 d, delta = 25 deg, "
                 "Mdot = 20 kg/(m s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _child(kind: str, config: dict[str, Any], time_cap_s: float) -> Any:
    """Run one job in a fresh interpreter (clean peak memory); its JSON is the last line."""
    command = [sys.executable, "-m", "studies.work_precision", "--child", kind,
               json.dumps(config), "--time-cap", str(time_cap_s)]
    env = {**os.environ, "OMP_NUM_THREADS": "1",
           "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{kind} {config} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _write_csv(path: Path, rows: list[dict[str, Any]], columns: tuple[str, ...]) -> None:
    with path.open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def run(out: Path, grid: dict[str, tuple], baseline_config: dict[str, Any] | None,
        time_cap_s: float, warm_up: bool = True, say=print) -> dict[str, Any]:
    """The whole benchmark: grid (one subprocess per point), then the baselines.
    ``warm_up``: first one untimed run per element, so that no timed run compiles forms."""
    out.mkdir(parents=True, exist_ok=True)
    result = {"rows": [], "fronts": {}, "baselines": []}
    if grid:
        result.update(_grid(out, grid, time_cap_s, warm_up, say))
    if baseline_config is not None:
        result["baselines"] = _child("baselines", baseline_config, time_cap_s)
        _write_csv(out / "baselines.csv", result["baselines"], BASELINE_COLUMNS)
        for row in result["baselines"]:
            say(f"{row['start']} {row['method']}: {row['linear_solves']} linear solves, "
                f"{row['solve_time_s']:.1f} s, ratio {row['time_ratio_to_newton']:.2f}, "
                f"error {row['velocity_l2_relative_error']:.2g}, {row['message']}, "
                f"load {row['load_average']:.1f}")
    return result


def _grid(out: Path, grid: dict[str, tuple], time_cap_s: float, warm_up: bool, say
          ) -> dict[str, Any]:
    """The Newton grid: one subprocess per point; writes the CSV and the plot."""
    configs = [dict(zip(grid, values)) for values in itertools.product(*grid.values())]
    for element in grid["element"] if warm_up else ():
        _child("newton", {**configs[0], "element": element}, time_cap_s)
    rows = []
    for config in configs:
        row = _child("newton", config, time_cap_s)
        rows.append(row)
        say(f"{label(row)}: {row['status']}, {row['dofs']} dofs, "
            f"{row.get('velocity_l2_relative_error', math.nan):.3g} error, "
            f"{row['wall_time_s']:.1f} s, load {row['load_average']:.1f}")
    fronts = {key: pareto_front(rows, key) for key in TIMES}
    for i, row in enumerate(rows):
        row["pareto_solve_time"] = i in fronts["solve_time_s"]
        row["pareto_wall_time"] = i in fronts["wall_time_s"]
    _write_csv(out / "work_precision.csv", rows, CSV_COLUMNS)
    plot(rows, fronts, out / "work_precision.png")
    for key in TIMES:
        say(f"Pareto front in {key} (fastest first):")
        for i in fronts[key]:
            say(f"  {label(rows[i])}: error {rows[i]['velocity_l2_relative_error']:.3g}, "
                f"{rows[i][key]:.2f} s")
    return {"rows": rows, "fronts": fronts}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "benchmarks"))
    parser.add_argument("--quick", action="store_true", help="tiny grid (smoke test)")
    parser.add_argument("--no-baselines", action="store_true")
    parser.add_argument("--baselines-only", action="store_true",
                        help="only the baselines (no Newton grid; leaves work_precision.* alone)")
    parser.add_argument("--time-cap", type=float, default=120.0,
                        help="wall-time cap of each baseline [s]")
    parser.add_argument("--starts", nargs="+", choices=STARTS, default=list(STARTS),
                        help="baselines: initial states (Newton from each is always run)")
    parser.add_argument("--methods", nargs="+", choices=list(BASELINES), default=list(BASELINES),
                        help="baselines: which of BASELINES")
    parser.add_argument("--child", nargs=2, metavar=("KIND", "CONFIG"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        kind, config = args.child[0], json.loads(args.child[1])
        with tempfile.TemporaryDirectory() as tmp:
            result = (newton_row(config, Path(tmp)) if kind == "newton"
                      else baseline_rows(config, Path(tmp), args.time_cap))
        print(json.dumps(result))
        return 0
    grid = {} if args.baselines_only else QUICK_GRID if args.quick else GRID
    baseline = None if args.no_baselines else {
        "cell_size": 1e-3, "wall_refinement": 4, "element": "taylor_hood", "shear_rate_eps": 1e-6,
        "starts": args.starts, "methods": args.methods}
    start = time.perf_counter()
    run(Path(args.out), grid, baseline, args.time_cap, warm_up=not args.quick)
    print(f"benchmark done in {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
