"""Nothing lost, nothing hung: failed reruns, NaN fields, signals and faults, on 1 and 2 ranks.

Runs on coarse meshes; a run that must still be solving when it is signalled is the
committed silo (it walks ~20 continuation stages, about a minute), stopped seconds in.
The ``mpirun -n 2`` tests start mpirun themselves (serial tests).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from solver.case import load_case

from granflow_cli import MPIRUN, ROOT, command, granflow

CHUTE = ROOT / "cases" / "chute_fully_developed.yaml"
SILO = ROOT / "cases" / "silo_flat.yaml"


def write_case(tmp_path: Path, base: Path = CHUTE, **sections: dict) -> Path:
    """``base`` with sections replaced or updated (mesh, solver, output, ...)."""
    data = yaml.safe_load(base.read_text())
    for key, value in sections.items():
        data[key] = {**data.get(key, {}), **value} if isinstance(value, dict) else value
    path = tmp_path / f"case_{len(list(tmp_path.glob('case_*.yaml')))}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


COARSE = {"cell_size": 2.5e-3, "wall_cell_size": 5e-4}


def messages(result: subprocess.CompletedProcess | str) -> list[str]:
    text = result if isinstance(result, str) else result.stderr
    return [line for line in text.splitlines() if line.strip()]


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def fake_converged(folder: Path) -> dict[str, bytes]:
    """A folder holding earlier converged results (the files a run writes)."""
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"status": "converged"}))
    (folder / "profile_mid.csv").write_text("x,y\n0,0\n")
    return snapshot(folder)


# --- a failed rerun keeps what the user had ---------------------------------------------

def test_failed_rerun_keeps_converged_results(tmp_path: Path):
    out = tmp_path / "out"
    first = granflow("run", str(write_case(tmp_path, mesh=COARSE)), "--out", str(out))
    assert first.returncode == 0, first.stderr[-2000:]
    before = snapshot(out)
    assert {"summary.json", "solution.pvd", "fields.png", "profile_mid.csv"} <= before.keys()
    failing = write_case(tmp_path, mesh=COARSE, solver={"time_limit_s": 1e-3})
    second = granflow("run", str(failing), "--out", str(out))
    assert second.returncode == 3 and "Traceback" not in second.stderr
    assert f"-> {out / 'failed' / 'summary.json'}" in second.stderr
    assert snapshot(out) == before                     # every earlier file, byte for byte
    failed = json.loads((out / "failed" / "summary.json").read_text())
    assert failed["status"] == "failed" and "time limit" in failed["reason"]
    assert not (out / ".partial").exists()


def test_nan_field_writes_failed_summary(tmp_path: Path, monkeypatch):
    """A field that is NaN at the output stage: exit 3's summary, no result files."""
    import solver.simulate as simulate
    from solver.simulate import SolveFailed, run_case

    interpolate = simulate.interpolate

    def viscosity_nan(expression, space, name):
        field = interpolate(expression, space, name)
        if name == "viscosity":
            field.x.array[0] = np.nan
        return field

    monkeypatch.setattr(simulate, "interpolate", viscosity_nan)
    with pytest.raises(SolveFailed, match="field viscosity holds NaN or Inf"):
        run_case(load_case(write_case(tmp_path, mesh=COARSE)), tmp_path / "out")
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "failed" and "viscosity" in summary["reason"]
    assert summary["newton_iterations"] > 0 and summary["parameters"]["name"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["newton_log.csv",
                                                                    "summary.json"]


# --- signals ------------------------------------------------------------------------------

def start_solving(case: Path, out: Path, ranks: int = 1) -> tuple[subprocess.Popen, list[str]]:
    """A run of ``case`` that has started its Newton walk (its first stage is reported)."""
    process = subprocess.Popen(command("run", str(case), "--out", str(out), ranks=ranks),
                               stderr=subprocess.PIPE, text=True, cwd=ROOT)
    lines: list[str] = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = process.stderr.readline()
        lines.append(line)
        if "stage" in line and "eps_hat" in line:
            return process, lines
        assert line, "".join(lines)
    raise AssertionError("the run did not start its walk: " + "".join(lines))


def silo_case(tmp_path: Path) -> Path:
    return write_case(tmp_path, SILO, output={"pictures": False})


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["SIGINT", "SIGTERM"])
def test_signal_ends_run_cleanly(tmp_path: Path, signum: int, code: int):
    out = tmp_path / "out"
    before = fake_converged(out)
    process, lines = start_solving(silo_case(tmp_path), out)
    sent = time.monotonic()
    process.send_signal(signum)
    _, rest = process.communicate(timeout=60)
    assert process.returncode == code and time.monotonic() - sent < 15
    last = messages(rest)[-1]
    assert last.startswith(f"interrupted by {signal.Signals(signum).name}: the run stopped")
    assert f"earlier results in {out} are kept" in last and "Traceback" not in rest
    assert snapshot(out) == before and sorted(p.name for p in out.iterdir()) == sorted(before)


