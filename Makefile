# Two commands do all the set-up on a fresh machine:
#   make train  -- create/update .venv and run the main job (SCMARL training) on built-in defaults
#   make test   -- create/update .venv, lint, build the docs (strict) and run the test suite
# Also: make demo (a closed-loop season, no training), make bench (solver benchmark),
#       make docs (the documentation site into site/).
VENV ?= .venv
PYTHON ?= python3
BIN := $(VENV)/bin
STAMP := $(VENV)/.scmarl-installed
# mkdocs-material prints a banner about its successor on every build unless this is set.
DOCS_ENV := NO_MKDOCS_2_WARNING=1

.PHONY: train demo bench test lint docs docs-check format clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# CPU build of torch first: a bare `torch` requirement would pull a multi-GB CUDA build.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

train: $(STAMP)
	$(BIN)/scmarl train

demo: $(STAMP)
	$(BIN)/scmarl --threads 1 demo

bench: $(STAMP)
	$(BIN)/scmarl --threads 1 bench solver

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: lint docs-check
	$(BIN)/python -m pytest -q

# The documentation site (mkdocs-material + mkdocstrings, no network needed) into site/.
docs: $(STAMP)
	$(DOCS_ENV) $(BIN)/mkdocs build --strict --site-dir site

# The same strict build into a temporary folder: any warning (a broken link or anchor, a page
# missing from the nav, a docstring mkdocstrings cannot read) fails `make test`.
docs-check: $(STAMP)
	d=$$(mktemp -d) && $(DOCS_ENV) $(BIN)/mkdocs build --strict --site-dir $$d; \
	rc=$$?; rm -rf $$d; exit $$rc

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

clean:
	rm -rf $(VENV) build site *.egg-info .pytest_cache
