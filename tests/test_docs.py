"""docs/case-file.md is generated from the schema and must be current."""

from solver.docs import markdown

from granflow_cli import ROOT


def test_case_file_reference_is_current():
    assert (ROOT / "docs" / "case-file.md").read_text() == markdown(), \
        "run: python -m solver.docs"