def test_sigkill_leaves_no_converged_summary(tmp_path: Path):
    out = tmp_path / "out"
    process, _ = start_solving(silo_case(tmp_path), out)
    process.kill()
    process.communicate(timeout=30)
    assert not (out / "summary.json").exists() and (out / ".partial").is_dir()


# --- under mpirun -n 2 ------------------------------------------------------------------

def test_mpi_invalid_case_one_message(tmp_path: Path):
    path = tmp_path / "inf.yaml"
    path.write_text(CHUTE.read_text().replace("mass_flow_rate: 20.0", "mass_flow_rate: .inf"))
    result = granflow("run", str(path), ranks=2)
    assert result.returncode == 2
    assert messages(result) == [f"error {path}: flow.mass_flow_rate: Input should be a finite "
                                "number (got inf)"]


def test_mpi_unwritable_output(tmp_path: Path):
    (tmp_path / "file").write_text("")
    result = granflow("run", str(CHUTE), "--out", str(tmp_path / "file" / "out"), ranks=2)
    assert result.returncode == 2 and len(messages(result)) == 1
    assert "--out: cannot create the output folder" in result.stderr


def test_mpi_newton_failure(tmp_path: Path):
    """One Newton iteration per stage at the final eps: exit 3 on both ranks, one summary."""
    case = write_case(tmp_path, mesh=COARSE, solver={
        "newton": {"max_iterations": 1}, "continuation": {"start": 1e-6, "max_stages": 2}})
    result = granflow("run", str(case), "--out", str(tmp_path / "out"), ranks=2)
    assert result.returncode == 3 and "Traceback" not in result.stderr
    assert sum(line.startswith("failed ") for line in messages(result)) == 1
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["ranks"] == 2


def test_mpi_sigterm(tmp_path: Path):
    out = tmp_path / "out"
    process, _ = start_solving(silo_case(tmp_path), out, ranks=2)
    sent = time.monotonic()
    process.send_signal(signal.SIGTERM)               # mpirun forwards it to both ranks
    _, rest = process.communicate(timeout=60)
    assert process.returncode == 143 and time.monotonic() - sent < 15
    assert sum(line.startswith("interrupted by SIGTERM") for line in messages(rest)) == 1
    assert not out.exists()          # the run made the folder and leaves nothing in it


ONE_RANK_FAULT = """
import sys
import solver.environment
from mpi4py import MPI
from solver.faults import Outcome, run_command

comm = MPI.COMM_WORLD

def command():
    if comm.rank == 1:
        raise RuntimeError("broken on rank 1")
    comm.Barrier()          # rank 0 waits inside a collective that never completes
    return Outcome(0, "done")

sys.exit(run_command(comm, command, "fault", {}, lambda text: print(text, file=sys.stderr),
                     at_safe_points=True))
"""


def test_mpi_exception_on_one_rank_ends_all(tmp_path: Path):
    start = time.monotonic()
    result = subprocess.run([MPIRUN, "-n", "2", sys.executable, "-c", ONE_RANK_FAULT],
                            capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 1 and time.monotonic() - start < 60
    assert sum("internal error fault: RuntimeError: broken on rank 1" in line
               for line in messages(result)) == 1


# --- the signal handling itself -----------------------------------------------------------

def test_stop_at_safe_points_and_watchdog(monkeypatch):
    """A run records the signal and stops at its next safe point; without one it is
    aborted GRACE_S later; a critical block is never cut short."""
    import os

    from solver import interrupts

    monkeypatch.setattr(interrupts, "GRACE_S", 0.2)
    fired: list[int] = []
    with interrupts.stop_signals(immediate=False, on_timeout=fired.append):
        interrupts.safe_point()
        os.kill(os.getpid(), signal.SIGTERM)
        deadline = time.monotonic() + 10.0               # the watchdog fires GRACE_S later,
        while not fired and time.monotonic() < deadline:  # later on a loaded machine
            time.sleep(0.05)                             # no exception: only recorded
        assert fired == [signal.SIGTERM] and interrupts.received() == signal.SIGTERM
        with pytest.raises(interrupts.Interrupted):
            interrupts.safe_point()
    reached = []
    found = signal.getsignal(signal.SIGINT)      # SIG_IGN where the shell started us in the
    with interrupts.stop_signals(immediate=True, on_timeout=None):   # background
        with pytest.raises(interrupts.Interrupted):
            with interrupts.critical():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.1)
                reached.append(True)                     # the block went on to its end
    assert reached == [True] and signal.getsignal(signal.SIGINT) is found
