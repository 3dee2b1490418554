# coddyac-batch: every target installs what it needs first (a fresh machine needs nothing else).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# The JavaScript decoder's npm packages (web/, issue 28): `coddyac view` serves them and `make test`
# runs its node tests; installed from web/package-lock.json.
WEB_STAMP := web/node_modules/.installed
# The table of the decoder's kernels compiled ahead of time, and what they are compiled from.
COMPILED       := coddyac_batch/common/_compiled_kernels.json
KERNEL_SOURCES := $(shell find coddyac_batch -name '_*kernels*.py' -o -name '_*constants.py')

DATA    ?=
ARGS    ?=
SAMPLE  := sample/sample.npz
ifeq ($(strip $(DATA)),)
  INPUT   := $(SAMPLE)
  NAME    := sample
else
  INPUT   := $(DATA)
  NAME    := $(basename $(notdir $(patsubst %/,%,$(DATA))))
endif
DEFAULT_OUT := out/$(NAME).zarr
OUT     ?= $(DEFAULT_OUT)
ARCHIVE ?= $(DEFAULT_OUT)
DECODED ?= out/$(NAME)-decoded.npz

.PHONY: install lint test test-web test-blender compress decompress inspect bench bench-web bench-scale bench-vertices bench-long bench-millions bench-evaluate bench-polygons golden fuzz clean

install: $(STAMP) $(COMPILED) $(WEB_STAMP)

# The numba kernels are compiled into their caches once, here, by a compress (both profiles) and
# decompresses (frame-major and store outputs) of a generated sample, and a compress and
# decompress of a small quad grid (the polygon stream's kernels): a user's first compress would
# otherwise spend about 30 s compiling (20 s more for a first mesh of polygons).
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,peers,compiled]'
	@echo "compiling the numba kernels (once)"
	@tmp=$$(mktemp -d) && $(BIN)/coddyac sample $$tmp/s.npz --frames 24 > /dev/null && \
	  $(BIN)/coddyac compress $$tmp/s.npz $$tmp/s.zarr --quiet > /dev/null && \
	  $(BIN)/coddyac compress $$tmp/s.npz $$tmp/p.zarr --profile paper --quiet > /dev/null && \
	  $(BIN)/coddyac decompress $$tmp/s.zarr $$tmp/s.pc2 --quiet > /dev/null && \
	  $(BIN)/coddyac decompress $$tmp/p.zarr $$tmp/d.zarr --quiet > /dev/null && \
	  $(BIN)/python -c "$(QUAD_SAMPLE)" $$tmp/q.npz && \
	  $(BIN)/coddyac compress $$tmp/q.npz $$tmp/q.zarr --quiet > /dev/null && \
	  $(BIN)/coddyac decompress $$tmp/q.zarr $$tmp/b.npz --quiet > /dev/null; \
	  status=$$?; rm -rf $$tmp; exit $$status
	touch $(STAMP)

# The decoder's kernels compiled ahead of time into an extension module (tools/compile_kernels.py,
# about 20 s): a decode then starts without numba, whose import and first call cost about 0.6 s a
# process (a seek of 10 frames: 1.45 -> 0.43 s). Rebuilt when a kernel source changes; a stale or
# missing module is never used (its calls go to numba).
$(COMPILED): $(STAMP) $(KERNEL_SOURCES) tools/compile_kernels.py
	$(BIN)/python -m tools.compile_kernels

$(WEB_STAMP): web/package.json web/package-lock.json
	cd web && npm ci --no-audit --no-fund --loglevel=error
	touch $(WEB_STAMP)

# A 6-frame, 8 x 8 quad grid growing, as an .npz of polygons (argv[1]): the warm-up's.
QUAD_SAMPLE := import sys, numpy as np; \
  from coddyac_batch.testing.polygons import quad_grid; \
  from coddyac_batch.io import Animation, write_animation; \
  from coddyac_batch.io.triangulate import triangulate; \
  p, s, c = quad_grid(8, 8); \
  v = np.stack([p * (1 + 0.05 * k) for k in range(6)]).astype(np.float32); \
  write_animation(sys.argv[1], Animation(v, triangulate(s, c, v[0])[0], 'warm-up', (s, c)))

$(SAMPLE): | $(STAMP) $(COMPILED)
	@mkdir -p $(dir $(SAMPLE))
	$(BIN)/coddyac sample $(SAMPLE) --overwrite

# The default output under out/ is the project's own scratch space, so it is replaced; an OUT you
# name is protected unless ARGS has --overwrite.
compress: $(STAMP) $(COMPILED) $(if $(strip $(DATA)),,$(SAMPLE))
	@mkdir -p $(dir $(OUT))
	$(BIN)/coddyac compress $(INPUT) $(OUT) $(if $(filter $(OUT),$(DEFAULT_OUT)),--overwrite,) $(ARGS)
	$(BIN)/coddyac inspect $(OUT)

