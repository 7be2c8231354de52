"""Code shape the project holds itself to: no function over 60 lines in the installed
packages' numerical core (solver/, meshes/), so each can be read at a glance."""

from __future__ import annotations

import ast
from pathlib import Path

from granflow_cli import ROOT

LIMIT = 60


def function_lengths(folder: Path) -> list[tuple[int, str]]:
    """(lines, "path:line name") of every function and method below ``folder``."""
    rows = []
    for path in sorted(folder.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                where = f"{path.relative_to(ROOT)}:{node.lineno} {node.name}"
                rows.append((node.end_lineno - node.lineno + 1, where))
    return rows


def test_no_function_over_sixty_lines():
    long = [f"{where} ({n} lines)" for folder in ("solver", "meshes")
            for n, where in function_lengths(ROOT / folder) if n > LIMIT]
    assert not long, "functions over 60 lines: " + ", ".join(long)
