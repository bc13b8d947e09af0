# Quick start (fresh Debian/Ubuntu machine):
#   make demo   # system libraries, a virtualenv with CPU torch and the package, then the demo scan
#   make test   # the same setup, then the test suite
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
TORCH_SPEC ?= torch==2.13.0
APT_PACKAGES := libusb-1.0-0 libgomp1 libegl1 libegl-mesa0 libgl1-mesa-dri

.PHONY: setup system venv demo test bench data weights ship ablations tables clean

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
	$(BIN)/pip install -q -e ".[test]"

setup: system venv

demo: setup
	$(BIN)/sc-reconstruct --demo --out demo.ply --snapshot demo.png --force

test: setup
	PYOPENGL_PLATFORM=egl SC_REQUIRE_OFFSCREEN=1 $(BIN)/python -m pytest -q

bench: setup
	$(BIN)/python benchmarks/bench_fusion.py
	$(BIN)/python benchmarks/bench_datagen.py
	$(BIN)/python benchmarks/bench_completion.py

# The training data of the shipped weights (issue 12): fixed seeds; the test split's seed (7) is
# used by nothing else. Resumable: rerunning skips finished scenes.
DATA ?= data
TRAIN_SCENES ?= 300
data: setup
	$(BIN)/sc-datagen --out $(DATA)/train --scenes $(TRAIN_SCENES) --seed 0 --split train --workers 2
	$(BIN)/sc-datagen --out $(DATA)/val --scenes 30 --seed 1 --split val --workers 2
	$(BIN)/sc-datagen --out $(DATA)/test --scenes 30 --seed 7 --split test --workers 2

# Train the cpu preset, coarsest level first (finer levels read the coarser levels' predictions).
# Resumable: rerunning continues each level from its last checkpoint; a finished level is kept.
RUN ?= runs/cpu
STEPS2 ?= 2500
STEPS1 ?= 1500
STEPS0 ?= 1200
# Level 0 trains on crops as tall as the tallest scene (4.7 cm: the data's 3 m crops stop below the
# top of most grids); at 18.8 cm full-height crops did worse on whole val scenes (README model card).
FLAGS0 ?= --full-height
SELF_FEED ?= 0.5
weights: setup
	@for spec in 2:$(STEPS2) 1:$(STEPS1) 0:$(STEPS0); do lv=$${spec%%:*}; steps=$${spec##*:}; \
	  if [ -f $(RUN)/level$$lv.safetensors ]; then echo "level $$lv: done ($(RUN)/level$$lv.safetensors)"; continue; fi; \
	  resume=$$( [ -f $(RUN)/level$$lv/checkpoint.pt ] && echo --resume ); \
	  flags=$$( [ $$lv = 0 ] && echo $(FLAGS0) ); \
	  $(BIN)/sc-train --data $(DATA) --level $$lv --preset cpu --out $(RUN) --steps $$steps --seed 0 --self-feed $(SELF_FEED) \
	    $$flags $$resume || exit 1; \
	done
	@grep -q '"decode"' $(RUN)/level0.json || $(BIN)/sc-calibrate --weights $(RUN) --data $(DATA)/val --max-scenes 15

# The ablations of issue 13, each trained like the shipped level (same data, seed and steps) with one
# thing changed; the shipped run is the "autoreg., deterministic, per-group, 3 levels" row. At level 1
# (9.4 cm, reading the shipped level 2): non-autoregressive, probabilistic (32 bins), shared weights.
# The hierarchy is ablated where it ends, at level 0: "1 level" is level 0 trained alone against the
# shipped 3 levels. Resumable like weights.
ABLATIONS ?= runs/ablation
# The weights the ablations read as coarser levels, and the ones the tables measure: those that ship
# (`make ship` copies a run there; SHIPPED=runs/cpu measures a run before it ships).
SHIPPED ?= complete/models/cpu
ablations: setup
	@for spec in "1:non-autoregressive:--non-autoregressive" \
	    "1:probabilistic:--tdf-head probabilistic --self-feed $(SELF_FEED)" \
	    "1:shared:--shared-weights --self-feed $(SELF_FEED)" \
	    "0:one-level:--no-hierarchy --self-feed $(SELF_FEED) $(FLAGS0)"; do \
	  lv=$${spec%%:*}; rest=$${spec#*:}; name=$${rest%%:*}; flags=$${rest#*:}; out=$(ABLATIONS)/$$name; \
	  steps=$$( [ $$lv = 0 ] && echo $(STEPS0) || echo $(STEPS1) ); \
	  if [ -f $$out/level$$lv.safetensors ]; then echo "$$name: done ($$out/level$$lv.safetensors)"; continue; fi; \
	  resume=$$( [ -f $$out/level$$lv/checkpoint.pt ] && echo --resume ); \
	  $(BIN)/sc-train --data $(DATA) --level $$lv --preset cpu --out $$out --coarse $(SHIPPED) --steps $$steps --seed 0 \
	    $$flags $$resume || exit 1; \
	done

# The paper's tables (issue 13): every method and ablation on the held-out test split, plots and
# snapshots into benchmarks/results/ (predictions and reports cached in runs/paper/).
tables: setup
	$(BIN)/pip install -q -e ".[bench]"
	PYOPENGL_PLATFORM=egl $(BIN)/python benchmarks/paper_tables.py --data $(DATA)/test --weights $(SHIPPED) --ablations $(ABLATIONS)

# Copy the trained run into the package: the weights that sc-reconstruct and Pipeline() use by default.
ship:
	@for lv in 0 1 2; do test -f $(RUN)/level$$lv.safetensors || { echo "$(RUN)/level$$lv.safetensors is missing: make weights first"; exit 2; }; done
	mkdir -p complete/models/cpu
	cp $(RUN)/level0.safetensors $(RUN)/level0.json $(RUN)/level1.safetensors $(RUN)/level1.json \
	  $(RUN)/level2.safetensors $(RUN)/level2.json complete/models/cpu/

clean:
	rm -rf $(VENV) *.egg-info demo.ply demo.ply.json demo.png
