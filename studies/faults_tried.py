"""Every bad input and fault of issue 13, tried through the command line; writes the table
of docs/reliability.md (exit code, the exact message, what the output folder holds).

    OMP_NUM_THREADS=1 python -m studies.faults_tried [--out docs/reliability.md]

Each scenario runs ``granflow`` in a child process (under ``mpirun -n 2`` where it says
so) in a fresh temporary folder, whose path the table shows as ``<tmp>``; a scenario
with a signal waits until the run reports its first continuation stage, then sends it.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
CHUTE = ROOT / "cases" / "chute_fully_developed.yaml"
SILO = ROOT / "cases" / "silo_flat.yaml"
MPIRUN = str(Path(sys.executable).parent / "mpirun")
COARSE = {"cell_size": 2.5e-3, "wall_cell_size": 5e-4}


@dataclass(frozen=True)
class Scenario:
    """What is tried: ``prepare(tmp)`` writes the files and returns the command's
    arguments; ``stop`` is a signal sent once the run solves (None: run to the end)."""

    what: str
    prepare: Callable[[Path], list[str]]
    ranks: int = 1
    stop: int | None = None


def case(tmp: Path, base: Path = CHUTE, name: str = "case.yaml", **sections: dict) -> Path:
    """``base`` with some sections updated, written to ``tmp / name``."""
    data = yaml.safe_load(base.read_text())
    for key, value in sections.items():
        data[key] = {**data.get(key, {}), **value} if isinstance(value, dict) else value
    path = tmp / name
    path.write_text(yaml.safe_dump(data))
    return path


def text_case(tmp: Path, old: str, new: str) -> Path:
    path = tmp / "case.yaml"
    path.write_text(CHUTE.read_text().replace(old, new))
    return path


def run(path: Path, tmp: Path) -> list[str]:
    return ["run", str(path), "--out", str(tmp / "out")]


def msh_case(tmp: Path, file_text: str | None, boundaries: dict) -> Path:
    """A .msh case: ``file_text`` as the file, or a real chute mesh if None."""
    if file_text is None:
        import solver.environment  # noqa: F401

        from mpi4py import MPI

        import meshes
        meshes.chute(MPI.COMM_SELF, 0.05, 0.02, 2.5e-3, 2.5e-3, True, msh_path=tmp / "m.msh")
    else:
        (tmp / "m.msh").write_text(file_text)
    data = yaml.safe_load(CHUTE.read_text())
    data.pop("flow")
    data["geometry"] = {"kind": "msh", "file": "m.msh", "boundaries": boundaries}
    (tmp / "case.yaml").write_text(yaml.safe_dump(data))
    return tmp / "case.yaml"


def earlier_results(tmp: Path) -> Path:
    """A converged coarse run in <tmp>/out; returns the case of a failing rerun."""
    subprocess.run([sys.executable, "-m", "solver.cli", "run",
                    str(case(tmp, name="first.yaml", mesh=COARSE)), "--out", str(tmp / "out")],
                   capture_output=True, check=True, cwd=ROOT)
    return case(tmp, mesh=COARSE, solver={"time_limit_s": 1e-3})


def blocked(tmp: Path) -> Path:
    (tmp / "file").write_text("")
    return tmp / "file" / "out"


SCENARIOS = [
    Scenario("`flow.mass_flow_rate: .inf` (validate)",
             lambda t: ["validate", str(text_case(t, "rate: 20.0", "rate: .inf"))]),
    Scenario("`flow.mass_flow_rate: .inf` (run, 2 ranks)",
             lambda t: run(text_case(t, "rate: 20.0", "rate: .inf"), t), 2),
    Scenario("`gravity: [.nan, -9.81]`",
             lambda t: ["validate", str(text_case(t, "[0.0, -9.81]", "[.nan, -9.81]"))]),
    Scenario("`solver.petsc_options: {ksp_rtol: .inf}`",
             lambda t: ["validate", str(case(t, solver={"petsc_options": {
                 "ksp_rtol": float("inf")}}))]),
    Scenario("`solver.newton.max_iterations: 1.0e+308`",
             lambda t: ["validate", str(case(t, solver={"newton": {"max_iterations": 1e308}}))]),
    Scenario("profile point `[.inf, 0.01]`",
             lambda t: ["validate", str(text_case(t, "end: [0.025, 0.01]", "end: [.inf, 0.01]"))]),
    Scenario("custom rheology `F: phit + mu_2/0`",
             lambda t: ["validate", str(case(t, material={"rheology": {
                 "model": "custom", "F": "phit + mu_2/0", "G": "mu_s"}}))]),
    Scenario("`mesh.cell_size` and `wall_cell_size` 1e-7 m (run)",
             lambda t: run(case(t, mesh={"cell_size": 1e-7, "wall_cell_size": 1e-7}), t)),
    Scenario("`mesh.wall_cell_size: 1.0e-9` (run, 2 ranks)",
             lambda t: run(case(t, mesh={"wall_cell_size": 1e-9}), t), 2),
    Scenario("`.msh` file gmsh cannot read (run)",
             lambda t: run(msh_case(t, "not a mesh\n", {"wall": ["wall"]}), t)),
    Scenario("`.msh` file gmsh cannot read (run, 2 ranks)",
             lambda t: run(msh_case(t, "not a mesh\n", {"wall": ["wall"]}), t), 2),
    Scenario("`.msh` boundaries naming a group the file lacks",
             lambda t: run(msh_case(t, None, {"wall": ["walls"]}), t)),
    Scenario("`--out` below an existing file",
             lambda t: ["run", str(CHUTE), "--out", str(blocked(t))]),
    Scenario("`--out` below an existing file (2 ranks)",
             lambda t: ["run", str(CHUTE), "--out", str(blocked(t))], 2),
    Scenario("`output.dir` below an existing file",
             lambda t: ["run", str(case(t, output={"dir": str(blocked(t))}))]),
    Scenario("`granflow plot` of a folder without solution.pvd", lambda t: ["plot", str(t)]),
    Scenario("Newton fails (`newton.max_iterations: 1` at the final eps)",
             lambda t: run(case(t, mesh=COARSE, solver={"newton": {"max_iterations": 1},
                                "continuation": {"start": 1e-6, "max_stages": 2}}), t)),
    Scenario("Newton fails (same, 2 ranks)",
             lambda t: run(case(t, mesh=COARSE, solver={"newton": {"max_iterations": 1},
                                "continuation": {"start": 1e-6, "max_stages": 2}}), t), 2),
    Scenario("converged run, then a rerun into the same folder that fails (time limit)",
             lambda t: run(earlier_results(t), t)),
    Scenario("SIGINT during the solve", lambda t: run(case(t, SILO), t), stop=signal.SIGINT),
    Scenario("SIGTERM during the solve", lambda t: run(case(t, SILO), t), stop=signal.SIGTERM),
    Scenario("SIGTERM to mpirun during the solve (2 ranks)",
             lambda t: run(case(t, SILO), t), 2, signal.SIGTERM),
    Scenario("SIGINT to mpirun during the solve (2 ranks)",
             lambda t: run(case(t, SILO), t), 2, signal.SIGINT),
    Scenario("SIGKILL during the solve", lambda t: run(case(t, SILO), t), stop=signal.SIGKILL),
]


def execute(scenario: Scenario, tmp: Path) -> tuple[int, str, float]:
    """Exit code, stderr (then stdout: mpirun's own lines) and seconds (from the signal,
    if any, else from the start)."""
    argv = scenario.prepare(tmp)
    command = [sys.executable, "-m", "solver.cli", *argv]
    if scenario.ranks > 1:
        command = [MPIRUN, "-n", str(scenario.ranks), *command]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, cwd=ROOT)
    start, lines = time.monotonic(), []
    if scenario.stop is not None:
        while not ("stage" in (line := process.stderr.readline()) and "eps_hat" in line):
            lines.append(line)
            if not line:
                break
        start = time.monotonic()
        process.send_signal(scenario.stop)
    out, rest = process.communicate(timeout=300)
    return process.returncode, "".join(lines) + rest + out, time.monotonic() - start


MESSAGE_STARTS = ("error ", "failed ", "converged ", "interrupted ", "internal ", "warning ",
                  "rank ", "Abort(", "[mpiexec@", "<tmp>")


def messages(stderr: str, tmp: Path) -> list[str]:
    """The command's own lines (not the progress of the run): its messages, the diagnosis
    under a failure, mpirun's and MPI_Abort's lines."""
    lines = [line.replace(str(tmp), "<tmp>").replace(f"{ROOT}/", "")
             for line in stderr.splitlines()]
    kept = []
    for index, line in enumerate(lines):
        diagnosis = index and lines[index - 1].startswith("failed ") and line.startswith("  ")
        if line.startswith(MESSAGE_STARTS) or diagnosis:
            kept.append(line.strip())
    return kept or ["(none)"]


def folder(tmp: Path) -> str:
    out = tmp / "out"
    if not out.exists():
        return "no folder"
    names = sorted(p.name + ("/" if p.is_dir() else "") for p in out.iterdir())
    return ", ".join(names) or "empty"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "reliability.md"))
    args = parser.parse_args(argv)
    rows = ["| input or fault | exit | message (exact, on stderr) | seconds | "
            "`<tmp>/out` afterwards |", "|---|---|---|---|---|"]
    for scenario in SCENARIOS:
        with tempfile.TemporaryDirectory() as name:
            tmp = Path(name)
            code, stderr, seconds = execute(scenario, tmp)
            text = "<br>".join(f"`{line}`".replace("|", "\\|") for line in messages(stderr, tmp))
            rows.append(f"| {scenario.what} | {code} | {text} | {seconds:.1f} | {folder(tmp)} |")
            print(rows[-1], flush=True)
    path = Path(args.out)
    head, marker = path.read_text().split(TABLE_START)[0], TABLE_START
    tail = path.read_text().split(TABLE_END)[1]
    path.write_text(head + marker + "\n" + "\n".join(rows) + "\n" + TABLE_END + tail)
    return 0


TABLE_START = "<!-- faults_tried: start -->"
TABLE_END = "<!-- faults_tried: end -->"

if __name__ == "__main__":
    sys.exit(main())
