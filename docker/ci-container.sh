#!/usr/bin/env bash
# The container, built and run for real: the step of .ci/run after `make test`.
#
#   bash docker/ci-container.sh
#
#   engine  Debian's docker.io is installed if there is no dockerd; dockerd is
#           started unless one already answers (and then stopped at the end)
#   base    the Dockerfile's pinned python image if it is here or can be
#           pulled; otherwise (no registry reachable, as in CI) a base image
#           bootstrapped from Debian's packages (debootstrap minbase bookworm
#           with python3 and python3-venv), and the output says so
#   build   the image, with this host's CA bundle as the ca.crt secret and
#           PIP_INDEX_URL, PIP_EXTRA_INDEX_URL, PIP_TRUSTED_HOST and the proxy
#           variables passed on when they are set
#   run     read-only (a tmpfs on /tmp), every capability dropped, no new
#           privileges, on a free loopback port; waits (bounded) until its
#           HEALTHCHECK says healthy
#   plan    `finemotion plan examples/lmt-fig11-two-motions.json --server
#           127.0.0.1:PORT` (the project's .venv if there is one, otherwise
#           the image's own CLI in a second container); must be certified
#   stop    `docker stop`: exit status 0 and a clean "stopped" event in the log
#
# Each phase prints its time. Every wait is bounded; on any failure the
# script says why and exits 1 (a missing or broken engine is a failure, not
# a skip). On exit it removes the container and stops the dockerd it started.
#
# Cached between runs: the bootstrapped root file system as a tarball under
# $FINEMOTION_CI_CACHE (default ~/.cache/finemotion-ci), keyed on the suite,
# the package list, the mirror and this script's bootstrap code; and the
# engine's own images and build cache. Remove the directory, or the images
# finemotion-ci-base:*, to bootstrap afresh.
#
# Environment: FINEMOTION_BASE_IMAGE (build on this image: no pull, no
# bootstrap), DEBIAN_MIRROR (default http://deb.debian.org/debian),
# FINEMOTION_CA_BUNDLE (the ca.crt secret; default PIP_CERT, SSL_CERT_FILE or
# /etc/ssl/certs/ca-certificates.crt, the first that is a file),
# FINEMOTION_CLI (the client to plan with).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT=$PWD

IMAGE=finemotion:ci
NAME=finemotion-ci-$$
CACHE=${FINEMOTION_CI_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/finemotion-ci}
DEBIAN_MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
BOOT_SUITE=bookworm
BOOT_PACKAGES=python3,python3-venv
TASK=examples/lmt-fig11-two-motions.json
HEALTH_SECONDS=120

WORK=$(mktemp -d "${TMPDIR:-/tmp}/finemotion-ci.XXXXXX")
DOCKER=
STARTED_DOCKERD=
HAD_BRIDGE=
APT_UPDATED=
CONTAINER=

say() { echo "ci-container: $*"; }
fail() {
    echo "ci-container: FAILED: $*" >&2
    exit 1
}
ms() { echo $(($(date +%s%N) / 1000000)); }
secs() { printf '%d.%d' $(($1 / 1000)) $(($1 % 1000 / 100)); } # milliseconds as seconds
T_START=$(ms)
PHASE=
PHASE_T0=
phase() { # phase [NAME]: ends the running phase (prints its time), starts NAME
    local now
    now=$(ms)
    if [ -n "$PHASE" ]; then
        printf 'ci-container: -- %-6s %6s s\n' "$PHASE" "$(secs $((now - PHASE_T0)))"
    fi
    PHASE=${1:-}
    PHASE_T0=$now
    if [ -n "$PHASE" ]; then say "== $PHASE"; fi
}
show_tail() { # show_tail FILE [N]
    if [ -s "$1" ]; then tail -n "${2:-30}" "$1" | sed 's/^/  | /' >&2; fi
}
dk() { timeout "${DK_TIMEOUT:-120}" "$DOCKER" "$@"; }

