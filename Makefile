# lfdpipe: every target bootstraps the virtual environment it needs.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
export MPLBACKEND := Agg
# One BLAS thread is as fast as two for our sizes and much faster on a busy machine.
export OMP_NUM_THREADS := 1
export OPENBLAS_NUM_THREADS := 1
# numpy's ufuncs at the AVX2 level on every x86-64 machine: its AVX-512 loops (exp, log,
# arctan2) round differently in the last bit, and the golden files and a model's bytes
# would then depend on the machine (lfdpipe sets the same when it is imported first).
ifeq ($(shell uname -m),x86_64)
export NPY_DISABLE_CPU_FEATURES := X86_V4 AVX512_ICL AVX512_SPR
endif

.PHONY: setup setup-viewer lock test test-fast test-lerobot test-viewer test-interop test-mutants test-loops pipeline pipeline-tunnel pipeline-skim evaluate evaluate-tunnel evaluate-skim examples example-corridor example-reach example-reach-lerobot bench lint datasets clean

setup: $(STAMP)

# Exact versions from requirements/dev.lock (hashes checked), installed by uv: two fresh
# machines get the same environment. uv itself comes from the package index, at the
# version the lock names. Reinstall only when the lock or pyproject.toml changed.
UV_VERSION = $(shell sed -n 's/^uv==\([^ ]*\).*/\1/p' requirements/dev.lock)
$(STAMP): pyproject.toml requirements/dev.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check 'uv==$(UV_VERSION)'
	$(BIN)/uv pip sync --quiet --compile-bytecode --python $(BIN)/python --require-hashes requirements/dev.lock
	$(BIN)/uv pip install --quiet --python $(BIN)/python --no-deps -e .
	touch $(STAMP)

# Bytecode for lfdpipe and the tests, written before each run: with PYTHONDONTWRITEBYTECODE
# set (these machines set it) Python compiles every module again in every process, and
# the imports of one lfd process cost 7 CPU-s instead of 2.4 (site-packages are compiled
# at install, --compile-bytecode). Only changed files are compiled again.
BYTECODE = $(BIN)/python -m compileall -q lfdpipe tests

# `lfd view`'s Rerun SDK (requirements/viewer.lock, the versions dev.lock pins for what they
# share): 530 MB with its viewer binary, so it is installed on demand, not by make setup.
# A new make setup (uv pip sync) removes it; the stamp is then older and this reinstalls.
VIEWER := $(VENV)/.viewer
setup-viewer: $(VIEWER)
$(VIEWER): requirements/viewer.lock $(STAMP)
	$(BIN)/uv pip install --quiet --compile-bytecode --python $(BIN)/python --require-hashes -r requirements/viewer.lock
	touch $@

# The real lerobot package, in its own environment beside .venv (numpy < 2.3, torch: see
# requirements/lerobot.in), for the test that loads `lfd export lerobot`'s datasets.
LEROBOT := .venv-lerobot
$(LEROBOT)/.installed: requirements/lerobot.lock $(STAMP)
	$(BIN)/uv venv --quiet --allow-existing --python $(BIN)/python $(LEROBOT)
	$(BIN)/uv pip sync --quiet --python $(LEROBOT)/bin/python --require-hashes requirements/lerobot.lock
	touch $@

# Refresh the locks: the newest versions pyproject.toml's bounds allow (the viewer's lock
# keeps dev.lock's versions of the packages both hold).
lock: $(STAMP)
	$(BIN)/uv pip compile --quiet --upgrade pyproject.toml --extra dev --extra dask \
	  --python-version 3.11 --generate-hashes --custom-compile-command "make lock" \
	  -o requirements/dev.lock
	$(BIN)/uv pip compile --quiet --upgrade pyproject.toml --extra viewer -c requirements/dev.lock \
	  --no-emit-package lfdpipe --python-version 3.11 --generate-hashes \
	  --custom-compile-command "make lock" -o requirements/viewer.lock
	$(BIN)/uv pip compile --quiet --upgrade requirements/lerobot.in --python-version 3.11 \
	  --generate-hashes --custom-compile-command "make lock" -o requirements/lerobot.lock

# The suite on both cores (pytest-xdist, a module per worker at a time; the sample runs are built once);
# the slowest tests are listed at the end: the suite's time is a budget (6 minutes). The
# interop checks (markers lerobot, viewer) are not collected here: make test-interop.
test: $(STAMP)
	@$(BYTECODE)
	$(BIN)/python -m pytest -q -n 2 --dist loadscope --durations=15

