# Two commands do all the set-up on a fresh machine:
#   make run    install everything, then run the main job (render, trace, compare, report) on the default scene
#   make test   install everything, then run the test suite
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
OUT    ?= ssrtruth-out
STAMP  := $(VENV)/.ssrtruth-installed

.PHONY: setup run test bench clean docs-images

setup: $(STAMP)

$(STAMP): pyproject.toml tools/ensure-system-libs.sh
	bash tools/ensure-system-libs.sh
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $@

run: setup
	$(VENV)/bin/ssrtruth run -o $(OUT)

test: setup
	$(PY) -m pytest

bench: setup
	$(VENV)/bin/ssrtruth bench gt

clean:
	rm -rf $(VENV) $(OUT) build *.egg-info src/*.egg-info

docs-images: setup
	$(PY) tools/make_docs_images.py

accuracy-references: setup
	$(PY) tools/measure_accuracy.py
