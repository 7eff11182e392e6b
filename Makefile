# Two commands do all the set-up on a fresh machine:
#   make run    install everything, then run the main job (render, trace, compare, report) on the default scene
#   make test   install everything (the ray and video extras too, so their tests run), then run the test suite
# and `make test-fast` runs the numpy-only tests (no Mitsuba, no GL, no assets, nothing slow; about 35 s),
# `make test-fuzz` the 10,000-case property-based fuzz run (hypothesis; a few minutes).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
OUT    ?= ssrtruth-out
STAMP  := $(VENV)/.ssrtruth-installed
# xdist workers for `make test` (auto: one per CPU core). loadgroup keeps the tests that
# share an expensive module fixture on one worker (xdist_group marks, tests/conftest.py).
TEST_WORKERS ?= auto
FAST_MARKERS := not slow and not gl and not mitsuba and not assets

.PHONY: setup run test test-fast test-fuzz bench clean docs-images accuracy-references

setup: $(STAMP)

$(STAMP): pyproject.toml tools/ensure-system-libs.sh
	bash tools/ensure-system-libs.sh
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,ray,video]'
	touch $@

run: setup
	$(VENV)/bin/ssrtruth run -o $(OUT)

test: setup
	$(PY) -m pytest -n $(TEST_WORKERS) --dist loadgroup -m "not fuzz"

test-fuzz: setup
	$(PY) -m pytest -n $(TEST_WORKERS) --dist loadgroup -m fuzz

test-fast: setup
	$(PY) -m pytest -p no:xdist -m "$(FAST_MARKERS)"

bench: setup
	$(VENV)/bin/ssrtruth bench gt

clean:
	rm -rf $(VENV) $(OUT) build *.egg-info src/*.egg-info

docs-images: setup
	$(PY) tools/make_docs_images.py

# Measures the accuracy references and prints old -> new; exits 1 if any value moved beyond its margin.
# Writes tests/accuracy_measured.json only with OVERWRITE=1 (say why in the commit).
accuracy-references: setup
	$(PY) tools/measure_accuracy.py $(if $(OVERWRITE),--overwrite)
