"""The output folder: stage, then swap; failures beside the earlier results; nothing lost.

Unit tests of ``solver.output.OutputFolder`` (serial, no solve); the system tests of a
converged run followed by a failing one are in tests/test_reliability.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from solver.case import InvalidInput
from solver.output import NonFiniteResult, OutputFolder


def converged_folder(path: Path) -> dict[str, str]:
    """A folder holding a converged run's results; returns their contents by name."""
    files = {"summary.json": json.dumps({"status": "converged", "value": 1.0}),
             "profile_mid.csv": "x,y\n0,0\n", "solution.pvd": "<pvd/>", "fields.png": "png"}
    path.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (path / name).write_text(text)
    return files


def contents(path: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in path.iterdir() if p.is_file()}


def test_prepare_keeps_earlier_results(tmp_path: Path):
    before = converged_folder(tmp_path)
    folder = OutputFolder(tmp_path)
    folder.prepare()
    folder.path("profile_mid.csv").write_text("new\n")
    # a run killed here (SIGKILL) leaves the earlier results as they were
    assert contents(tmp_path) == before and (tmp_path / ".partial").is_dir()


def test_publish_swaps_all_results(tmp_path: Path):
    converged_folder(tmp_path)
    (tmp_path / "failed").mkdir()
    (tmp_path / "failed" / "summary.json").write_text('{"status": "failed"}')
    folder = OutputFolder(tmp_path)
    folder.prepare()
    folder.path("profile_new.csv").write_text("new\n")
    folder.publish({"status": "converged", "value": 2.0})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["profile_new.csv", "summary.json"]
    assert json.loads((tmp_path / "summary.json").read_text())["value"] == 2.0


def test_failure_written_beside_converged_results(tmp_path: Path):
    before = converged_folder(tmp_path)
    folder = OutputFolder(tmp_path)
    folder.prepare()
    folder.path("profile_mid.csv").write_text("diverged\n")
    folder.path("newton_log.csv").write_text("stage\n")
    where = folder.fail({"status": "failed", "reason": "diverged", "pressure": float("nan")})
    assert where == tmp_path / "failed" / "summary.json"
    assert contents(tmp_path) == before
    assert json.loads(where.read_text().replace("NaN", "null"))["reason"] == "diverged"
    assert (tmp_path / "failed" / "newton_log.csv").exists()
    assert not (tmp_path / ".partial").exists()


def test_failure_without_earlier_results_replaces_stale_files(tmp_path: Path):
    (tmp_path / "profile_mid.csv").write_text("stale result of a killed run\n")
    folder = OutputFolder(tmp_path)
    folder.prepare()
    assert folder.fail({"status": "failed", "reason": "x"}) == tmp_path / "summary.json"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_nan_summary_never_published_as_converged(tmp_path: Path):
    before = converged_folder(tmp_path)
    folder = OutputFolder(tmp_path)
    folder.prepare()
    with pytest.raises(NonFiniteResult, match="pressure"):
        folder.publish({"status": "converged", "pressure": float("nan")})
    assert contents(tmp_path) == before
    failed = json.loads((tmp_path / "failed" / "summary.json").read_text().replace("NaN", "null"))
    assert failed["status"] == "failed" and "pressure" in failed["reason"]


@pytest.mark.parametrize("cut_after", ["moved aside", "staged moved in"])
def test_swap_cut_short_is_undone(tmp_path: Path, cut_after: str):
    """A swap killed half-way (SIGKILL): the next prepare brings the earlier results back."""
    before = converged_folder(tmp_path)
    previous = tmp_path / ".previous"
    previous.mkdir()
    for name in before:
        (tmp_path / name).rename(previous / name)
    if cut_after == "staged moved in":
        (tmp_path / "profile_mid.csv").write_text("new, never published\n")
    OutputFolder(tmp_path).prepare()
    assert contents(tmp_path) == before and not previous.exists()


def test_unfinished_runs_are_discarded(tmp_path: Path):
    OutputFolder.discard_unfinished()        # those the tests above left unfinished
    before = converged_folder(tmp_path)
    folder = OutputFolder(tmp_path)
    folder.prepare()
    folder.path("solution.pvd").write_text("half written")
    assert OutputFolder.discard_unfinished() == [folder]
    assert contents(tmp_path) == before and not (tmp_path / ".partial").exists()
    assert OutputFolder.discard_unfinished() == []


def test_a_new_folder_left_empty_is_removed(tmp_path: Path):
    """A run stopped before it wrote anything leaves no empty folder it made; a folder that
    existed stays."""
    OutputFolder.discard_unfinished()
    new, old = OutputFolder(tmp_path / "new" / "run"), OutputFolder(tmp_path)
    new.prepare()
    old.prepare()
    assert new.directory.is_dir()
    OutputFolder.discard_unfinished()
    assert not new.directory.exists() and (tmp_path / "new").is_dir() and tmp_path.is_dir()


def test_folder_below_a_file_is_invalid_input(tmp_path: Path):
    (tmp_path / "file").write_text("")
    with pytest.raises(InvalidInput, match=r"cannot create the output folder .*file/out: "
                                           r".*file is a file") as err:
        OutputFolder(tmp_path / "file" / "out").prepare()
    assert err.value.case_key == "output.dir"