# The real lerobot loads lfd export lerobot's datasets (builds .venv-lerobot: torch, 8 GB, beside .venv).
test-lerobot: $(STAMP) $(LEROBOT)/.installed
	@$(BYTECODE)
	LFD_LEROBOT_PYTHON=$(CURDIR)/$(LEROBOT)/bin/python $(BIN)/python -m pytest -q -m lerobot

# lfd view's recordings read back with the Rerun SDK (installs it: make setup-viewer).
test-viewer: $(STAMP) $(VIEWER)
	@$(BYTECODE)
	$(BIN)/python -m pytest -q -m viewer

# The heavy interop checks, each in its own environment; .ci/run runs them after make test.
test-interop: test-lerobot test-viewer

# Every config mutant of corridor and reach that loads, driven through lfd run: it runs or
# stops with a one-line error, never an internal one (tests/test_mutant_runs.py; minutes).
test-mutants: $(STAMP)
	@$(BYTECODE)
	$(BIN)/python -m pytest -q -n 2 --dist load -m mutants --durations=5

# The supervisor loops run from their weak starts over several rounds, end to end (skim's
# records its demonstrations and corrections in the dross physics; tests/stages/
# test_improve_skim.py; minutes): beside make test, which runs one round of every loop.
# With them the long runs (marker long): the tunnel's evaluation as a reactive config in
# PyBullet and the sample logs regenerated byte for byte - make test's budget is 6 minutes.
test-loops: $(STAMP)
	@$(BYTECODE)
	$(BIN)/python -m pytest -q -n 2 --dist load -m "loops or long" --durations=5

# The suite without the long end-to-end runs (marked slow): for the edit-test loop.
test-fast: $(STAMP)
	@$(BYTECODE)
	$(BIN)/python -m pytest -q -n 2 --dist loadscope -m "not slow and not lerobot and not viewer and not mutants and not loops"

# The main job: every stage, on the sample datasets (lfd run skips the stages that are up
# to date), with each config's own evaluation: every headline row, on fewer scenes where
# the full evaluation costs minutes (each report says how many it used). The two tasks
# are independent and run side by side, one core each (executor.workers=1). No output
# sync: make's works per recipe command (the whole lfd run), so each line of lfd run
# (prefixed with its config's name, flushed as printed) reaches the terminal at once.
pipeline: $(STAMP)
	@$(BYTECODE)
	@$(MAKE) --no-print-directory -j2 pipeline-tunnel pipeline-skim
	@echo "reports: runs/tunnel/06_report/report.html runs/skim/06_report/report.html"

# lfd prints its progress on stderr; here it is the target's output (2>&1): make pipeline >
# log keeps every line.
pipeline-tunnel pipeline-skim: pipeline-%: $(STAMP)
	@$(BIN)/lfd run configs/$*.toml --set executor.workers=1 2>&1

# The exhaustive evaluation: each config's [evaluate.full] (every policy variant on every
# scene, the whole pace sweep, ...), on the executor's two workers, one task after the
# other, into runs/<task>-full/ (the same report sections with all scenes).
evaluate: $(STAMP)
	@$(BYTECODE)
	@$(MAKE) --no-print-directory evaluate-tunnel evaluate-skim
	@echo "reports: runs/tunnel-full/06_report/report.html runs/skim-full/06_report/report.html"

evaluate-tunnel evaluate-skim: evaluate-%: $(STAMP)
	@$(BIN)/lfd run configs/$*.toml --evaluate full --run-dir runs/$*-full 2>&1

# The examples of the general families (configs only, no learning code of their own);
# reach-lerobot learns the reach task from a LeRobot v3 dataset instead of ROS logs.
examples: $(STAMP)
	@$(BYTECODE)
	@$(MAKE) --no-print-directory -j2 example-corridor example-reach example-reach-lerobot
	@echo "reports: runs/corridor/06_report/report.html runs/reach/06_report/report.html runs/reach-lerobot/06_report/report.html"

example-corridor example-reach example-reach-lerobot: example-%: $(STAMP)
	@$(BIN)/lfd run configs/$*.toml 2>&1

bench: $(STAMP)
	@$(BYTECODE)
	@for f in tests/bench/bench_*.py; do echo "== $$f"; $(BIN)/python $$f || exit 1; done

lint: $(STAMP)
	$(BIN)/ruff check lfdpipe tests examples
	$(BIN)/ruff format --check lfdpipe tests examples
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
