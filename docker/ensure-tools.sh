#!/usr/bin/env bash
# What tests/integration/test_docker.py needs: the Docker engine (dockerd, docker),
# docker-compose and debootstrap (docker/build-base.sh). `make test` runs this: on a fresh
# machine (CI, as root) it installs the missing ones from Debian's packages with apt-get.
# Where it cannot (not root, no apt-get) it says so and exits 0: the test then skips with
# the reason. It never starts the engine: the test starts dockerd and stops it again.
set -u

missing=()
command -v dockerd >/dev/null || missing+=(docker.io)
command -v docker >/dev/null || missing+=(docker.io)
command -v debootstrap >/dev/null || missing+=(debootstrap)
command -v docker-compose >/dev/null || docker compose version >/dev/null 2>&1 \
    || missing+=(docker-compose)
[ ${#missing[@]} -eq 0 ] && exit 0

# shellcheck disable=SC2207  # package names have no spaces
packages=($(printf '%s\n' "${missing[@]}" | sort -u))
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
    echo "ensure-tools: ${packages[*]} missing (not root with apt-get): the Docker test skips"
    exit 0
fi
echo "ensure-tools: apt-get install ${packages[*]} (for the Docker test)"
export DEBIAN_FRONTEND=noninteractive
apt-get install -y -q "${packages[@]}" >/tmp/ensure-tools.apt.log 2>&1 \
    || { apt-get update -q >>/tmp/ensure-tools.apt.log 2>&1 \
        && apt-get install -y -q "${packages[@]}" >>/tmp/ensure-tools.apt.log 2>&1; } \
    || echo "ensure-tools: apt-get failed (/tmp/ensure-tools.apt.log): the Docker test will say why"
exit 0
