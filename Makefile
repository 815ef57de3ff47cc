# fiberhand: the front door. `make demo` and `make test` work on a fresh
# machine; they install what they need (a venv for the host package, Debian
# packages through apt-get when missing).

PYTHON ?= python3
VENV := build/venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: all demo test test-host test-firmware firmware lint bench setup clean help

all: test

help:
	@echo "make demo   - run the main job on the built-in default dataset"
	@echo "make test   - install what is needed and run every test suite and check"
	@echo "              (host pytest, firmware ctest, ruff, mypy)"
	@echo "make setup  - only create build/venv with the host package"
	@echo "make bench  - time the firmware's x86 stages beside the float reference"
	@echo "make firmware - only build the x86 firmware (build/firmware-host)"
	@echo "make clean  - remove build/"

setup: $(STAMP)

# $(STAMP) = host package installed + protobuf code generated; everything that
# needs the package depends on it.
PIP_STAMP := $(VENV)/.pip-stamp
PROTO_FILES := $(sort $(shell find proto -name '*.proto'))
CODEGEN := host/fiberhand/recording/codegen.py
PB_MANIFEST := host/fiberhand/recording/_pb/MANIFEST.json

# The venv is rebuilt when the package's dependencies change.
$(PIP_STAMP): host/pyproject.toml
	@$(PYTHON) -c "import venv, ensurepip" 2>/dev/null || { \
	  echo "installing python3-venv"; apt-get update -qq && apt-get install -y -qq python3-venv; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e 'host[dev]'
	@touch $@

# Python protobuf classes from proto/ (gitignored), regenerated when a .proto,
# the generator or the pinned tools change; host/fiberhand/recording/README.md.
$(PB_MANIFEST): $(PIP_STAMP) $(PROTO_FILES) $(CODEGEN)
	$(PY) $(CODEGEN)

$(STAMP): $(PIP_STAMP) $(PB_MANIFEST)
	@touch $@

demo: $(STAMP) firmware
	$(VENV)/bin/fiberhand demo --out build/demo

test: test-firmware test-host lint

# The host tests replay sessions through the x86 firmware (fh_replay).
test-host: $(STAMP) firmware
	cd host && ../$(PY) -m pytest

# Firmware, x86-64 host build (firmware/README.md): cmake + GoogleTest via ctest.
FW_BUILD := build/firmware-host
FW_TOOLS := cmake g++ libgtest-dev libeigen3-dev nanopb libnanopb-dev
firmware:
	@command -v cmake >/dev/null && command -v g++ >/dev/null && \
	  test -f /usr/include/gtest/gtest.h && test -d /usr/include/eigen3 && \
	  command -v nanopb_generator.py >/dev/null && test -f /usr/include/pb.h || { \
	  echo "installing $(FW_TOOLS)"; apt-get update -qq && apt-get install -y -qq $(FW_TOOLS); }
	cmake -S firmware -B $(FW_BUILD) -DCMAKE_BUILD_TYPE=Release
	cmake --build $(FW_BUILD) -j2

test-firmware: firmware
	ctest --test-dir $(FW_BUILD) --output-on-failure

# Benchmarks (tools/bench/bench.py): firmware x86 vs the float reference, side by side.
bench: $(STAMP) firmware
	$(PY) tools/bench/bench.py

lint: $(STAMP)
	$(PY) -m ruff check --config host/pyproject.toml host tools
	$(PY) -m mypy --config-file host/pyproject.toml host/fiberhand tools

clean:
	rm -rf build host/fiberhand/recording/_pb

# Independent peer check against Meta's Momentum (issue 3 §5; tools/peer_check/README.md).
# Optional, never part of `make test`: it builds its own build/peer-venv with Python
# 3.12/3.13 and pymomentum-core (~350 MB). PEER_ARGS passes options to the script.
PEER_VENV := build/peer-venv
.PHONY: peer-check
peer-check:
	$(PYTHON) tools/peer_check/peer_venv.py $(PEER_VENV)
	$(PEER_VENV)/bin/python tools/peer_check/peer_check.py $(PEER_ARGS)