decompress: $(STAMP) $(COMPILED)
	$(BIN)/coddyac decompress $(ARCHIVE) $(DECODED) $(if $(filter $(DECODED),out/$(NAME)-decoded.npz),--overwrite,) $(ARGS)

inspect: $(STAMP) $(COMPILED)
	$(BIN)/coddyac inspect $(ARCHIVE) $(ARGS)

# The report's player is looked at in headless Chromium (tests/evaluate/test_report.py): Debian's
# chromium is installed when it is missing and this machine can (root, apt-get); else those
# tests skip, naming what is missing.
# Over every core (pytest-xdist; TEST_WORKERS=0 runs in this process, e.g. for a debugger).
TEST_WORKERS ?= auto

test: $(STAMP) $(COMPILED) $(WEB_STAMP)
	@if ! (command -v chromium || command -v chromium-browser || command -v google-chrome) > /dev/null 2>&1 && \
	  [ "$$(id -u)" = 0 ] && command -v apt-get > /dev/null 2>&1; then \
	  echo "installing chromium (apt-get), for the report's player tests"; \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium > /dev/null) || \
	    echo "chromium could not be installed: the player tests will skip"; \
	fi
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal $(ARGS)
	$(MAKE) --no-print-directory test-web

# The JavaScript decoder against the Python decoder (node's test runner, web/test; about 5 min):
# every golden archive of the versions written today, the shared sets at two targets, damaged
# archives, streaming over HTTP, a Web Worker and headless Chromium (skipped without it).
test-web: $(STAMP) $(COMPILED) $(WEB_STAMP)
	cd web && npm test

# Tested against a real client (issue 15): Blender as a Python module (bpy, a 400 MB wheel, Python
# 3.13 only) animates a quad mesh with modifiers, exports it to USD (and to Alembic, converted by
# the README's Blender line), and imports back what `coddyac decompress` wrote (tests/blender). It
# has a virtualenv of its own, .venv-blender (2 GB), made with pyenv's Python 3.13
# (BLENDER_PYTHON=... names another); `make test` skips those tests, naming this target. The
# sample's numba kernels are compiled once here as for the main environment (their caches are
# kept per Python version, beside the sources; the polygon kernels compile on the first test run).
# First run 2 to 4 minutes, most of it the install; then about 30 s (2 cores, measured 2026-12-21).
BPY_VERSION    := 5.2.3
BLENDER_PYTHON ?= $(or $(lastword $(sort $(wildcard $(HOME)/.pyenv/versions/3.13*/bin/python3.13))),python3.13)
BLENDER_VENV   := .venv-blender
BLENDER_BIN    := $(BLENDER_VENV)/bin
BLENDER_STAMP  := $(BLENDER_VENV)/.installed

$(BLENDER_STAMP): pyproject.toml
	$(BLENDER_PYTHON) -m venv $(BLENDER_VENV)
	$(BLENDER_BIN)/python -m pip install --quiet --upgrade pip
	$(BLENDER_BIN)/python -m pip install --quiet 'bpy==$(BPY_VERSION)' -e '.[test]'
	@echo "compiling the numba kernels for Python 3.13 (once)"
	@tmp=$$(mktemp -d) && $(BLENDER_BIN)/coddyac sample $$tmp/s.npz --frames 24 > /dev/null && \
	  $(BLENDER_BIN)/coddyac compress $$tmp/s.npz $$tmp/s.zarr --quiet > /dev/null && \
	  $(BLENDER_BIN)/coddyac decompress $$tmp/s.zarr $$tmp/s.pc2 --quiet > /dev/null; \
	  status=$$?; rm -rf $$tmp; exit $$status
	touch $(BLENDER_STAMP)

test-blender: $(BLENDER_STAMP)
	$(BLENDER_BIN)/python -m pytest -q tests/blender $(ARGS)

lint: $(STAMP)
	$(BIN)/ruff check .

BENCH_STAMP := $(VENV)/.installed-bench

