# gibake: `make bake` and `make test` do all set-up on a fresh machine.
# `make test-latest` runs the same suite with the newest bpy (Python 3.13) in .venv-latest.
PYTHON ?= python3.11
# Python 3.13 for .venv-latest: python3.13 on PATH if it runs, else pyenv's newest 3.13.
PYTHON_LATEST ?= $(shell python3.13 -c 'import sys; print(sys.executable)' 2>/dev/null || \
	ls -1d $${PYENV_ROOT:-$$HOME/.pyenv}/versions/3.13*/bin/python3.13 2>/dev/null | tail -n 1)
VENV := .venv
VENV_LATEST := .venv-latest
PY := $(VENV)/bin/python
PY_LATEST := $(VENV_LATEST)/bin/python
STAMP := $(VENV)/.installed
STAMP_LATEST := $(VENV_LATEST)/.installed
SAMPLE ?= sample_blends/courtyard.blend
BAKE_ARGS ?= --lighting full --method ic --resolution 128

.PHONY: bake test test-latest test-all stress bench bench-gi bench-full bench-cluster scheduler worker extension setup setup-latest clean

setup: $(STAMP)

setup-latest: $(STAMP_LATEST)

# $(call make_venv,PYTHON,VENV,REQUIREMENTS): create the venv, install the pinned
# requirements, make the repository root importable as the package `gibake` through a
# symlink on a .pth path (so the checkout's folder name does not matter), check the imports.
# Reinstalls only when the requirements file changes.
define make_venv
	test -x $(2)/bin/python || $(1) -m venv $(2)
	$(2)/bin/python -m pip install --disable-pip-version-check -q -r $(3)
	mkdir -p $(2)/devpkg
	ln -sfn "$(CURDIR)" $(2)/devpkg/gibake
	echo "$(CURDIR)/$(2)/devpkg" > "$$($(2)/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/gibake-dev.pth"
	$(2)/bin/python -c "import gibake.core, bpy, embreex, xatlas, OpenImageIO"
	touch $(2)/.installed
endef

$(STAMP): requirements.txt
	$(call make_venv,$(PYTHON),$(VENV),requirements.txt)

$(STAMP_LATEST): requirements-latest.txt
	@test -n "$(PYTHON_LATEST)" || { echo "make test-latest needs Python 3.13: set PYTHON_LATEST=/path/to/python3.13" >&2; exit 2; }
	$(call make_venv,$(PYTHON_LATEST),$(VENV_LATEST),requirements-latest.txt)

bake: $(STAMP)
	$(PY) -m gibake bake $(SAMPLE) $(BAKE_ARGS) --out out
	@echo "images and report.json written to $(CURDIR)/out/"

test: $(STAMP)
	$(PY) -m pytest -q -m "not slow" tests

test-latest: $(STAMP_LATEST)
	$(PY_LATEST) -m pytest -q -m "not slow" tests

test-all: $(STAMP)
	$(PY) -m pytest -q tests

# The stress suite: scale and offset sweeps, degenerate and fuzzed input (more examples,
# random seeds), a million triangles, awkward scenes through the command line.
stress: $(STAMP)
	GIBAKE_FUZZ_EXAMPLES=200 $(PY) -m pytest -q -m stress tests

# AO, full GI, indirect GI (the irradiance cache's target), cached AO, full light at 256²
# with denoising, point-based GI and adaptive sampling (bench/results/*_reference/ cache
# the references between runs).
bench: $(STAMP)
	$(PY) -m gibake.bench.full_light_bench --out bench/results
	$(PY) -m gibake.bench.ao_bench --out bench/results
	$(PY) -m gibake.bench.gi_bench --out bench/results
	$(PY) -m gibake.bench.gi_bench --out bench/results --lighting indirect --scenes cornell --resolution 128
	$(PY) -m gibake.bench.ic_ao_bench --out bench/results
	$(PY) -m gibake.bench.pbgi_bench --out bench/results
	$(PY) -m gibake.bench.adaptive_bench --out bench/results

bench-gi: $(STAMP)
	$(PY) -m gibake.bench.gi_bench --out bench/results
	$(PY) -m gibake.bench.gi_bench --out bench/results --lighting indirect --scenes cornell --resolution 128

# Issue 14's targets alone: full light at 256², denoised and not, brute, ic and Cycles.
bench-full: $(STAMP)
	$(PY) -m gibake.bench.full_light_bench --out bench/results

# The distributed bake's benchmark: local threads against 1 and 2 worker processes.
bench-cluster: $(STAMP)
	$(PY) -m gibake.bench.cluster_bench --out bench/results

# A Dask scheduler, and a worker for it (on each machine of a farm: `make worker
# SCHEDULER=tcp://host:8786`); bake with `--cluster tcp://host:8786`.
SCHEDULER ?= tcp://127.0.0.1:8786
scheduler: $(STAMP)
	$(VENV)/bin/dask scheduler --port 8786 --dashboard-address :0

worker: $(STAMP)
	$(VENV)/bin/dask worker $(SCHEDULER) --nworkers 1 --nthreads $$(nproc)

extension: $(STAMP)
	$(PY) tools/build_extension.py

clean:
	rm -rf out bench/results dist
