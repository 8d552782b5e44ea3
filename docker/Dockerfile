# syntax=docker/dockerfile:1
# One image for every process of the swarm: router, world, agents, monitor.
# Build context = the repository root (see docker/compose.yaml and docker/README.md):
#   docker build -f docker/Dockerfile -t swarm-runtime:0.1.0 .
# Installs as the Makefile does: CPU torch pinned first, then the package itself.
# tests/test_docker_static.py checks this file against the Makefile and the CLI.
FROM python:3.11-slim

LABEL org.opencontainers.image.title="swarm-runtime" \
      org.opencontainers.image.description="Decentralized drone-swarm relative localization over Eclipse Zenoh (one process per drone)" \
      org.opencontainers.image.version="0.1.0" \
      org.opencontainers.image.licenses="Apache-2.0"

# PYTHONUNBUFFERED: logs reach `docker compose logs` as they are written.
ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:$PATH

RUN python -m venv /opt/venv

# CPU build of torch, pinned as in the Makefile (a loose torch requirement pulls a
# multi-GB CUDA build). Its own layer, before the sources, so code edits keep it cached.
RUN pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu

WORKDIR /app
COPY . /app
# The package itself and its view extra (swarm view, the Foxglove channels of --record, swarm
# bridge ros2: docs/view.md). The dev and evo extras, which the Makefile also installs, are
# test tooling (evo cross-checks our RPE in the TUM export test).
RUN pip install "/app[view]"

# Unprivileged runtime user. /app and /opt/venv stay root-owned (read-only to it);
# /app/runs is writable for `swarm run` inside the container.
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
