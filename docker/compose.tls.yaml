# Mutual-TLS variant of compose.yaml: an override file, used on top of it:
#   SWARM_UID=$(id -u) SWARM_GID=$(id -g) \
#     docker-compose -f docker/compose.yaml -f docker/compose.tls.yaml up --build
# The certificates (made by `swarm certs --host router`, see docker/README.md) are mounted
# read-only at /certs: docker/certs/, or the folder SWARM_CERTS names. Every process names
# its certificate with --identity and every endpoint is tls/; the router enforces the ACL.
# Each command is replaced whole (compose does not merge `command`), so every service of
# compose.yaml is listed here; tests/test_docker_static.py checks that. The environment
# of compose.yaml (SWARM_SCENARIO, SWARM_SET, ...) applies here too.

# Relative paths resolve against the first -f file's folder: ./certs is docker/certs.
# user: the private keys are usually readable by their owner only, so run as the host
# user that made them (the image's own user, 10001, when SWARM_UID is not set).
x-tls: &tls
  user: "${SWARM_UID:-10001}:${SWARM_GID:-10001}"
  volumes:
    - ${SWARM_CERTS:-./certs}:/certs:ro

services:
  router:
    <<: *tls
    # --acl-run: deny by default; each certificate (identity) gets only its own keys;
    # the recorder's and the monitor's read only.
    command: router --listen tls/0.0.0.0:7447 --tls-dir /certs --identity router --acl-run swarm --acl-drones 8

  monitor:
    <<: *tls
    command: monitor --connect tls/router:7447 --run-id swarm --plain --interval 5 --tls-dir /certs --identity monitor

  recorder:
    <<: *tls
    command: >-
      record /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-}
      --connect tls/router:7447 --run-id swarm --tls-dir /certs --identity recorder
    volumes:
      - ${SWARM_CERTS:-./certs}:/certs:ro
      - ${SWARM_RUNS:-../runs}:/app/runs

  world:
    <<: *tls
    command: >-
      --log-level INFO world /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-}
      --connect tls/router:7447 --run-id swarm --tls-dir /certs --identity world

  agent-0:
    <<: *tls
    command: agent --id 0 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tls/router:7447 --run-id swarm --tls-dir /certs --identity drone-0
  agent-1:
    <<: *tls
    command: agent --id 1 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tls/router:7447 --run-id swarm --tls-dir /certs --identity drone-1
  agent-2:
    <<: *tls
    command: agent --id 2 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tls/router:7447 --run-id swarm --tls-dir /certs --identity drone-2
  agent-3:
    <<: *tls
    command: agent --id 3 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tls/router:7447 --run-id swarm --tls-dir /certs --identity drone-3
  agent-4:
    <<: *tls
    command: agent --id 4 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tls/router:7447 --run-id swarm --tls-dir /certs --identity drone-4
  agent-5:
    <<: *tls
    command: agent --id 5 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tls/router:7447 --run-id swarm --tls-dir /certs --identity drone-5
  agent-6:
    <<: *tls
    command: agent --id 6 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tls/router:7447 --run-id swarm --tls-dir /certs --identity drone-6
  agent-7:
    <<: *tls
    command: agent --id 7 --scenario /app/scenarios/${SWARM_SCENARIO:-forest-8}.yaml ${SWARM_SET:-} --connect tls/router:7447 --run-id swarm --tls-dir /certs --identity drone-7
