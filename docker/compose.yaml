# forest-8 as containers: one Zenoh router, the simulator (world), 8 agents, a monitor.
#   docker compose -f docker/compose.yaml up --build
# TLS variant: add -f docker/compose.tls.yaml (see docker/README.md).
# Every `command` is argv for the image's ENTRYPOINT ["swarm"];
# tests/test_docker_static.py parses each one with swarm_runtime.cli.build_parser().
name: swarm-runtime

# Shared by every service. build is repeated on each service (not only the router) so
# `up` builds the image instead of trying to pull swarm-runtime:0.1.0 from a registry.
x-swarm: &swarm
  image: swarm-runtime:0.1.0
  build:
    context: ..                     # the repository root (relative to this file)
    dockerfile: docker/Dockerfile   # relative to the context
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
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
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
    command: ["monitor", "--connect", "tcp/router:7447", "--run-id", "forest8", "--plain", "--interval", "5"]

  world:
    <<: *client
    # The world waits (network.start_timeout_s, 60 s) for all 8 agents, then runs
    # 26 s of wall-clock frames, publishes `end` and exits; INFO logs its frame stats.
    command: ["--log-level", "INFO", "world", "/app/scenarios/forest-8.yaml", "--connect", "tcp/router:7447", "--run-id", "forest8", "--mode", "realtime"]
    depends_on:
      router:
        condition: service_healthy
      monitor:
        condition: service_started   # so the monitor sees the run from its first frame

  agent-0:
    <<: *client
    command: ["agent", "--id", "0", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tcp/router:7447", "--run-id", "forest8"]
  agent-1:
    <<: *client
    command: ["agent", "--id", "1", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tcp/router:7447", "--run-id", "forest8"]
  agent-2:
    <<: *client
    command: ["agent", "--id", "2", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tcp/router:7447", "--run-id", "forest8"]
  agent-3:
    <<: *client
    command: ["agent", "--id", "3", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tcp/router:7447", "--run-id", "forest8"]
  agent-4:
    <<: *client
    command: ["agent", "--id", "4", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tcp/router:7447", "--run-id", "forest8"]
  agent-5:
    <<: *client
    command: ["agent", "--id", "5", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tcp/router:7447", "--run-id", "forest8"]
  agent-6:
    <<: *client
    command: ["agent", "--id", "6", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tcp/router:7447", "--run-id", "forest8"]
  agent-7:
    <<: *client
    command: ["agent", "--id", "7", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tcp/router:7447", "--run-id", "forest8"]
