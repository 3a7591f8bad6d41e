# One virtual environment in .venv holds the package (editable), its test tools and the demo.
VENV ?= .venv
PYTHON ?= python3
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup test lint format demo fig4 screenshots bench bench-quick soak clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: setup
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

test: lint
	$(PY) -m pytest

demo: setup
	$(VENV)/bin/hisar-demo

fig4: setup
	$(VENV)/bin/hisar-fig4 --out out/fig4

# Benchmarks (not part of the test suite): prints the table with targets, writes bench/results.json.
bench: setup
	$(PY) -m pip install --quiet -e ".[bench]"
	$(PY) -m bench.run --wait-quiet 600

bench-quick: setup
	$(PY) -m pip install --quiet -e ".[bench]"
	$(PY) -m bench.run --quick --wait-quiet 300

# Ten minutes of random driving with the invariants checked every cycle (bench/safety_soak.json).
soak: setup
	$(PY) -m bench.safety_soak --minutes 10

# Regenerate docs/overview.png and docs/surgeons-view.png (needs chromium).
screenshots: setup
	$(PY) tools/screenshots.py docs

clean:
	rm -rf $(VENV) out .pytest_cache