$(BENCH_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(BIN)/python -m benchmarks.run $(ARGS)

# Scale: large Loop-subdivided sequences out of core (about 25 minutes), then long sequences
# (bench-long; several GB of scratch in /tmp). ARGS go to the first; run either alone by its own
# target.
bench-scale: bench-vertices bench-long bench-millions

# Memory that does not grow with the vertex count (issue 25): 0.17M to 16M vertices (elephant_gallop
# Loop-subdivided and copied, 20 frames, 4.9 GB of PC2 + OBJ at 16M in a temporary folder), local
# threads and a loopback two-worker cluster; rewrites "Millions of vertices" in BENCHMARKS.md.
# About 20 minutes on 2 cores; MILLIONS_ARGS="--cases 1:1 1:6 --no-cluster" for a quick look.
# The JavaScript decoder's speed (issue 28): node on the 250k case and a shared set, and the first
# frame of `coddyac view`'s page in headless Chromium; rewrites "JavaScript decoder" in BENCHMARKS.md.
bench-web: $(BENCH_STAMP) $(COMPILED) $(WEB_STAMP)
	$(BIN)/python -m benchmarks.web $(ARGS)

bench-millions: $(BENCH_STAMP)
	$(BIN)/python -m benchmarks.millions $(MILLIONS_ARGS)

bench-vertices: $(BENCH_STAMP)
	$(BIN)/python -m benchmarks.scale $(ARGS)

# Long sequences (issue 13, temporal segments): 1000 to 8000 frames from PC2 and from a store, an
# 18 000-frame sequence (2.5 GB of PC2 in /tmp), the seek and the seams; rewrites the section "Long
# sequences (temporal segments)" of BENCHMARKS.md. 14 minutes on 2 cores (measured 2026-12-21);
# LONG_ARGS=--quick: one run each, no 18 000-frame case.
bench-long: $(BENCH_STAMP)
	$(BIN)/python -m benchmarks.long $(LONG_ARGS)

# What restoring polygons costs (bits per polygon, generated meshes); rewrites the section
# "Polygons" of BENCHMARKS.md.
bench-polygons: $(BENCH_STAMP)
	$(BIN)/python -m benchmarks.polygon_cost $(ARGS)

# `coddyac evaluate` (default sweep and peers) on every shared data set, three runs each (about
# 40 minutes); rewrites the section "coddyac evaluate on every shared data set" of BENCHMARKS.md.
bench-evaluate: $(BENCH_STAMP)
	$(BIN)/python -m benchmarks.evaluate_all $(ARGS)

# Fuzzing of every decoder under atheris (fuzz/targets.py): each target for FUZZ_SECONDS, or only
# TARGET=name (connectivity clers vertex_order ints symbols patch_blob columns archive polygons). The seed
# corpus is rebuilt from the golden archives into fuzz/corpus/ (git-ignored; libFuzzer adds what
# it finds there); failing inputs go to fuzz/artifacts/TARGET/. -len_control=0: the seeds are
# whole streams of up to a few kB, which mutations must not cut short; -keep_seed=1: the kernels
# are not instrumented, so seeds that differ only in what they feed them look redundant to
# libFuzzer and would be dropped. The numba kernels run bounds-checked (with their own cache),
# so that an index out of range is an IndexError, not memory corrupted in silence. ARGS: more
# libFuzzer options (e.g. -runs=N, -seed=S). A long run goes in FUZZ_SEGMENT-second pieces, each a
# fresh process on the corpus the earlier ones grew: atheris's own memory grows by 1-3 kB an
# execution (the decoders' does not: BENCHMARKS.md 'Fuzzing'), which would reach -rss_limit_mb.
FUZZ_SECONDS ?= 60
FUZZ_SEGMENT ?= 600
FUZZ_RSS_MB  ?= 2048
FUZZ_TIMEOUT ?= 20
FUZZ_TARGETS := connectivity clers vertex_order ints symbols patch_blob columns archive polygons
TARGET       ?=
FUZZ_STAMP   := $(VENV)/.installed-fuzz

$(FUZZ_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,fuzz]'
	touch $(FUZZ_STAMP)

fuzz: $(FUZZ_STAMP)
	$(BIN)/python -m fuzz.corpus fuzz/corpus $(or $(TARGET),$(FUZZ_TARGETS))
	@set -e; for t in $(or $(TARGET),$(FUZZ_TARGETS)); do \
	  mkdir -p fuzz/artifacts/$$t; \
	  left=$(FUZZ_SECONDS); \
	  while [ $$left -gt 0 ]; do \
	    piece=$$(( left < $(FUZZ_SEGMENT) ? left : $(FUZZ_SEGMENT) )); left=$$(( left - piece )); \
	    echo "fuzz: $$t for $$piece s ($$left s after this)"; \
	    NUMBA_BOUNDSCHECK=1 NUMBA_CACHE_DIR=fuzz/artifacts/numba-boundscheck \
	      $(BIN)/python -m fuzz.run_atheris $$t -max_total_time=$$piece -rss_limit_mb=$(FUZZ_RSS_MB) \
	      -timeout=$(FUZZ_TIMEOUT) -len_control=0 -keep_seed=1 -artifact_prefix=fuzz/artifacts/$$t/ $(ARGS) \
	      fuzz/corpus/$$t; \
	  done; \
	done

# Regenerates the golden archives of the current format versions, 7, 8 (temporal segments), 9 and 10 (polygons),
# 11 (standalone patches), 12 to 15 (--any-order),
# never run by tests or CI; ARGS="--out DIR" writes them elsewhere, ARGS="NAME ..." only those cases.
golden: $(STAMP)
	$(BIN)/python tests/fixtures/regenerate.py $(ARGS)

clean:
	rm -rf out sample .pytest_cache
