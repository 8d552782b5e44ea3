# Set-up and the two entry points of the README. Everything installs into .venv.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint clean bytecode chromium docker-tools

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	# CPU build of torch pinned here (a loose torch requirement pulls a multi-GB CUDA build)
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[dev,evo,view]'
	touch $(STAMP)

# Our modules' bytecode, as `pip install` (non-editable) writes it: the editable install
# leaves it to the interpreter, which does not write it where PYTHONDONTWRITEBYTECODE is
# set (as on these machines), so every agent compiled 33 modules from source at start
# (35 ms). compileall only recompiles what changed.
bytecode: $(STAMP)
	$(BIN)/python -m compileall -q swarm_runtime agents estimator

demo: bytecode
	$(BIN)/swarm run scenarios/demo.yaml

# Headless Chromium for the live view's screenshot test (tests/swarm_runtime/view): apt-get
# installs Debian's chromium when it is missing and we are root with apt-get (CI); elsewhere
# nothing is installed and that one test skips, saying why.
chromium:
	@command -v chromium >/dev/null 2>&1 || [ "$$(id -u)" != 0 ] || ! command -v apt-get >/dev/null \
		|| { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; }

# tests/integration/test_docker.py needs Docker, docker-compose and debootstrap: installed
# here with apt-get when missing and root (CI's fresh machine); elsewhere the test skips.
docker-tools:
	docker/ensure-tools.sh

test: bytecode chromium docker-tools
	$(BIN)/ruff check swarm_runtime agents estimator tests benchmarks
	$(BIN)/ruff format --check swarm_runtime agents estimator tests benchmarks
	$(BIN)/mypy
	$(BIN)/pytest -q

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache
