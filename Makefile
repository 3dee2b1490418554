# coddyac-batch: every target installs what it needs first (a fresh machine needs nothing else).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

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

.PHONY: install test compress decompress inspect bench bench-scale golden clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

$(SAMPLE): | $(STAMP)
	@mkdir -p $(dir $(SAMPLE))
	$(BIN)/coddyac sample $(SAMPLE) --overwrite

# The default output under out/ is the project's own scratch space, so it is replaced; an OUT you
# name is protected unless ARGS has --overwrite.
compress: $(STAMP) $(if $(strip $(DATA)),,$(SAMPLE))
	@mkdir -p $(dir $(OUT))
	$(BIN)/coddyac compress $(INPUT) $(OUT) $(if $(filter $(OUT),$(DEFAULT_OUT)),--overwrite,) $(ARGS)
	$(BIN)/coddyac inspect $(OUT)

decompress: $(STAMP)
	$(BIN)/coddyac decompress $(ARCHIVE) $(DECODED) $(if $(filter $(DECODED),out/$(NAME)-decoded.npz),--overwrite,) $(ARGS)

inspect: $(STAMP)
	$(BIN)/coddyac inspect $(ARCHIVE) $(ARGS)

test: $(STAMP)
	$(BIN)/python -m pytest -q $(ARGS)

BENCH_STAMP := $(VENV)/.installed-bench

$(BENCH_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(BIN)/python -m benchmarks.run $(ARGS)

# Large Loop-subdivided sequences out of core (several GB of scratch in /tmp; minutes).
bench-scale: $(BENCH_STAMP)
	$(BIN)/python -m benchmarks.scale $(ARGS)

# Regenerates the golden archives of the current format version (never run by tests or CI);
# ARGS="--out DIR" writes them elsewhere, ARGS="NAME ..." only those cases.
golden: $(STAMP)
	$(BIN)/python tests/fixtures/regenerate.py $(ARGS)

clean:
	rm -rf out sample .pytest_cache
