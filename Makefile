# Tandem: `make demo` runs vehicle and tower on the embedded simulated world;
# `make test` runs every test. Both install missing system packages first.
SHELL := /bin/bash
export CARGO_TARGET_DIR ?= /var/tmp/tandem-target
CARGO ?= cargo

.PHONY: deps demo demo-assist test lint bench bench-overlay bench-latency bench-deadman bench-sim bench-can bench-planner bench-media experiment experiment-variants link netem-test netem-repeat

deps:
	@scripts/install-deps.sh

demo: deps
	$(CARGO) build --release --bins
	TANDEM_BIN_DIR=$(CARGO_TARGET_DIR)/release $(CARGO_TARGET_DIR)/release/tandem-demo

# The assistance story: blocked-lane, a request, the virtual operator passes
# and hands back; plot in reports/demo-assist.png.
demo-assist: deps
	$(CARGO) build --release --bins
	TANDEM_BIN_DIR=$(CARGO_TARGET_DIR)/release $(CARGO_TARGET_DIR)/release/tandem-demo --assist

# Skips of `make test` (the Python suite's), repeated with nextest's ignored
# cases as its last lines: a skip is not a pass. A failing suite still fails.
SKIP_FILE := $(CARGO_TARGET_DIR)/make-test-skips.txt
test: deps
	$(CARGO) build --bins
	@rm -f $(SKIP_FILE)
	$(CARGO) nextest run --workspace --no-fail-fast
	@status=0; TANDEM_BIN_DIR=$(CARGO_TARGET_DIR)/debug TANDEM_SKIP_FILE=$(SKIP_FILE) tests/python/run.sh || status=$$?; \
	CARGO="$(CARGO)" scripts/test-skips.sh $(SKIP_FILE); exit $$status

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings

bench: bench-latency bench-deadman bench-sim bench-can bench-planner bench-media bench-overlay

bench-latency: deps
	$(CARGO) build --release --bins
	TANDEM_BIN_DIR=$(CARGO_TARGET_DIR)/release $(CARGO_TARGET_DIR)/release/tandem-bench latency --commands 5000

# Glass-to-glass video latency on loopback, 1 and 3 cameras at 640x360@30,
# with the vehicle's and tower's CPU use.
bench-media: deps
	$(CARGO) build --release --bins
	TANDEM_BIN_DIR=$(CARGO_TARGET_DIR)/release $(CARGO_TARGET_DIR)/release/tandem-bench media --cameras 1,3 --seconds 30

# The tower's drawing per frame: objects into a camera picture, the bird's-eye view.
bench-overlay: deps
	$(CARGO) build --release --bin tandem-bench
	taskset -c 1 $(CARGO_TARGET_DIR)/release/tandem-bench overlay --objects 4,20 --frames 300

bench-deadman: deps
	$(CARGO) build --release --bins
	TANDEM_BIN_DIR=$(CARGO_TARGET_DIR)/release $(CARGO_TARGET_DIR)/release/tandem-bench deadman --kills 20

bench-sim: deps
	$(CARGO) build --release --bin vehicle
	$(CARGO_TARGET_DIR)/release/vehicle simulate --bench

# Planning cycle and QP times of T-MPC++ (4 guided + fallback) and LMPCC at
# 4 crossing pedestrians, same seeds.
bench-planner: deps
	$(CARGO) build --release --bins
	$(CARGO_TARGET_DIR)/release/tandem-bench stalls --seconds 30
	$(CARGO_TARGET_DIR)/release/vehicle experiment --scenario crossing --pedestrians 4 --runs 10 --planners lmpcc,tmpc --out reports/bench-planner
	$(CARGO_TARGET_DIR)/release/vehicle experiment --scenario crossing --pedestrians 4 --runs 10 --planners lmpcc,tmpc --timing-repeats 3 --out reports/bench-planner-fastest

# The paper's Table I on the tuning seeds (1-25: for development), then the
# acceptance on the evaluation seeds (1001-1100, never tuned on) and the
# held-back scenario variants (first 25 evaluation seeds). Seed sets and the
# compute delay: [experiment] in config/vehicle.toml.
EXP = $(CARGO_TARGET_DIR)/release/vehicle experiment
EVAL_PLANNERS = autoware,lmpcc,tmpc
experiment: deps
	$(CARGO) build --release --bins
	$(EXP) --scenario crossing --pedestrians 0,2,4 --seeds tuning --runs 25 --planners autoware,lmpcc,tmpc-nofallback,tmpc --out reports/experiments/crossing-tuning
	$(EXP) --scenario crossing --pedestrians 0,4 --seeds evaluation --planners $(EVAL_PLANNERS) --out reports/experiments/crossing-evaluation
	$(MAKE) experiment-variants

experiment-variants:
	$(EXP) --scenario crossing --pedestrians 6,8 --seeds evaluation --runs 25 --planners $(EVAL_PLANNERS) --out reports/experiments/crossing-dense-evaluation
	for v in fast diagonal pause cyclist; do \
	  $(EXP) --scenario crossing-$$v --pedestrians 4 --seeds evaluation --runs 25 --planners $(EVAL_PLANNERS) --out reports/experiments/crossing-$$v-evaluation || exit 1; \
	done

bench-can: deps
	$(CARGO) build --release --bin vehicle
	$(CARGO_TARGET_DIR)/release/vehicle can bench --cycles 3000

# The network-degradation suite alone (also part of `make test`): the link
# model and profiles, the emulator measured, and every profile with the real
# binaries. Without root, /dev/net/tun or ip netns the cases are skipped and
# the first line says which is missing.
netem-test: deps
	$(CARGO) build --bins
	$(CARGO_TARGET_DIR)/debug/tandem-link --check
	$(CARGO) nextest run -p tandem-tests --no-fail-fast --lib --test link_profiles --test link_emulation --test degradation

# 5g-good and handover RUNS times each (release binaries): SafeStops and the
# largest command gaps per run, and how many runs had no false SafeStop.
RUNS ?= 20
netem-repeat: deps
	$(CARGO) build --release --bins
	scripts/netem-repeat.sh $(RUNS) $(TOWER_SET)

PROFILE ?= 5g-good
link: deps
	$(CARGO) build --release --bins
	TANDEM_BIN_DIR=$(CARGO_TARGET_DIR)/release $(CARGO_TARGET_DIR)/release/tandem-link --profile $(PROFILE) $(if $(VIDEO),--video)
