# slipmpc developer tasks. `make` alone lists them.
.DEFAULT_GOAL := help
SHELL := /bin/bash

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# Extras installed with the wheel for development and CI (torch lives in `train`).
EXTRAS ?= train,test,dev
SOURCES := $(shell find rust python -type f -not -path '*/__pycache__/*') Cargo.toml Cargo.lock pyproject.toml README.md
STAMP := $(VENV)/.installed

.PHONY: help venv wheel install test test-rust test-python lint bench clean

help: ## List the targets
	@grep -hE '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "} {printf "  make %-12s %s\n", $$1, $$2}'

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip "maturin>=1.9,<2"

venv: $(BIN)/python ## Create .venv with the build tools

$(STAMP): $(BIN)/python $(SOURCES)
	rm -rf dist
	$(BIN)/maturin build --release --out dist
	wheel=$$(ls dist/slipmpc-*.whl) && \
	  $(BIN)/pip install --quiet "$$wheel[$(EXTRAS)]" && \
	  $(BIN)/pip install --quiet --force-reinstall --no-deps "$$wheel"
	touch $@

wheel: $(STAMP) ## Build the release wheel into dist/ and install it (with extras) into .venv

install: $(STAMP) ## Same as wheel

test-rust: ## Rust unit and property tests
	cargo test --quiet

test-python: $(STAMP) ## pytest against the installed wheel
	$(BIN)/python -m pytest

test: test-rust test-python ## Set up everything and run the whole test suite (Rust + Python)

lint: $(STAMP) ## cargo fmt/clippy, ruff, and the .pyi stub checked against the compiled module
	cargo fmt --check
	cargo clippy --quiet --all-targets -- -D warnings
	cargo clippy --quiet --all-targets --features python -- -D warnings
	$(BIN)/ruff check python tests benches
	$(BIN)/ruff format --check python tests benches
	$(BIN)/python -m mypy.stubtest slipmpc._core

BENCH_MODELS := target/bench-models

$(BENCH_MODELS)/actp_encode.onnx: $(STAMP)
	$(BIN)/python -c "from slipmpc.models.export import export_random; export_random('$(BENCH_MODELS)', hidden=200)"

bench: $(STAMP) $(BENCH_MODELS)/actp_encode.onnx ## Criterion latency benches (cargo bench; shipped models, else random paper-size ones)
	cargo bench --bench modulation
	cargo bench --bench controller

bench-python: $(STAMP) ## Python benchmark: Rust step vs trust-constr and numpy CEM peers (JSON in target/)
	$(BIN)/python benches/bench_controller.py --json target/bench_controller.json

clean: ## Remove build outputs and the venv
	rm -rf target dist $(VENV)
