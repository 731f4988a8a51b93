# Radiosity Baker — developer entry points.  All targets are idempotent and quick when
# everything is already set up.
#
#   make venv    .venv with bpy 5.0.1 (Blender as a Python module) and requirements-dev.txt
#   make build   dist/radiosity_baker-<version>-<platform>.zip, validated by Blender's tool
#   make test    build, then the whole test suite
#   make demo    build, then scripts/demo.py (writes out/demo.blend, out/demo_report.json, out/demo.png)
#   make bench   build, then every benchmarks/*.py (repository root on PYTHONPATH)
#   make blender a real Blender 4.2+ executable for the tests that need one
#                (scripts/blender_binary.sh; without it those tests skip)
#   make clean   remove dist/, wheels/, out/ (keeps .venv and the wheel cache)

PYTHON      ?= python3.11
VENV        ?= .venv
BPY_VERSION := 5.0.1
WHEEL_CACHE ?= $(or $(RADIOSITY_WHEEL_CACHE),$(HOME)/.cache/radiosity-baker/wheels)
export RADIOSITY_WHEEL_CACHE := $(WHEEL_CACHE)

VPY   := $(VENV)/bin/python
# the executable `make blender` made where the machine had none of its own (a chroot's):
# `make test` hands it to the tests as $BLENDER unless that is set (they take $BLENDER,
# else `blender` on PATH)
# (in the script's cache folder: $RADIOSITY_CACHE, else $XDG_CACHE_HOME or ~/.cache)
RB_CACHE := $(or $(RADIOSITY_CACHE),$(or $(XDG_CACHE_HOME),$(HOME)/.cache)/radiosity-baker)
BLENDER_WRAPPER := $(RB_CACHE)/bin/blender
STAMP := $(VENV)/.radiosity-installed

.PHONY: venv build test demo bench blender clean

venv: $(STAMP)

$(STAMP): requirements-dev.txt Makefile
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	@mkdir -p $(WHEEL_CACHE)
	@# bpy is 374 MB: download it once into the user cache, never into the repository.
	@ls $(WHEEL_CACHE)/bpy-$(BPY_VERSION)-*.whl >/dev/null 2>&1 || \
		$(VPY) -m pip download --disable-pip-version-check --no-deps --only-binary=:all: \
			--dest $(WHEEL_CACHE) bpy==$(BPY_VERSION)
	$(VPY) -m pip install --disable-pip-version-check --quiet --no-deps --no-index \
		--find-links $(WHEEL_CACHE) bpy==$(BPY_VERSION)
	$(VPY) -m pip install --disable-pip-version-check --quiet --find-links $(WHEEL_CACHE) \
		bpy==$(BPY_VERSION) -r requirements-dev.txt
	@touch $@

build: venv
	$(VPY) scripts/build_extension.py

test: build
	@if [ -z "$$BLENDER" ] && [ -x "$(BLENDER_WRAPPER)" ]; then \
		export BLENDER="$(BLENDER_WRAPPER)"; fi; \
	$(VPY) -m pytest tests -q

demo: build
	$(VPY) scripts/demo.py

bench: build
	@set -e; found=0; \
	for f in benchmarks/*.py; do \
		[ -f "$$f" ] || continue; found=1; \
		echo "== $$f"; PYTHONPATH="$(CURDIR)$${PYTHONPATH:+:$$PYTHONPATH}" $(VPY) "$$f"; \
	done; \
	[ $$found = 1 ] || { echo "bench: no benchmarks/*.py found" >&2; exit 1; }

blender:
	scripts/blender_binary.sh

clean:
	rm -rf dist wheels out
