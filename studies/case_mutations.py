"""Random mutations of the committed case files (hypothesis strategies), and the answers
granflow may give to them.

A mutated case is a committed case's parsed YAML (as written, or with every key of the
schema spelled out) with one to four edits: a value
replaced (wrong type, sign flipped, zero, NaN, +-inf, huge and tiny numbers, scaled by
powers of ten, strings in number fields, lists and mappings where scalars belong), a key
deleted, an unknown key added, a value wrapped in a list or mapping (wrong nesting), a
key moved to another section, a section replaced by one of its values, the rheology made
``custom`` with drawn expressions. ``answer`` validates one in this process, as
``granflow validate`` does, and says whether the answer is acceptable: a valid case, or
``CaseError`` lines "<file>: <key.path>: <problem>", one per problem (a union's members
failing together are one problem); any other exception is a crash. Used by
tests/test_fuzz.py (a few hundred examples) and studies/fuzz_cases.py (thousands).
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
CASE_FILES = sorted((ROOT / "cases").glob("*.yaml"))


def _bases() -> dict[str, Any]:
    """Each committed case as written, and with every key of the schema spelled out (its
    validated dump: the solver sections, petsc_options, ... that the files leave out)."""
    from solver.case import load_case

    bases = {path.stem: yaml.safe_load(path.read_text()) for path in CASE_FILES}
    bases.update({f"{path.stem} (all keys)": load_case(path).model_dump(mode="json")
                  for path in CASE_FILES})
    return bases


BASES = _bases()
SOURCE = "fuzz.yaml"

NASTY = [0, -1, -0.0, 1, 2.5, -2.5, 1e308, -1e308, 1e-308, 5e-324, 1e300, 1e-300,
         math.nan, math.inf, -math.inf, 10**20, -(10**20), 2**31, 2**63, True, False, None,
         "", "abc", "1e-3", "nan", ".inf", "-1", [], [1, 2], [1.0, "x"], {}, {"a": 1},
         "custom", "msh", "silo", "hopper", "chute"]
UNKNOWN_KEYS = ["cell_sise", "extra", "kind", "walls", "friction_angle", "Mass_flow_rate",
                "dir", "0", ""]

Path_ = tuple[Any, ...]


def paths(node: Any, prefix: Path_ = ()) -> list[Path_]:
    """Every key path of a parsed case (mapping keys and list indices), depth first."""
    out: list[Path_] = []
    items = (node.items() if isinstance(node, dict) else
             enumerate(node) if isinstance(node, list) else ())
    for key, value in items:
        out.append(prefix + (key,))
        out.extend(paths(value, prefix + (key,)))
    return out


def _parent(data: Any, path: Path_) -> Any:
    for key in path[:-1]:
        data = data[key]
    return data


def _scaled(value: Any, power: int) -> Any:
    """A number scaled by 10^power (huge and tiny variants of the committed value)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return value
    try:
        return value * 10.0**power
    except OverflowError:
        return math.inf


def _sections(data: Any) -> list[dict]:
    """The case's mappings: the top level and every mapping inside it."""
    nodes = [data] + [_parent(data, p + (0,)) for p in paths(data)]
    return [node for node in nodes if isinstance(node, dict)]


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


LEAVES = ["phi", "phit", "I", "mu_s", "mu_2", "I0", "phi_max", "phi_min", "pi", "0", "1",
          "0.5", "9", "1e308", "1e-308", "x", "__import__('os')"]
OPERATORS = ["+", "-", "*", "/", "**"]
FUNCTIONS = ["sqrt", "exp", "log", "tanh", "atan", "abs", "print"]

expressions = st.recursive(
    st.sampled_from(LEAVES),
    lambda inner: st.one_of(
        st.tuples(inner, st.sampled_from(OPERATORS), inner).map(
            lambda t: f"({t[0]} {t[1]} {t[2]})"),
        st.tuples(st.sampled_from(FUNCTIONS), inner).map(lambda t: f"{t[0]}({t[1]})")),
    max_leaves=6) | st.text(max_size=12)
"""Expressions for a custom rheology: arithmetic of the allowed names, with names, calls and
numbers that are not allowed or do not evaluate, and plain text."""


def _custom_rheology(draw: Any, data: dict) -> str:
    """Switch the material to ``model: custom`` with drawn F, G (and F_inverse)."""
    material = data.setdefault("material", {})
    rheology = material.setdefault("rheology", {}) if isinstance(material, dict) else None
    if not isinstance(rheology, dict):
        return "custom (no rheology mapping to edit)"
    for name in ("mu_s_deg", "mu_2_deg") if draw(st.booleans()) else ():
        rheology.pop(name, None)
    rheology["model"] = "custom"
    for key in ("F", "G", "F_inverse"):
        if key != "F_inverse" or draw(st.booleans()):
            rheology[key] = draw(expressions)
    return f"custom F={rheology.get('F')!r} G={rheology.get('G')!r}"


