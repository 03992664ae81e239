# lfdpipe: every target bootstraps the virtual environment it needs.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
export MPLBACKEND := Agg
# One BLAS thread is as fast as two for our sizes and much faster on a busy machine.
export OMP_NUM_THREADS := 1
export OPENBLAS_NUM_THREADS := 1

.PHONY: setup lock test test-fast pipeline pipeline-tunnel pipeline-skim examples example-corridor example-reach example-reach-lerobot bench lint datasets clean

setup: $(STAMP)

# Exact versions from requirements/dev.lock (hashes checked), installed by uv: two fresh
# machines get the same environment. uv itself comes from the package index, at the
# version the lock names. Reinstall only when the lock or pyproject.toml changed.
UV_VERSION = $(shell sed -n 's/^uv==\([^ ]*\).*/\1/p' requirements/dev.lock)
$(STAMP): pyproject.toml requirements/dev.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check 'uv==$(UV_VERSION)'
	$(BIN)/uv pip sync --quiet --python $(BIN)/python --require-hashes requirements/dev.lock
	$(BIN)/uv pip install --quiet --python $(BIN)/python --no-deps -e .
	touch $(STAMP)

# The real lerobot package, in its own environment (numpy < 2.3, torch: see
# requirements/lerobot.in), for the test that loads `lfd export lerobot`'s datasets.
LEROBOT := $(VENV)/lerobot
$(LEROBOT)/.installed: requirements/lerobot.lock $(STAMP)
	$(BIN)/uv venv --quiet --allow-existing --python $(BIN)/python $(LEROBOT)
	$(BIN)/uv pip sync --quiet --python $(LEROBOT)/bin/python --require-hashes requirements/lerobot.lock
	touch $@

# Refresh the locks: the newest versions pyproject.toml's bounds allow.
lock: $(STAMP)
	$(BIN)/uv pip compile --quiet --upgrade pyproject.toml --extra dev --extra viewer --extra dask \
	  --python-version 3.11 --generate-hashes --custom-compile-command "make lock" \
	  -o requirements/dev.lock
	$(BIN)/uv pip compile --quiet --upgrade requirements/lerobot.in --python-version 3.11 \
	  --generate-hashes --custom-compile-command "make lock" -o requirements/lerobot.lock

# The slowest tests are listed at the end: the suite's time is a budget (6 minutes).
test: $(STAMP) $(LEROBOT)/.installed
	LFD_LEROBOT_PYTHON=$(LEROBOT)/bin/python $(BIN)/python -m pytest -q --durations=12

# The suite without the long end-to-end runs (marked slow): for the edit-test loop.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

# The main job: every stage, on the sample datasets (lfd run skips the stages that are up
# to date). The two tasks are independent and run side by side, one core each; their
# lines (each prefixed with its config's name) appear as they happen, and each run ends
# with its report's headline numbers.
pipeline: $(STAMP)
	@$(MAKE) --no-print-directory -j2 --output-sync=line pipeline-tunnel pipeline-skim
	@echo "reports: runs/tunnel/06_report/report.html runs/skim/06_report/report.html"

# The tunnel run also drives its policy variants (the paper's policy, and the shipped
# one without each hand-built part) for the report's ablation table, ~100 s more.
TUNNEL_VARIANTS := ["paper", "gmr_action", "no_committed_turns", "no_transition_table", "no_hold", "no_lane_keeping", "no_limiter", "no_junction_creep", "no_width_adapt"]

# One process each (executor.workers=1): the two tasks already fill the two cores.
pipeline-tunnel: $(STAMP)
	$(BIN)/lfd run configs/tunnel.toml --set executor.workers=1 --set 'reproduce.variants=$(TUNNEL_VARIANTS)'

pipeline-skim: $(STAMP)
	$(BIN)/lfd run configs/skim.toml --set executor.workers=1

# The examples of the general families (configs only, no learning code of their own);
# reach-lerobot learns the reach task from a LeRobot v3 dataset instead of ROS logs.
examples: $(STAMP)
	@$(MAKE) --no-print-directory -j2 --output-sync=line example-corridor example-reach example-reach-lerobot
	@echo "reports: runs/corridor/06_report/report.html runs/reach/06_report/report.html runs/reach-lerobot/06_report/report.html"

example-corridor example-reach example-reach-lerobot: example-%: $(STAMP)
	$(BIN)/lfd run configs/$*.toml

bench: $(STAMP)
	@for f in tests/bench/bench_*.py; do echo "== $$f"; $(BIN)/python $$f || exit 1; done

lint: $(STAMP)
	$(BIN)/ruff check lfdpipe tests
	$(BIN)/ruff format --check lfdpipe tests
	$(BIN)/mypy

# Regenerate the sample datasets byte-for-byte from configs and seeds.
datasets: $(STAMP)
	$(BIN)/lfd synth configs/tunnel.toml
	$(BIN)/lfd synth configs/skim.toml
	$(BIN)/lfd synth configs/corridor.toml
	$(BIN)/lfd synth configs/reach.toml
	@# the LeRobot sample: the reach run's segmented demonstrations, exported
	$(BIN)/lfd run configs/reach.toml
	rm -rf datasets/reach-lerobot
	$(BIN)/lfd export lerobot configs/reach.toml --out datasets/reach-lerobot

clean:
	rm -rf runs .pytest_cache .mypy_cache .ruff_cache build *.egg-info
