# midsole — virtual running-shoe studies.
# `make study` runs the default study end to end, `make test` the test suite.

CARGO   ?= cargo
STUDY   ?= pipeline/study.toml
STAGE   ?=
# The study binary's Cargo profile (Cargo.toml: `study` is the release build optimised
# as one unit, the same bits, a few per cent faster; `release` rebuilds quicker).
PROFILE ?= study
BIN     := $(CARGO) run --profile $(PROFILE) --quiet --

.PHONY: setup build study quick stage status test bench fmt clippy clean-unreferenced

# System packages (IPOPT + MUMPS, build tools). Idempotent; no-op when present.
setup:
	@scripts/setup.sh

build: setup
	$(CARGO) build --profile $(PROFILE)

study: build
	$(BIN) run --study $(STUDY)

# The CI-sized study.
quick: build
	$(BIN) run --study pipeline/quick.toml

# Re-run one stage and what it needs:  make stage STAGE=fit_contact
stage: build
	@test -n "$(STAGE)" || (echo "usage: make stage STAGE=name" && exit 2)
	$(BIN) run --study $(STUDY) --stage $(STAGE)

status: build
	$(BIN) status --study $(STUDY)

# Everything is built once, in release (solver tests in debug would crawl).
test: setup
	$(CARGO) test --release

bench: setup
	$(CARGO) bench

fmt:
	$(CARGO) fmt --all

clippy: setup
	$(CARGO) clippy --release --all-targets -- -D warnings

clean-unreferenced: build
	$(BIN) clean --unreferenced