cleanup() {
    local status=$?
    set +e
    if [ -n "$CONTAINER" ] && [ -n "$DOCKER" ]; then
        if [ "$status" -ne 0 ]; then
            echo "ci-container: the container's log:" >&2
            dk logs --tail 40 "$CONTAINER" 2>&1 | sed 's/^/  | /' >&2
        fi
        dk rm -f "$CONTAINER" >/dev/null 2>&1
    fi
    if [ -n "$STARTED_DOCKERD" ]; then
        kill -TERM "$STARTED_DOCKERD" 2>/dev/null
        for _ in $(seq 1 300); do
            kill -0 "$STARTED_DOCKERD" 2>/dev/null || break
            sleep 0.1
        done
        if kill -0 "$STARTED_DOCKERD" 2>/dev/null; then
            echo "ci-container: dockerd (pid $STARTED_DOCKERD) did not stop within 30 s; killing it" >&2
            kill -KILL "$STARTED_DOCKERD" 2>/dev/null
        fi
        # What a stopped dockerd leaves: its network namespace's bind mount
        # and the bridge it made (its iptables chains stay, reused next time).
        awk '$2 ~ "^/run/docker/netns/" { print $2 }' /proc/mounts | while read -r m; do umount "$m"; done
        if [ -z "$HAD_BRIDGE" ] && [ -e /sys/class/net/docker0 ]; then ip link delete docker0 2>/dev/null; fi
        if [ "$status" -ne 0 ]; then
            echo "ci-container: dockerd's log:" >&2
            show_tail "$WORK/dockerd.log" 20
        fi
    fi
    rm -rf "$WORK"
    if [ "$status" -eq 0 ]; then
        say "passed in $(secs $(($(ms) - T_START))) s"
    fi
    exit "$status"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

apt_install() { # apt_install PACKAGE...: Debian's packages, as root
    [ "$(id -u)" -eq 0 ] || fail "$* missing, and installing it needs root (apt-get install $*)"
    command -v apt-get >/dev/null || fail "$* missing, and there is no apt-get to install it with"
    say "installing $* (apt-get)"
    export DEBIAN_FRONTEND=noninteractive
    if [ -z "$APT_UPDATED" ]; then
        timeout 300 apt-get update -q >"$WORK/apt.log" 2>&1 || {
            show_tail "$WORK/apt.log"
            fail "apt-get update failed"
        }
        APT_UPDATED=1
    fi
    timeout 600 apt-get install -y -q --no-install-recommends "$@" >"$WORK/apt.log" 2>&1 || {
        show_tail "$WORK/apt.log"
        fail "apt-get install $* failed"
    }
}

# A client that builds with BuildKit: one with the buildx plugin, or one
# older than 23.0, whose built-in BuildKit client DOCKER_BUILDKIT=1 selects
# (Debian 12's docker.io is 20.10; a newer client without buildx only has the
# legacy builder, which cannot mount secrets).
pick_client() {
    local c v
    for c in $(type -ap docker); do
        if "$c" buildx version >/dev/null 2>&1; then
            DOCKER=$c
            return 0
        fi
        v=$("$c" version --format '{{.Client.Version}}' 2>/dev/null || true)
        if [[ "$v" =~ ^([0-9]+)\. ]] && [ "${BASH_REMATCH[1]}" -lt 23 ]; then
            DOCKER=$c
            return 0
        fi
    done
    return 1
}

engine() {
    if ! command -v dockerd >/dev/null || ! pick_client; then
        apt_install docker.io
    fi
    pick_client || fail "no docker client that builds with BuildKit (found: $(type -ap docker | tr '\n' ' '))"
    export DOCKER_BUILDKIT=1
    if DK_TIMEOUT=20 dk info >/dev/null 2>&1; then
        say "using the running engine"
    else
        say "starting dockerd ($(dockerd --version))"
        if [ -e /sys/class/net/docker0 ]; then HAD_BRIDGE=1; fi
        dockerd >"$WORK/dockerd.log" 2>&1 &
        STARTED_DOCKERD=$!
        local deadline=$(($(ms) + 60000))
        until DK_TIMEOUT=10 dk info >/dev/null 2>&1; do
            if ! kill -0 "$STARTED_DOCKERD" 2>/dev/null; then
                STARTED_DOCKERD=
                show_tail "$WORK/dockerd.log"
                fail "dockerd exited before it answered (log above)"
            fi
            [ "$(ms)" -lt "$deadline" ] || fail "dockerd did not answer within 60 s"
            sleep 0.2
        done
    fi
    say "engine $(dk version --format 'server {{.Server.Version}}, client {{.Client.Version}}') ($DOCKER), BuildKit"
}

# The bootstrapped base: debootstrap's root file system less apt's package
# lists and downloads, documentation (but the copyright files), manual
# pages, message catalogues, logs and the host's resolv.conf and hostname.
bootstrap_rootfs() { # bootstrap_rootfs DIR
    local r=$1
    if ! timeout 900 debootstrap --variant=minbase --include="$BOOT_PACKAGES" "$BOOT_SUITE" "$r" "$DEBIAN_MIRROR" \
        >"$WORK/debootstrap.log" 2>&1; then
        show_tail "$WORK/debootstrap.log"
        fail "debootstrap $BOOT_SUITE from $DEBIAN_MIRROR failed"
    fi
    rm -rf "$r"/var/cache/apt/archives/*.deb "$r"/var/cache/apt/*.bin "$r"/var/lib/apt/lists/* \
        "$r"/usr/share/man/* "$r"/usr/share/info/* "$r"/usr/share/locale/* "$r"/var/log/* \
        "$r"/etc/resolv.conf "$r"/etc/hostname
    find "$r"/usr/share/doc -mindepth 1 -not -type d -not -name copyright -delete
    find "$r"/usr/share/doc -mindepth 1 -type d -empty -delete
    chroot "$r" python3 -c 'import ensurepip, venv' ||
        fail "the bootstrapped root file system has no python3 with venv"
}

base() {
    local pinned
    pinned=$(sed -n 's/^ARG PYTHON_IMAGE=//p' Dockerfile)
    [ -n "$pinned" ] || fail "the Dockerfile names no PYTHON_IMAGE"
    if [ -n "${FINEMOTION_BASE_IMAGE:-}" ]; then
        BASE=$FINEMOTION_BASE_IMAGE
        say "base $BASE (FINEMOTION_BASE_IMAGE)"
        return
    fi
    if dk image inspect "$pinned" >/dev/null 2>&1; then
        BASE=$pinned
        say "base $BASE (present)"
        return
    fi
    local out
    if out=$(DK_TIMEOUT=300 dk pull -q "$pinned" 2>&1); then
        BASE=$pinned
        say "base $BASE (pulled)"
        return
    fi
    say "the pinned base $pinned cannot be pulled: no registry reachable:"
    say "  $(echo "$out" | tail -n 1)"
    say "bootstrapping a base image from Debian's packages instead (debootstrap --variant=minbase"
    say "  $BOOT_SUITE, $BOOT_PACKAGES, $DEBIAN_MIRROR): the image is built on it, NOT on $pinned"
    local arch key tarball
    arch=$(dpkg --print-architecture)
    key=$({
        echo "$BOOT_SUITE $BOOT_PACKAGES $DEBIAN_MIRROR $arch"
        declare -f bootstrap_rootfs
    } | sha256sum | cut -c1-16)
    BASE=finemotion-ci-base:$BOOT_SUITE-$key
    tarball=$CACHE/base-$BOOT_SUITE-$key.tar.gz
    if dk image inspect "$BASE" >/dev/null 2>&1; then
        say "base $BASE (bootstrapped before; in the engine)"
        return
    fi
    if [ ! -s "$tarball" ]; then
        command -v debootstrap >/dev/null || apt_install debootstrap
        say "debootstrap into a scratch directory (cache: $tarball)"
        bootstrap_rootfs "$WORK/rootfs"
        mkdir -p "$CACHE"
        tar --numeric-owner -C "$WORK/rootfs" -cf - . | gzip -1 >"$tarball.part"
        mv "$tarball.part" "$tarball"
        rm -rf "$WORK/rootfs"
    else
        say "root file system from the cache: $tarball"
    fi
    DK_TIMEOUT=300 dk import \
        --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
        --change 'ENV LANG=C.UTF-8' --change 'CMD ["python3"]' \
        --message "debootstrap --variant=minbase --include=$BOOT_PACKAGES $BOOT_SUITE $DEBIAN_MIRROR" \
        "$tarball" "$BASE" >/dev/null
    say "base $BASE (bootstrapped, $(size_mb "$BASE") MB)"
}

size_mb() { echo $((($(dk image inspect -f '{{.Size}}' "$1") + 500000) / 1000000)); }

build() {
    local ca="" v
    for v in "${FINEMOTION_CA_BUNDLE:-}" "${PIP_CERT:-}" "${SSL_CERT_FILE:-}" /etc/ssl/certs/ca-certificates.crt; do
        if [ -n "$v" ] && [ -f "$v" ]; then
            ca=$v
            break
        fi
    done
    local args=(build --progress=plain -t "$IMAGE" --build-arg "PYTHON_IMAGE=$BASE"
        --build-arg "REVISION=$(git rev-parse HEAD 2>/dev/null || echo unknown)")
    v=$(git remote get-url origin 2>/dev/null || true)
    if [[ "$v" =~ ^https?://[^@]*$ ]]; then args+=(--build-arg "SOURCE=$v"); fi
    if [ -n "$ca" ]; then
        args+=(--secret "id=ca.crt,src=$ca")
        say "pip in the build trusts $ca (secret ca.crt)"
    fi
    for v in PIP_INDEX_URL PIP_EXTRA_INDEX_URL PIP_TRUSTED_HOST HTTP_PROXY HTTPS_PROXY NO_PROXY \
        http_proxy https_proxy no_proxy; do
        if [ -n "${!v:-}" ]; then
            args+=(--build-arg "$v")
            say "passing $v on to the build"
        fi
    done
    local previous
    previous=$(dk image inspect -f '{{.Id}}' "$IMAGE" 2>/dev/null || true)
    if ! DK_TIMEOUT=900 dk "${args[@]}" . >"$WORK/build.log" 2>&1; then
        show_tail "$WORK/build.log" 40
        fail "docker build failed (log above)"
    fi
    if [ -n "$previous" ] && [ "$previous" != "$(dk image inspect -f '{{.Id}}' "$IMAGE")" ]; then
        dk rmi "$previous" >/dev/null 2>&1 || true # the image this build replaced
    fi
    grep -E 'install\.sh: .*(pruned|done)' "$WORK/build.log" | sed 's/^#[0-9]* [0-9.]* /  /' || true
    local user version health
    user=$(dk image inspect -f '{{.Config.User}}' "$IMAGE")
    version=$(dk image inspect -f '{{index .Config.Labels "org.opencontainers.image.version"}}' "$IMAGE")
    health=$(dk image inspect -f '{{json .Config.Healthcheck.Test}}' "$IMAGE")
    say "image $IMAGE: $(size_mb "$IMAGE") MB (base $(size_mb "$BASE") MB), user $user, version $version"
    [ "${user%%:*}" = 10001 ] || fail "the image runs as '$user', not uid 10001"
    [[ "$health" == *finemotion.service.health* ]] || fail "the image's HEALTHCHECK is $health"
}

run() {
    # A read-only root file system with a small tmpfs on /tmp, which the
    # server needs (its worker processes' fork server listens on a socket
    # there). The image's HEALTHCHECK command, asked every second rather than
    # every 30 s so that the wait is short; its timeout and retries are the
    # image's.
    CONTAINER=$NAME
    dk run -d --name "$NAME" --read-only --tmpfs /tmp:rw,nosuid,nodev,noexec,size=16m \
        --cap-drop ALL --security-opt no-new-privileges \
        --health-interval 1s -p 127.0.0.1::50051 "$IMAGE" >/dev/null
    local deadline=$(($(ms) + HEALTH_SECONDS * 1000)) status=""
    while :; do
        status=$(dk inspect -f '{{.State.Status}} {{if .State.Health}}{{.State.Health.Status}}{{end}}' "$CONTAINER")
        case $status in
        "running healthy") break ;;
        running*) ;;
        *) fail "the container is '$status' before it became healthy" ;;
        esac
        if [ "$(ms)" -ge "$deadline" ]; then
            dk inspect -f '{{json .State.Health}}' "$CONTAINER" >&2 || true
            fail "the container did not become healthy within $HEALTH_SECONDS s ($status)"
        fi
        sleep 0.5
    done
    PORT=$(dk port "$CONTAINER" 50051/tcp | head -n 1)
    PORT=${PORT##*:}
    [[ "$PORT" =~ ^[0-9]+$ ]] || fail "no host port for 50051/tcp"
    local uid caps
    uid=$(dk exec "$CONTAINER" id -u)
    caps=$(dk exec "$CONTAINER" sh -c 'grep ^CapEff /proc/1/status')
    say "healthy after $(secs $(($(ms) - PHASE_T0))) s on 127.0.0.1:$PORT; uid $uid, ${caps//[[:space:]]/ }"
    [ "$uid" = 10001 ] || fail "the server runs as uid $uid"
    [[ "$caps" =~ CapEff:[[:space:]]+0+$ ]] || fail "the server has capabilities: $caps"
    if dk exec "$CONTAINER" sh -c ': >/var/tmp/.w' 2>/dev/null; then
        fail "the container's root file system is writable (/var/tmp)"
    fi
}

plan() {
    local client=() out="$WORK/plan.json" rc=0
    if [ -n "${FINEMOTION_CLI:-}" ]; then
        read -r -a client <<<"$FINEMOTION_CLI"
    elif [ -x .venv/bin/finemotion ]; then
        client=(.venv/bin/finemotion)
    fi
    if [ ${#client[@]} -gt 0 ]; then
        say "client: ${client[*]}"
        timeout 300 "${client[@]}" plan "$TASK" --server "127.0.0.1:$PORT" --timeout 240 --json -q \
            -o "$WORK/strategy.json" >"$out" 2>"$WORK/plan.err" || rc=$?
    else
        say "client: the image's own CLI, in a second container on the host's network"
        dk run --rm --network host --read-only --cap-drop ALL --security-opt no-new-privileges --tmpfs /tmp \
            -v "$ROOT/finemotion/examples:/examples:ro" --entrypoint finemotion "$IMAGE" \
            plan "/examples/$(basename "$TASK")" --server "127.0.0.1:$PORT" --timeout 240 --json -q \
            -o /tmp/strategy.json >"$out" 2>"$WORK/plan.err" || rc=$?
    fi
    if [ "$rc" -ne 0 ]; then
        show_tail "$WORK/plan.err"
        fail "finemotion plan $TASK --server 127.0.0.1:$PORT exited with $rc"
    fi
    python3 - "$out" <<'EOF' || fail "the plan of $TASK is not a certified strategy"
import json, sys
r = json.load(open(sys.argv[1]))
print(f"ci-container: {r['task']}: {r['status']}, {r['motions']} motions, {r['certification']} "
      f"({r['seconds']:.1f} s on the server)")
sys.exit(0 if r["certified"] is True and r["task"] == "lmt-fig11-two-motions" else 1)
EOF
}

stop() {
    DK_TIMEOUT=90 dk stop -t 60 "$CONTAINER" >/dev/null
    local code
    code=$(dk inspect -f '{{.State.ExitCode}} {{.State.OOMKilled}}' "$CONTAINER")
    dk logs "$CONTAINER" >"$WORK/server.log" 2>&1
    python3 - "$WORK/server.log" "$code" <<'EOF' || fail "the server did not stop cleanly (exit status, OOM: $code)"
import json, sys
events = []
for line in open(sys.argv[1]):
    try:
        events.append(json.loads(line))
    except ValueError:
        pass
requests = [e for e in events if e.get("event") == "request"]
stopped = [e for e in events if e.get("event") == "stopped"]
print(f"ci-container: {len(requests)} request(s) logged: "
      + ", ".join(f"{e.get('method')} {e.get('status')}" for e in requests))
if stopped:
    print("ci-container: " + json.dumps(stopped[-1], separators=(",", ":")))
ok = sys.argv[2] == "0 false" and len(stopped) == 1 and stopped[0].get("clean") is True
ok = ok and any(e.get("status") == "OK" and "SynthesizeStrategy" in str(e.get("method")) for e in requests)
sys.exit(0 if ok else 1)
EOF
    dk rm "$CONTAINER" >/dev/null
    CONTAINER=
}

phase engine
engine
phase base
base
phase build
build
phase run
run
phase plan
plan
phase stop
stop
phase
