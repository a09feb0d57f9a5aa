# steerlab: `make run` sets up and runs the lab, `make test` sets up and runs the suite.
# Both install exactly the versions (and hashes) in requirements.lock; `make lock` refreshes it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements.lock
# The platform the lock is resolved for: CPython 3.11 on 64-bit Linux (what the lab PCs,
# the Dockerfile and CI run).
LOCK_TARGET := --python-version 3.11 --python-platform x86_64-unknown-linux-gnu

.PHONY: run test lint bench chromium clean lock lock-upgrade study-hash

$(STAMP): pyproject.toml $(LOCK)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --require-hashes --no-deps -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/steerlab run

test: $(STAMP) chromium
	$(BIN)/ruff check .
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

# Add what pyproject.toml asks for and the lock lacks, keeping every other pin.
lock: $(STAMP)
	$(BIN)/uv pip compile pyproject.toml requirements-build.in --extra dev --generate-hashes \
	  $(LOCK_TARGET) --quiet --output-file $(LOCK)

# Move every pin to the newest version pyproject.toml allows (a results-relevant change:
# rerun `make study-hash` and say so in CHANGELOG.md).
lock-upgrade: $(STAMP)
	$(BIN)/uv pip compile pyproject.toml requirements-build.in --extra dev --generate-hashes \
	  $(LOCK_TARGET) --quiet --upgrade --output-file $(LOCK)

# Rewrite the checked-in hash of the small in-silico study (after a change that alters
# results on purpose; add a line to CHANGELOG.md).
study-hash: $(STAMP)
	$(BIN)/python -m tests.reference.study_hash --update

# Browser tests drive Debian's Chromium; install it when missing (we run as root here).
chromium:
	@command -v chromium >/dev/null 2>&1 || test -x /usr/bin/chromium || \
	  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; }

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
