# One image for every process of the swarm: router, world, agents, monitor, recorder.
# Build context = the repository root (see docker/compose.yaml and docker/README.md):
#   docker build -f docker/Dockerfile -t swarm-runtime:0.1.0 .
# Without an image registry, the base comes from docker/build-base.sh (Debian's packages):
#   docker build -f docker/Dockerfile --build-arg BASE="$(docker/build-base.sh | tail -n 1)" ...
# The agent image has no torch: the agents run the learned matcher with numpy
# (estimator/matching/learned.py). Training (`swarm train`) needs torch:
#   docker build ... --build-arg WITH_TORCH=true -t swarm-runtime:0.1.0-train .
# installs the CPU build of torch pinned as in the Makefile, before the package.
# Needs only the classic builder (no BuildKit, no secrets): Docker 20.10 as it comes.
# tests/test_docker_static.py checks this file against the Makefile and the CLI;
# tests/integration/test_docker.py builds it and flies a swarm of its containers.
ARG BASE=python:3.11-slim

# ---- build: the virtual environment, slimmed; the image below copies only /opt/venv.
FROM ${BASE} AS build
# tests/integration/test_docker.py tags this stage (its cache) and prunes stale copies by it
LABEL org.swarm-runtime.stage="build"
ENV PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/venv/bin:$PATH
# strip (binutils), for the slimming step below. Both bases are Debian.
RUN apt-get update -q && apt-get install -y -q --no-install-recommends binutils \
    && rm -rf /var/lib/apt/lists/*
# python3: both python:3.11-slim and the Debian base of build-base.sh have it (and venv).
RUN python3 -m venv /opt/venv

# WITH_TORCH=true: the training image. CPU build of torch (a loose torch requirement pulls
# a multi-GB CUDA build), before the sources so code edits keep it cached. TORCH_INDEX:
# another index that serves the same CPU wheels (download.pytorch.org unreachable).
ARG WITH_TORCH=false
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
RUN if [ "$WITH_TORCH" = true ]; then \
        pip install torch==2.13.0 --index-url "$TORCH_INDEX"; \
    fi

# The package's dependencies from pyproject.toml alone, so that a code edit reuses this
# layer instead of downloading numpy, scipy, zenoh, ... again. No bytecode yet (below).
COPY pyproject.toml /tmp/pyproject.toml
RUN python3 -c "import tomllib; print(*tomllib.load(open('/tmp/pyproject.toml', 'rb'))['project']['dependencies'], sep='\n')" > /tmp/requirements.txt \
    && pip install --no-compile -r /tmp/requirements.txt

WORKDIR /app
COPY . /app
# The package itself, runtime dependencies only. The dev and evo extras, which the Makefile
# also installs, are test tooling (evo cross-checks our RPE in the TUM export test).
RUN pip install --no-compile /app

# Slimming (about 460 -> 270 MB), of what the swarm's processes never read:
# - debug symbols of the compiled extensions (strip), except the libraries that auditwheel
#   vendored into *.libs/ (patched with patchelf: strip breaks them, "ELF load command
#   address/offset not page-aligned") and torch's; every stripped file must still load;
# - the third-party test suites, C/Cython sources and headers, pip and setuptools (torch
#   requires the latter: kept in the training image);
# - bytecode for every module: only what the processes import gets it, by a one-second
#   offline run (simulator, agents, PGO, recorder, report and plots) and by importing the
#   network processes' modules, plus all of our own packages. A module outside that set
#   still works, compiled in memory when it is imported.
RUN find /opt/venv -name '*.so*' -type f -not -path '*.libs/*' -not -path '*/torch/*' \
        -exec strip --strip-unneeded {} + \
    && find /opt/venv -name '*.so*' -type f -exec python3 -c \
        'import ctypes, os, sys; [ctypes.CDLL(f) for f in sys.argv[1:]]; os._exit(0)' {} + \
    && find /opt/venv/lib/python3.11/site-packages -mindepth 2 -type d \
        \( -name tests -o -name test \) -prune -exec rm -rf {} + \
    && find /opt/venv/lib/python3.11/site-packages \( -name '*.c' -o -name '*.pyx' \
        -o -name '*.pxd' -o -name '*.h' \) -type f -delete \
    && if [ "$WITH_TORCH" != true ]; then pip uninstall -q -y setuptools; fi \
    && pip uninstall -q -y pip \
    && export PYTHONDONTWRITEBYTECODE= MPLCONFIGDIR=/tmp/mpl \
    && swarm run /app/scenarios/demo.yaml --offline --set duration_s=1 --out /tmp/warm > /dev/null \
    && python3 -c "import agents.agent, swarm_runtime.world.node, swarm_runtime.run.record, swarm_runtime.run.monitor, swarm_runtime.net.certs, swarm_runtime.net.security, swarm_runtime.net.transport, rich.live, swarm_runtime.cli as c; c.build_parser()" \
    && python3 -m compileall -q /opt/venv/lib/python3.11/site-packages/swarm_runtime \
        /opt/venv/lib/python3.11/site-packages/agents /opt/venv/lib/python3.11/site-packages/estimator \
    && rm -rf /tmp/warm /tmp/mpl

# ---- the image: the base, the slimmed environment and the repository (scenarios, ...).
FROM ${BASE}

LABEL org.opencontainers.image.title="swarm-runtime" \
      org.opencontainers.image.description="Decentralized drone-swarm relative localization over Eclipse Zenoh (one process per drone)" \
      org.opencontainers.image.version="0.1.0" \
      org.opencontainers.image.licenses="Apache-2.0"

# PYTHONUNBUFFERED: logs reach `docker compose logs` as they are written. MPLCONFIGDIR:
# matplotlib's cache (the report's plots) is writable whatever uid runs the container.
ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:$PATH \
    MPLCONFIGDIR=/tmp/matplotlib

COPY --from=build /opt/venv /opt/venv
WORKDIR /app
COPY . /app
# Bytecode for the copy in /app too: `python -m ...` run here imports it, not the installed
# package (the current folder comes first on sys.path), e.g. benchmarks/startup.py.
RUN python3 -m compileall -q swarm_runtime agents estimator benchmarks

# Unprivileged runtime user. /app and /opt/venv stay root-owned (read-only to it);
# /app/runs is writable for `swarm run` and `swarm record` inside the container.
RUN useradd --create-home --uid 10001 --user-group --shell /usr/sbin/nologin swarm \
    && mkdir -p /app/runs \
    && chown swarm:swarm /app/runs
USER swarm

# The installation works: the CLI loads (imports the agent, estimator and transport code).
# docker/compose.yaml gives the router a stronger check (its port accepts connections).
HEALTHCHECK --interval=30s --timeout=10s --start-period=10s --retries=3 \
    CMD swarm --help > /dev/null || exit 1

ENTRYPOINT ["swarm"]
CMD ["--help"]
