# Mutual-TLS variant of compose.yaml: an override file, used on top of it:
#   SWARM_UID=$(id -u) SWARM_GID=$(id -g) \
#     docker compose -f docker/compose.yaml -f docker/compose.tls.yaml up --build
# docker/certs/ (made by `swarm certs`, see docker/README.md) is mounted read-only at
# /certs; every process names its certificate with --identity and every endpoint is tls/.
# Each command is replaced whole (compose does not merge `command`), so every service of
# compose.yaml is listed here; tests/test_docker_static.py checks that.

# Relative paths resolve against the first -f file's folder: ./certs is docker/certs.
# user: the private keys are usually readable by their owner only, so run as the host
# user that made them (the image's own user, 10001, when SWARM_UID is not set).
x-tls: &tls
  user: "${SWARM_UID:-10001}:${SWARM_GID:-10001}"
  volumes:
    - ./certs:/certs:ro

services:
  router:
    <<: *tls
    # --acl-run: deny by default; each certificate (identity) gets only its own keys.
    command: ["router", "--listen", "tls/0.0.0.0:7447", "--tls-dir", "/certs", "--identity", "router", "--acl-run", "forest8", "--acl-drones", "8"]

  monitor:
    <<: *tls
    command: ["monitor", "--connect", "tls/router:7447", "--run-id", "forest8", "--plain", "--interval", "5", "--tls-dir", "/certs", "--identity", "monitor"]

  world:
    <<: *tls
    command: ["--log-level", "INFO", "world", "/app/scenarios/forest-8.yaml", "--connect", "tls/router:7447", "--run-id", "forest8", "--mode", "realtime", "--tls-dir", "/certs", "--identity", "world"]

  agent-0:
    <<: *tls
    command: ["agent", "--id", "0", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tls/router:7447", "--run-id", "forest8", "--tls-dir", "/certs", "--identity", "drone-0"]
  agent-1:
    <<: *tls
    command: ["agent", "--id", "1", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tls/router:7447", "--run-id", "forest8", "--tls-dir", "/certs", "--identity", "drone-1"]
  agent-2:
    <<: *tls
    command: ["agent", "--id", "2", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tls/router:7447", "--run-id", "forest8", "--tls-dir", "/certs", "--identity", "drone-2"]
  agent-3:
    <<: *tls
    command: ["agent", "--id", "3", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tls/router:7447", "--run-id", "forest8", "--tls-dir", "/certs", "--identity", "drone-3"]
  agent-4:
    <<: *tls
    command: ["agent", "--id", "4", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tls/router:7447", "--run-id", "forest8", "--tls-dir", "/certs", "--identity", "drone-4"]
  agent-5:
    <<: *tls
    command: ["agent", "--id", "5", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tls/router:7447", "--run-id", "forest8", "--tls-dir", "/certs", "--identity", "drone-5"]
  agent-6:
    <<: *tls
    command: ["agent", "--id", "6", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tls/router:7447", "--run-id", "forest8", "--tls-dir", "/certs", "--identity", "drone-6"]
  agent-7:
    <<: *tls
    command: ["agent", "--id", "7", "--scenario", "/app/scenarios/forest-8.yaml", "--connect", "tls/router:7447", "--run-id", "forest8", "--tls-dir", "/certs", "--identity", "drone-7"]