@st.composite
def mutation(draw: Any, data: dict) -> str:
    """Apply one random edit to ``data`` in place; returns what was done."""
    kind = draw(st.sampled_from(["replace", "replace", "scale", "negate", "delete",
                                 "unknown", "wrap", "hoist", "move", "custom"]))
    if kind == "custom":
        return _custom_rheology(draw, data)
    candidates = paths(data)
    if kind == "unknown" or not candidates:
        section = draw(st.sampled_from(_sections(data)))
        key = draw(st.sampled_from(UNKNOWN_KEYS))
        section[key] = copy.deepcopy(draw(st.sampled_from(NASTY)))
        return f"unknown {key}"
    path = draw(st.sampled_from(candidates))
    parent, key = _parent(data, path), path[-1]
    value = parent[key]
    if kind == "replace":
        parent[key] = copy.deepcopy(draw(st.sampled_from(NASTY) | st.text(max_size=8)
                                         | st.integers() | st.floats()))
    elif kind == "scale" and _number(value):
        parent[key] = _scaled(value, draw(st.sampled_from([-300, -30, -6, -3, 3, 6, 30, 300])))
    elif kind == "negate" and _number(value):
        parent[key] = -value
    elif kind == "delete":
        del parent[key]
    elif kind == "wrap":
        parent[key] = draw(st.sampled_from([[value], {str(key): value}, {"x": value}]))
    elif kind == "hoist" and len(path) > 1:
        _parent(data, path[:-1])[path[-2]] = value      # the section becomes one of its keys
    elif kind == "move" and isinstance(parent, dict):
        del parent[key]
        draw(st.sampled_from(_sections(data)))[key] = value
    return f"{kind} {'.'.join(map(str, path))}"


@st.composite
def mutated_case(draw: Any, max_edits: int = 4) -> tuple[str, Any, list[str]]:
    """(base case name, mutated parsed case, the edits)."""
    name = draw(st.sampled_from(sorted(BASES)))
    data = copy.deepcopy(BASES[name])
    edits = [draw(mutation(data)) for _ in range(draw(st.integers(1, max_edits)))]
    return name, data, edits


@dataclass(frozen=True)
class Answer:
    """What validation said: valid, invalid (its lines), or a crash (the exception)."""

    valid: bool
    lines: tuple[str, ...] = ()
    crash: str | None = None

    @property
    def acceptable(self) -> bool:
        return self.crash is None


LINE = re.compile(rf"^{re.escape(SOURCE)}: ([^:\n]+): [^\n]+$")


def answer(data: Any) -> Answer:
    """Validate ``data`` like ``granflow validate`` (errors and warnings); a crash is any
    exception but CaseError, CaseError lines that are malformed or repeated, or a valid
    case that holds a non-finite number."""
    from solver.case import CaseError, physical_checks, validate_case

    try:
        if not isinstance(data, dict):
            raise CaseError([f"{SOURCE}: (top level): expected a mapping of keys"])
        case = validate_case(data, SOURCE, ROOT / "cases")
        physical_checks(case)
    except CaseError as err:
        keys = [LINE.match(line) for line in err.problems]
        if not err.problems or not all(keys):
            return Answer(False, tuple(err.problems), crash="CaseError line malformed: "
                          + repr(err.problems))
        members = [m.group(1) for m in keys if m.group(1).rsplit(".", 1)[-1] in
                   ("str", "int", "float", "bool")]
        if members or len(set(err.problems)) != len(err.problems):
            return Answer(False, tuple(err.problems), crash="a problem said twice (a union's "
                          "members?): " + repr(err.problems))
        return Answer(False, tuple(err.problems))
    except Exception as err:            # noqa: BLE001  (what the fuzzer looks for)
        return Answer(False, crash=f"{type(err).__name__}: {err}")
    infinite = [p for p, v in _numbers(case.model_dump(mode="json")) if not math.isfinite(v)]
    if infinite:
        return Answer(True, crash=f"valid with non-finite numbers at {infinite}")
    return Answer(True)


def _numbers(node: Any, prefix: str = "") -> list[tuple[str, float]]:
    """(key path, value) of every float in a dumped case."""
    if isinstance(node, float):
        return [(prefix, node)]
    items = (node.items() if isinstance(node, dict) else
             enumerate(node) if isinstance(node, list) else ())
    return [pair for key, value in items for pair in _numbers(value, f"{prefix}.{key}")]


RUN_TIME_LIMIT_S = 20.0
"""The Newton walk's bound (solver.time_limit_s) of a fuzzed run."""


def coarse(data: dict) -> None:
    """Make a case cheap to run: about six cells across its smallest dimension, the walk
    bounded by RUN_TIME_LIMIT_S, no VTK or picture (profiles stay: they are input too)."""
    geometry = data.get("geometry", {})
    sizes = [v for k, v in geometry.items() if k in ("width", "length", "height",
                                                      "orifice_width", "outlet_width")
             and _number(v) and math.isfinite(v) and v > 0]
    if sizes:
        data["mesh"] = {"cell_size": max(sizes) / 8, "wall_cell_size": min(sizes) / 6,
                        "structured": True}
    solver = data.setdefault("solver", {})
    solver["time_limit_s"] = min(float(solver.get("time_limit_s", RUN_TIME_LIMIT_S)),
                                 RUN_TIME_LIMIT_S)
    data["output"] = {**data.get("output", {}), "vtk": False, "pictures": False}


@st.composite
def runnable_case(draw: Any) -> tuple[str, dict, list[str]]:
    """A committed case with one or two of its numbers scaled, negated or replaced, made
    cheap (``coarse``): valid-looking cases, some of which no run can handle."""
    name = draw(st.sampled_from(sorted(BASES)))
    data = copy.deepcopy(BASES[name])
    numbers = [p for p in paths(data) if _number(_parent(data, p)[p[-1]])
               and p[0] not in ("mesh", "output")]
    edits = []
    for path in draw(st.lists(st.sampled_from(numbers), min_size=1, max_size=2)):
        parent, key = _parent(data, path), path[-1]
        parent[key] = draw(st.sampled_from([_scaled(parent[key], k) for k in (-3, -1, 1, 3)]
                                           + [-parent[key], 0.0, 1e-6, 1e6]))
        edits.append(f"{'.'.join(map(str, path))} = {parent[key]!r}")
    coarse(data)
    return name, data, edits
