# Tandem: `make demo` runs vehicle and tower on the embedded simulated world;
# `make test` runs every test. Both install missing system packages first.
SHELL := /bin/bash
export CARGO_TARGET_DIR ?= /var/tmp/tandem-target
CARGO ?= cargo

.PHONY: deps demo test lint bench bench-latency bench-deadman bench-sim bench-can link

deps:
	@scripts/install-deps.sh

demo: deps
	$(CARGO) build --release --bins
	TANDEM_BIN_DIR=$(CARGO_TARGET_DIR)/release $(CARGO_TARGET_DIR)/release/tandem-demo

test: deps
	$(CARGO) build --bins
	$(CARGO) nextest run --workspace --no-fail-fast
	TANDEM_BIN_DIR=$(CARGO_TARGET_DIR)/debug tests/python/run.sh

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings

bench: bench-latency bench-deadman bench-sim bench-can

bench-latency: deps
	$(CARGO) build --release --bins
	TANDEM_BIN_DIR=$(CARGO_TARGET_DIR)/release $(CARGO_TARGET_DIR)/release/tandem-bench latency --commands 5000

bench-deadman: deps
	$(CARGO) build --release --bins
	TANDEM_BIN_DIR=$(CARGO_TARGET_DIR)/release $(CARGO_TARGET_DIR)/release/tandem-bench deadman --kills 20

bench-sim: deps
	$(CARGO) build --release --bin vehicle
	$(CARGO_TARGET_DIR)/release/vehicle simulate --bench

bench-can: deps
	$(CARGO) build --release --bin vehicle
	$(CARGO_TARGET_DIR)/release/vehicle can bench --cycles 3000

PROFILE ?= 5g-good
link: deps
	$(CARGO) build --release --bins
	TANDEM_BIN_DIR=$(CARGO_TARGET_DIR)/release $(CARGO_TARGET_DIR)/release/tandem-link --profile $(PROFILE)
