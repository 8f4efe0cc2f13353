# Two entry points (see README): `make reproduce` and `make test`.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
# `make reproduce` regenerates the published artefacts from the shipped policies (no training), with the paper
# preset's evaluation protocol (every Table 2 setting, 100 episodes per seed, 100 scripted-reference episodes);
# `make reproduce POLICIES=` trains the quick preset's policies from scratch instead (~20 min here; PRESET=paper:
# ~7 h here).
POLICIES ?= results/policies
PRESET ?= $(if $(POLICIES),paper,quick)

.PHONY: reproduce test install bench soak clean

$(BIN)/plmr: pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV) || python3 -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# CPU build of torch first (a loose range would pull a multi-GB CUDA build).
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(BIN)/plmr

install: $(BIN)/plmr

reproduce: install
	$(BIN)/plmr reproduce all --preset $(PRESET) --out results $(if $(POLICIES),--policies $(POLICIES))

test: install
	$(BIN)/python -m pytest -q

# Not part of `make test`: every env under random and adversarial actions, 10^6 steps each (hours).
SOAK_STEPS ?= 1000000
soak: install
	$(BIN)/python experiments/soak.py --steps $(SOAK_STEPS) --out soak.json

bench: install
	$(BIN)/plmr bench env
	$(BIN)/plmr bench train

clean:
	rm -rf $(VENV) build *.egg-info
