# granflow: two commands on a fresh machine
#   make demo   install into .venv and run the default case
#   make test   install into .venv, run the linter and the tests
VENV   ?= .venv
PY     := $(VENV)/bin/python
CASE   ?= cases/chute_fully_developed.yaml

.PHONY: demo test lint install clean

$(VENV)/.installed: pyproject.toml
	@bash tools/find_python.sh >/dev/null
	@test -x $(PY) || "$$(bash tools/find_python.sh)" -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[fenics,test]"
	@touch $@

install: $(VENV)/.installed

demo: install
	$(VENV)/bin/granflow run $(CASE)

lint: install
	$(VENV)/bin/ruff check .

test: lint
	$(PY) -m pytest -q

clean:
	rm -rf $(VENV) results
