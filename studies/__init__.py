"""Studies and benchmarks: scripts that measure granflow and write docs/ (not installed).

Run them from the repository root, e.g. `PYTHONPATH=. .venv/bin/python -m studies.work_precision`.
"""
