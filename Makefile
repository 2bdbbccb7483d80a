# Targets named as users speak. LAYOUT is a folder name under layouts/ or a path to any layout folder.
PY      := .venv/bin/python
LAYOUT  ?= paper_two_aisle
LAYOUT_DIR := $(if $(findstring /,$(LAYOUT)),$(LAYOUT),layouts/$(LAYOUT))

.PHONY: setup propose pretrain layout layouts retrain test test-fast bench bench-serve serve inspect validate real-layouts paper-gpu

setup: .venv/.installed

.venv/.installed: pyproject.toml
	python3 -m venv .venv
	.venv/bin/pip install --quiet --quiet --upgrade pip
	.venv/bin/pip install --quiet --quiet torch==2.13.0
	.venv/bin/pip install --quiet --quiet -e '.[test]'
	touch $@

# A tasks.yaml proposed from LAYOUT's map.yaml: LAYOUT/tasks.proposed.yaml, or WRITE= a new layout folder;
# PITCH= the building's bay (metres of rack face per pallet slot); the rest is inferred and printed.
propose: setup
	$(PY) -m pipeline propose $(LAYOUT_DIR) $(if $(PITCH),--pitch $(PITCH)) $(if $(WRITE),--write $(WRITE))

# One floor model pretrained on many synthetic floors: OUT= its folder (default artifacts/pretrained).
pretrain: setup
	$(PY) -m pipeline pretrain $(or $(OUT),artifacts/pretrained)

layout: setup
	$(PY) -m pipeline layout $(LAYOUT_DIR) $(if $(STRICT),--strict) $(if $(FROM),--from $(FROM))

# `make layout` of several layouts, each a task on Ray: LAYOUTS="a b c" (names under layouts/ or paths), RAY=off|ADDRESS.
layouts: setup
	$(PY) -m pipeline layouts $(foreach l,$(LAYOUTS),$(if $(findstring /,$(l)),$(l),layouts/$(l))) $(if $(RAY),--ray $(RAY))

# DAgger from the promoted model's own states: LOGS= decision logs (files or folders), else simulator roll-outs.
retrain: setup
	$(PY) -m pipeline retrain $(LAYOUT_DIR) $(if $(LOGS),--logs $(LOGS)) $(if $(ROUNDS),--rounds $(ROUNDS))

# Every test, the slow ones (training) included.
test: setup
	$(PY) -m pytest -n auto --dist loadgroup

# The tests not marked slow: a quick check while editing.
test-fast: setup
	$(PY) -m pytest -n auto --dist loadgroup -m "not slow"

bench: setup
	$(PY) -m pipeline bench

inspect: setup
	@test -n "$(LOG)" || (echo "usage: make inspect LOG=artifacts/<layout>/logs/<file>.mcap" >&2; exit 2)
	$(PY) -m pipeline inspect $(LOG)

# Every promoted model in artifacts/*/promoted: checksum, card vs layout, re-evaluation on fresh states.
validate: setup
	$(PY) -m pipeline validate --states $(or $(STATES),5000)

# Layout folders for the real maps in ../shared/maps with the annotations from tests/annotations.
real-layouts: setup
	$(PY) -m pipeline.tools.real_layouts

# The paper's own network trained to length on a GPU, sized to BUDGET_S seconds (docs/paper_gpu.md).
# No setup step: a GPU machine without network brings its own torch (2.11 or later); PAPER_PY is the
# project's venv where there is one, else python3, which finds the package here, in the repository root,
# without an install. ARGS passes more flags (e.g. ARGS=--tiny).
OUT      ?= artifacts/paper_gpu
BUDGET_S ?= 600
DEVICE   ?= cuda
PAPER_PY ?= $(if $(wildcard $(PY)),$(PY),python3)

paper-gpu:
	$(PAPER_PY) -m pipeline.tools.paper_gpu --out $(OUT) --budget-s $(BUDGET_S) --device $(DEVICE) $(ARGS)

# The promoted model of LAYOUT over HTTP on 127.0.0.1:$(PORT) (docs/serve.md); Ctrl-C stops it.
PORT ?= 8000
serve: setup
	$(PY) -m pipeline serve $(LAYOUT_DIR) --port $(PORT)

# Load test of the service: SECONDS at RATE requests/s from several clients, then a burst of batches.
bench-serve: setup
	$(PY) -m pipeline bench --serve --seconds $(or $(SECONDS),60) --rate $(or $(RATE),200)
