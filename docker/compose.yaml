# forest-8 as containers: one Zenoh router, the simulator (world), 8 agents, a monitor and
# a recorder that writes the run directory (metrics.json, ...) into the host's runs/:
#   mkdir -p runs && SWARM_UID=$(id -u) SWARM_GID=$(id -g) \
#       docker-compose -f docker/compose.yaml up --build     # Compose v1.29 (Debian)
#   (Compose v2: `docker compose` instead of `docker-compose`, the same file)
# TLS variant: add -f docker/compose.tls.yaml (see docker/README.md).
# No top-level `name:` (Compose v1.29 rejects it): the project is named with -p NAME, or
# after this file's folder (docker).
# Every `command` is argv for the image's ENTRYPOINT ["swarm"], a string that compose
# splits like a shell: so ${SWARM_SET} can add any number of arguments, or none.
# tests/test_docker_static.py parses each one with swarm_runtime.cli.build_parser();
# tests/integration/test_docker.py runs this file (and compose.tls.yaml) for real.
#
# Environment (all optional):
#   SWARM_SCENARIO  scenario in scenarios/ (file name without .yaml), default forest-8.
#                   The world waits for every drone: start agent-0 .. agent-(N-1), e.g.
#                   `up world agent-0 agent-1 agent-2 agent-3 agent-4` for demo (5 drones).
#   SWARM_SET       overrides given to every process that reads the scenario (world,
#                   agents, recorder), alike: e.g. SWARM_SET="--set mode=realtime".
#                   Lockstep (the scenarios' default) gives reproducible results; the
#                   world and the agents must run the same mode, so set it only here.
#   SWARM_UID/GID   the user the recorder runs as (it writes into SWARM_RUNS); default the
#                   image's user 10001
#   SWARM_RUNS      host folder of the recorder's run directories, default runs/
#   SWARM_BASE      base image to build on, default python:3.11-slim; without a registry
#                   SWARM_BASE=$(docker/build-base.sh | tail -n 1)

# Shared by every service. build is repeated on each service (not only the router) so
# `up` builds the image instead of trying to pull swarm-runtime:0.1.0 from a registry.
x-swarm: &swarm
  image: swarm-runtime:0.1.0
  build:
    context: ..                     # the repository root (relative to this file)
    dockerfile: docker/Dockerfile   # relative to the context
    args:
      BASE: ${SWARM_BASE:-python:3.11-slim}
  init: true                        # tini as PID 1: SIGTERM stops python at `down`

# Everything but the router: starts once the router accepts connections.
x-client: &client
  <<: *swarm
  depends_on:
    router:
      condition: service_healthy

services:
  router:
    <<: *swarm
    command: router --listen tcp/0.0.0.0:7447
    healthcheck:
      # The listen port accepts TCP connections (also true of the TLS variant).
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), timeout=2).close()"]
      interval: 2s
      timeout: 3s
      retries: 30
      start_period: 20s

  monitor:
    <<: *client
    # --plain: text tables for `docker compose logs` (no terminal here for the live view).
    command: monitor --connect tcp/router:7447 --run-id swarm --plain --interval 5

  recorder:
    <<: *client
    # `swarm record`: the run directory runs/<scenario>-recorded-<time>/ from the network;
    # exits 0 once the world's `end` came and every frame of every drone was recorded.
    command: >-
      record /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-}
      --connect tcp/router:7447 --run-id swarm
    user: "${SWARM_UID:-10001}:${SWARM_GID:-10001}"
    volumes:
      - ${SWARM_RUNS:-../runs}:/app/runs
    healthcheck:
      # Connected to the router (an established TCP connection to port 7447, 0x1D17): it
      # subscribes at once, so the world (which waits for this) loses no frame to it.
      test: ["CMD", "python", "-c", "import sys; sys.exit(not any(w[2].endswith(':1D17') and w[3] == '01' for f in ('/proc/net/tcp', '/proc/net/tcp6') for w in (ln.split() for ln in open(f))))"]
      interval: 1s
      timeout: 3s
      retries: 60
      start_period: 30s

  world:
    <<: *client
    # The world waits (network.start_timeout_s, 60 s) for every agent, then plays the
    # scenario's frames, publishes `end` and exits; INFO logs its frame stats.
    command: >-
      --log-level INFO world /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-}
      --connect tcp/router:7447 --run-id swarm
    depends_on:
      router:
        condition: service_healthy
      monitor:
        condition: service_started   # so the monitor sees the run from its first frame
      recorder:
        condition: service_healthy   # so the recorder has every frame

  agent-0:
    <<: *client
    command: agent --id 0 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tcp/router:7447 --run-id swarm
  agent-1:
    <<: *client
    command: agent --id 1 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tcp/router:7447 --run-id swarm
  agent-2:
    <<: *client
    command: agent --id 2 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tcp/router:7447 --run-id swarm
  agent-3:
    <<: *client
    command: agent --id 3 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tcp/router:7447 --run-id swarm
  agent-4:
    <<: *client
    command: agent --id 4 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tcp/router:7447 --run-id swarm
  agent-5:
    <<: *client
    command: agent --id 5 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tcp/router:7447 --run-id swarm
  agent-6:
    <<: *client
    command: agent --id 6 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tcp/router:7447 --run-id swarm
  agent-7:
    <<: *client
    command: agent --id 7 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tcp/router:7447 --run-id swarm
