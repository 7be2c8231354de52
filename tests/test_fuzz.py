"""Fuzzing the case schema with hypothesis (studies/case_mutations.py): validation answers
"valid" or one line per problem, never a crash; a valid-looking case that a run cannot
handle ends with exit 2 or 3 and a reason. A fixed set of examples (derandomized); the
campaign of thousands is studies/fuzz_cases.py (docs/fuzz/)."""

from __future__ import annotations

import copy
import random
from pathlib import Path
from typing import Any

import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from solver.case import CaseError, load_case
from studies.case_mutations import BASES, CASE_FILES, answer, mutated_case, runnable_case

from granflow_cli import granflow

FIXED = settings(deadline=None, database=None, derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow])


def found(base: str, **edits: Any) -> tuple[str, Any, list[str]]:
    """A crash the campaigns found (docs/fuzz/README.md): ``base`` with dotted keys set."""
    data = copy.deepcopy(BASES[base])
    for key, value in edits.items():
        *parents, last = key.split(".")
        node = data
        for part in parents:
            node = node.setdefault(part, {})
        node[last] = value
    return base, data, [f"{k} = {v!r}" for k, v in edits.items()]


@settings(FIXED, max_examples=400)
@given(mutated_case())
@example(found("chute_developing (all keys)", **{"material.rheology.model": "custom",
                                                 "material.rheology.F": "(phi_min / 0)",
                                                 "material.rheology.G": "(phi_min / 0)"}))
@example(found("chute_fully_developed (all keys)", **{"solver.petsc_options.x": None}))
@example(found("hopper", **{"gravity": [float("inf"), -9.81]}))
def test_validation_never_crashes(example):
    name, data, edits = example
    result = answer(data)
    assert result.acceptable, f"{name} after {edits}: {result.crash}"


@settings(FIXED, max_examples=100)
@given(st.sampled_from(CASE_FILES), st.integers(0, 2**32 - 1))
def test_damaged_yaml_never_crashes(tmp_path_factory, path: Path, seed: int):
    """A committed file with characters deleted, doubled or replaced: a case or CaseError."""
    text, rng = list(path.read_text()), random.Random(seed)
    for _ in range(rng.randint(1, 5)):
        i = rng.randrange(len(text))
        text[i:i + 1] = rng.choice([[], [text[i]] * 2, [rng.choice(":-[]{}#'\"\t\n .0e")]])
    damaged = tmp_path_factory.mktemp("yaml") / path.name
    damaged.write_text("".join(text))
    try:
        load_case(damaged)
    except CaseError as err:
        assert all(line.startswith(str(damaged)) and "\n" not in line for line in err.problems)


@settings(FIXED, max_examples=5)
@given(mutated_case())
def test_validate_command_answers_0_or_2(tmp_path_factory, example):
    name, data, edits = example
    path = tmp_path_factory.mktemp("fuzz") / "case.yaml"
    path.write_text(yaml.safe_dump(data))
    result = granflow("validate", str(path), timeout=180)
    assert result.returncode in (0, 2) and "Traceback" not in result.stderr, (edits,
                                                                             result.stderr)


@settings(FIXED, max_examples=3)
@given(runnable_case())
def test_run_ends_with_a_reason(tmp_path_factory, example):
    """Valid-looking cases on coarse meshes with a 20 s walk: converged, invalid (2) or
    failed (3), each with its line; never a traceback or a hang."""
    name, data, edits = example
    folder = tmp_path_factory.mktemp("fuzzrun")
    (folder / "case.yaml").write_text(yaml.safe_dump(data))
    result = granflow("run", str(folder / "case.yaml"), "--out", str(folder / "out"), timeout=180)
    assert result.returncode in (0, 2, 3) and "Traceback" not in result.stderr, (
        name, edits, result.stderr[-2000:])
    word = {0: "converged ", 2: "error ", 3: "failed "}[result.returncode]
    assert any(line.startswith(word) for line in result.stderr.splitlines()), (
        name, edits, result.stderr[-2000:])


def test_nearly_frictionless_stuck_chute():
    """Found by the run campaign: mu_s = 1.7e-8 made the stuck branch's root search
    evaluate the band within G's round-off (overflow, exit 1); now a stuck reference."""
    import math

    from solver.reference import exact_chute
    from solver.rheology import pouliquen

    rheology = pouliquen(mu_s=math.tan(math.radians(1e-6)), mu_2=math.tan(math.radians(32.76)),
                         I0=0.279, phi_max=0.6, phi_min=0.5)
    ref = exact_chute(rheology, grain_diameter=1e-3, grain_density=2500.0, gravity=9.81,
                      half_width=0.01, tan_delta=math.tan(math.radians(25.0)),
                      mass_flow_rate=10.0)
    assert ref.branch in ("slip", "stuck") and math.isfinite(ref.pressure)
    assert 2 * 2500.0 * ref.sheared_mass_flux + 0 <= 10.0 * (1 + 1e-9)
