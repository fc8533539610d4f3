# Two commands on a fresh machine:  `make run`  (the main job)  and  `make test`  (the tests).
# Both create .venv (reusing it when present) and install eco into it first.
PYTHON ?= python3
VENV ?= .venv
# The CPU build of PyTorch; on a CUDA machine use e.g. `make run TORCH_SPEC=torch DEVICE=cuda`.
TORCH_SPEC ?= torch==2.13.0
DEVICE ?= cpu
ARGS ?=
PYTEST_ARGS ?=
BIN := $(VENV)/bin
STAMP := $(VENV)/.eco-installed

.PHONY: install run test lint bench clean-venv

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/python -m pip install "$(TORCH_SPEC)"
	$(BIN)/python -m pip install -e ".[dev]"
	@touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(BIN)/eco run --device $(DEVICE) $(ARGS)

test: $(STAMP)
	$(BIN)/python -m pytest $(PYTEST_ARGS)

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/eco bench morph

clean-venv:
	rm -rf $(VENV)
