# finemotion planning service.
#
#   DOCKER_BUILDKIT=1 docker build -t finemotion .
#   docker run --rm -p 50051:50051 finemotion
#   docker run --rm -p 50051:50051 --read-only --tmpfs /tmp --cap-drop ALL finemotion
#
# (With --read-only the server still needs a writable /tmp: its worker
# processes' fork server listens on a socket there.)
#
# Needs BuildKit (the default builder since Docker 23; DOCKER_BUILDKIT=1 with
# an older client) for the secret mounts below, and nothing else: no
# `# syntax=` line, so no frontend image is pulled.
#
# The build stage runs docker/install.sh, the same script the test suite runs
# (tests/test_container.py), which builds the wheel with the generated
# protobuf code and installs it into a fresh virtual environment with only
# what the service runs.  The runtime stage copies only that environment and
# runs as a non-root user.
#
# Package index, proxy, TLS-intercepting gateway (docs/service.md, "The
# container"): nothing here needs editing.
#   --build-arg HTTPS_PROXY=... (and HTTP_PROXY, NO_PROXY: Docker's predefined
#       arguments, which are not recorded in the image)
#   --build-arg PIP_INDEX_URL=... / PIP_EXTRA_INDEX_URL / PIP_TRUSTED_HOST
#       (used by the build stage only; the runtime image does not record them)
#   --secret id=ca.crt,src=FILE    PEM bundle of the certificate authorities
#       pip is to trust, e.g. /etc/ssl/certs/ca-certificates.crt of a host
#       behind the gateway
#   --secret id=pip.conf,src=FILE  a pip configuration file (an index with
#       credentials, say)
# Secrets are mounted for the one RUN that installs and never stored in a
# layer; both are optional.
#
# The base is pinned by digest (python:3.11.15-slim-bookworm, linux/amd64
# and the other platforms of that index); --build-arg PYTHON_IMAGE=... builds
# on another image with python3 >= 3.11 and its venv module (.ci/run builds
# on one bootstrapped from Debian's packages when no registry is reachable,
# docker/ci-container.sh).
ARG PYTHON_IMAGE=python:3.11.15-slim-bookworm@sha256:d29f48a31a8b408ed19272ca1e7b10ebae13b240a27e862d3d4217c528e2e0c3

FROM ${PYTHON_IMAGE} AS build
ARG PIP_INDEX_URL
ARG PIP_EXTRA_INDEX_URL
ARG PIP_TRUSTED_HOST
WORKDIR /src
COPY pyproject.toml constraints.txt ./
COPY proto ./proto
COPY finemotion ./finemotion
COPY docker/install.sh ./docker/install.sh
RUN --mount=type=secret,id=ca.crt --mount=type=secret,id=pip.conf \
    PYTHON=python3 INSTALL_CA_BUNDLE=/run/secrets/ca.crt INSTALL_PIP_CONFIG=/run/secrets/pip.conf \
    sh docker/install.sh /src /opt/finemotion /tmp/finemotion-build && rm -rf /tmp/finemotion-build

FROM ${PYTHON_IMAGE} AS runtime
RUN groupadd --system --gid 10001 finemotion \
    && useradd --system --uid 10001 --gid finemotion --no-create-home --home-dir /nonexistent \
       --shell /usr/sbin/nologin finemotion
COPY --from=build /opt/finemotion /opt/finemotion
# VERSION is the project's (pyproject.toml; tests/test_container.py checks
# that they agree); docker/ci-container.sh passes the commit as REVISION and
# the repository's address as SOURCE where it has one (the project names no
# public address of its own).  pyproject.toml declares no licence, hence
# SPDX's NOASSERTION.
ARG PYTHON_IMAGE
ARG VERSION=0.1.0
ARG REVISION=unknown
ARG SOURCE=
ARG LICENSES=NOASSERTION
LABEL org.opencontainers.image.title="finemotion" \
      org.opencontainers.image.description="gRPC planning service for certified robot fine-motion strategies" \
      org.opencontainers.image.version="${VERSION}" \
      org.opencontainers.image.revision="${REVISION}" \
      org.opencontainers.image.source="${SOURCE}" \
      org.opencontainers.image.licenses="${LICENSES}" \
      org.opencontainers.image.base.name="${PYTHON_IMAGE}"
ENV PATH=/opt/finemotion/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    FINEMOTION_HOST=0.0.0.0 \
    FINEMOTION_PORT=50051
USER 10001:10001
EXPOSE 50051
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 CMD ["python", "-m", "finemotion.service.health"]
# Options after the image name are passed on, e.g. `docker run finemotion --workers 4`.
ENTRYPOINT ["finemotion", "serve"]
