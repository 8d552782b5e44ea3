#!/usr/bin/env bash
# The base image for machines that cannot pull python:3.11-slim (no image registry):
# Debian bookworm's own Python 3.11 (python3, python3-venv) from Debian's package mirror,
# made with debootstrap and imported into Docker. docker/README.md says when to use it.
#
#   base=$(docker/build-base.sh | tail -n 1)
#   docker build -f docker/Dockerfile --build-arg BASE="$base" -t swarm-runtime:0.1.0 .
#
# Idempotent: an image of that name is reused as it is; otherwise the root file system
# tarball cached by an earlier build is imported (seconds); otherwise debootstrap (about a
# minute; root, the debootstrap package and Debian's mirror). Progress goes to stderr;
# the last line of stdout is the image name. Environment:
#   SWARM_BASE_IMAGE  image name (default swarm-base:bookworm)
#   SWARM_BASE_CACHE  folder of the cached tarball (default ~/.cache/swarm-runtime)
#   DEBIAN_MIRROR     default http://deb.debian.org/debian
#   SWARM_BASE_CA     CA bundle copied in for pip (default: this host's,
#                     /etc/ssl/certs/ca-certificates.crt; "none" to copy nothing)
# The CA bundle: pip in the container verifies PyPI's certificate with it (PIP_CERT).
# This host's bundle, because the registry may only be reachable through a proxy whose CA
# only the host trusts. It holds public certificates only, no key. Remove the image and
# the tarball to rebuild with a changed bundle.
set -euo pipefail

name=${SWARM_BASE_IMAGE:-swarm-base:bookworm}
cache=${SWARM_BASE_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/swarm-runtime}
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
ca=${SWARM_BASE_CA:-/etc/ssl/certs/ca-certificates.crt}
tarball="$cache/${name//[:\/]/_}.tar"
ca_in_image=/etc/ssl/certs/host-ca-bundle.crt

say() { echo "build-base: $*" >&2; }

if docker image inspect "$name" >/dev/null 2>&1; then
    say "$name exists; reused (docker image rm $name to rebuild)"
    echo "$name"
    exit 0
fi

if [ ! -f "$tarball" ]; then
    [ "$(id -u)" = 0 ] || { say "debootstrap needs root (or an image $name)"; exit 1; }
    command -v debootstrap >/dev/null || {
        say "no debootstrap: apt-get install debootstrap"
        exit 1
    }
    mkdir -p "$cache"
    root=$(mktemp -d "$cache/rootfs.XXXXXX")
    trap 'rm -rf "$root" "$tarball.part"' EXIT
    say "debootstrap bookworm from $mirror into $root (about a minute)"
    # python3-venv brings ensurepip's wheels: the Dockerfile's venv gets pip from them,
    # so no system pip (python3-pip) is needed.
    debootstrap --variant=minbase --include=python3,python3-venv bookworm "$root" "$mirror" >&2
    # Slim as Debian's own container images: apt's package lists and caches, logs,
    # documentation and translations (about 110 MB) are not needed to run, and dpkg skips
    # the documentation and translations of packages installed later (docker/Dockerfile).
    rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/* "$root"/var/log/* \
        "$root"/usr/share/doc/* "$root"/usr/share/man/* "$root"/usr/share/info/* \
        "$root"/usr/share/locale/*/
    printf 'path-exclude %s\n' '/usr/share/doc/*' '/usr/share/man/*' '/usr/share/info/*' \
        '/usr/share/locale/*' >"$root/etc/dpkg/dpkg.cfg.d/swarm-slim"
    if [ "$ca" != none ]; then
        cp "$ca" "$root$ca_in_image"
    fi
    tar --numeric-owner -C "$root" -cf "$tarball.part" .
    mv "$tarball.part" "$tarball"
    say "cached the root file system: $tarball ($(du -m "$tarball" | cut -f1) MB)"
fi

changes=(
    --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin'
    --change 'ENV LANG=C.UTF-8'
    --change 'CMD ["python3"]'
    --change 'LABEL org.opencontainers.image.description="Debian bookworm python3 + venv (docker/build-base.sh)"'
)
if [ "$ca" != none ]; then
    changes+=(--change "ENV PIP_CERT=$ca_in_image")
fi
say "importing $tarball as $name"
docker import "${changes[@]}" "$tarball" "$name" >&2
echo "$name"
