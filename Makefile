# Quick start (fresh Debian/Ubuntu machine):
#   make demo   # system libraries, a virtualenv with CPU torch and the package, then the demo scan
#   make test   # the same setup, then the test suite
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
TORCH_SPEC ?= torch==2.13.0
APT_PACKAGES := libusb-1.0-0 libgomp1 libegl1 libegl-mesa0 libgl1-mesa-dri

.PHONY: setup system venv demo test bench data data-procedural weights weights-procedural scans ship ablations tables clean

system:
	@if command -v apt-get >/dev/null 2>&1; then \
	  missing=$$(for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	  if [ -n "$$missing" ]; then \
	    SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	    $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq $$missing; \
	  fi; \
	else echo "not a Debian system: install the equivalents of $(APT_PACKAGES) yourself"; fi

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

venv: $(BIN)/python
	$(BIN)/pip install -q "$(TORCH_SPEC)"
	$(BIN)/pip install -q -e ".[test,cluster]"

setup: system venv

demo: setup
	$(BIN)/sc-reconstruct --demo --out demo.ply --snapshot demo.png --force

test: setup
	PYOPENGL_PLATFORM=egl SC_REQUIRE_OFFSCREEN=1 $(BIN)/python -m pytest -q

bench: setup
	$(BIN)/python benchmarks/bench_fusion.py
	$(BIN)/python benchmarks/bench_datagen.py
	$(BIN)/python benchmarks/bench_completion.py
	$(BIN)/python benchmarks/results_docs.py

# The training data, by fixed seeds; the test splits' seed (7) is used by nothing else. Resumable:
# rerunning skips finished scenes. `data`: handheld scans with the targets of a complete scan, and 60
# scenes of the paper's data mixed in (mix) and 15 of its val split (mix-val, which the label rule is fitted
# on beside val), for the shipped weights (the cpu recipe). `data-procedural`:
# the paper's views and targets, for the procedural weights that cpu is fine-tuned from, the ablations
# and the paper's tables.
DATA ?= data/scan
SCAN := --scan handheld --targets complete-scan --grid-extent scan
data: setup
	$(BIN)/sc-datagen --out-dir $(DATA)/train --scenes 100 --seed 0 --split train --workers 2 $(SCAN)
	$(BIN)/sc-datagen --out-dir $(DATA)/val --scenes 30 --seed 1 --split val --workers 2 $(SCAN)
	$(BIN)/sc-datagen --out-dir $(DATA)/mix --scenes 60 --seed 0 --split train --workers 2
	$(BIN)/sc-datagen --out-dir $(DATA)/mix-val --scenes 15 --seed 1 --split val --workers 2
	$(BIN)/sc-datagen --out-dir $(DATA)/test --scenes 30 --seed 7 --split test --workers 2 $(SCAN)

PROCEDURAL_DATA ?= data
data-procedural: setup
	$(BIN)/sc-datagen --out-dir $(PROCEDURAL_DATA)/train --scenes 300 --seed 0 --split train --workers 2
	$(BIN)/sc-datagen --out-dir $(PROCEDURAL_DATA)/val --scenes 30 --seed 1 --split val --workers 2
	$(BIN)/sc-datagen --out-dir $(PROCEDURAL_DATA)/test --scenes 30 --seed 7 --split test --workers 2

# The shipped weights' recipe (complete/training/recipes.py): the shipped procedural weights fine-tuned,
# every level coarsest first, then the label head and the label rule. Resumable: rerunning continues each level from its
# last checkpoint and keeps finished ones. `weights-procedural` trains those from scratch (about 3 hours
# on 2 cores); `INIT=runs/procedural make weights` then fine-tunes them instead of the shipped ones.
RUN ?= runs/cpu
INIT ?=
weights: setup
	$(BIN)/sc-train --recipe cpu --data $(DATA) --out-dir $(RUN) --resume $(if $(INIT),--init $(INIT))

PROCEDURAL_RUN ?= runs/procedural
weights-procedural: setup
	$(BIN)/sc-train --recipe procedural --data $(PROCEDURAL_DATA) --out-dir $(PROCEDURAL_RUN) --resume

# Your own scans: self-supervised pairs of each RGB-D sequence in SCANS (8 each), then the shipped
# weights' finest level fine-tuned on them with half of the crops from the labelled data of `make data`
# (the scans recipe, 300 steps). Resumable. Then: sc-reconstruct --weights $(MINE) ...
SCANS ?=
MINE ?= runs/mine
scans: setup
	@test -n "$(SCANS)" || { echo 'give the RGB-D sequence folders: make scans SCANS="scan1 scan2 ..."'; exit 2; }
	$(BIN)/sc-datagen --rgbd $(SCANS) --out-dir $(MINE)/pairs --pairs 8
	$(BIN)/sc-train --recipe scans --data $(MINE)/pairs --mix $(DATA)/train --val-dir $(DATA)/val --out-dir $(MINE) --resume

# The weights the ablations read as coarser levels, and the ones the paper's tables measure: the
# procedural weights that ship (PROCEDURAL=runs/procedural measures a run of them instead).
SHIPPED ?= complete/network/weights/cpu
PROCEDURAL ?= complete/network/weights/procedural
# The ablations of the paper's Table 1: recipes that each train one level like the procedural one with
# one thing changed (complete/training/recipes.py). Resumable like weights.
ABLATIONS ?= runs/ablation
ablations: setup
	@for name in non-autoregressive probabilistic shared one-level; do \
	  $(BIN)/sc-train --recipe ablation-$$name --data $(PROCEDURAL_DATA) --out-dir $(ABLATIONS)/$$name \
	    --coarse $(PROCEDURAL) --resume || exit 1; \
	done

# The paper's tables: every method and ablation on the held-out procedural test split, plots and
# snapshots into benchmarks/results/ (predictions and reports cached in runs/paper/), then the results
# pages in docs/.
tables: setup
	$(BIN)/pip install -q -e ".[bench]"
	PYOPENGL_PLATFORM=egl $(BIN)/python benchmarks/paper_tables.py --split-dir $(PROCEDURAL_DATA)/test --weights $(PROCEDURAL) --ablations $(ABLATIONS)
	$(BIN)/python benchmarks/results_docs.py

# Copy the trained run into the package: the weights that sc-reconstruct and Pipeline() use by default.
ship:
	@for lv in 0 1 2; do test -f $(RUN)/level$$lv.safetensors || { echo "$(RUN)/level$$lv.safetensors is missing: make weights first"; exit 2; }; done
	mkdir -p $(SHIPPED)
	cp $(RUN)/level0.safetensors $(RUN)/level0.json $(RUN)/level1.safetensors $(RUN)/level1.json \
	  $(RUN)/level2.safetensors $(RUN)/level2.json $(SHIPPED)/
	@if [ -f $(RUN)/labels.json ]; then cp $(RUN)/labels.safetensors $(RUN)/labels.json $(SHIPPED)/; \
	  else rm -f $(SHIPPED)/labels.safetensors $(SHIPPED)/labels.json; fi

clean:
	rm -rf $(VENV) *.egg-info demo.ply demo.ply.json demo.png
