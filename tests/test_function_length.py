"""Style: no function or method in solver/ or meshes/ longer than 60 lines (docstring and
signature included), so that each one can be read as a whole (notes/style.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 60
SOURCES = sorted((ROOT / "solver").glob("*.py")) + sorted((ROOT / "meshes").glob("*.py"))


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_functions_are_short(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    long = [(node.name, node.lineno, node.end_lineno - node.lineno + 1)
            for node in ast.walk(tree)
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and node.end_lineno - node.lineno + 1 > MAX_LINES]
    assert not long, f"{path.name}: functions over {MAX_LINES} lines (name, line, length): {long}"
