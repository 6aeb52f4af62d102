# finemotion planning service.
#
#   docker build -t finemotion .
#   docker run --rm -p 50051:50051 finemotion
#
# The build stage runs docker/install.sh, the same script the test suite runs
# (tests/test_container.py), which builds the wheel with the generated
# protobuf code and installs it into a fresh virtual environment.  The
# runtime stage copies only that environment and runs as a non-root user.
ARG PYTHON_IMAGE=python:3.11-slim

FROM ${PYTHON_IMAGE} AS build
WORKDIR /src
COPY pyproject.toml constraints.txt ./
COPY proto ./proto
COPY finemotion ./finemotion
COPY docker/install.sh ./docker/install.sh
RUN PYTHON=python3 sh docker/install.sh /src /opt/finemotion /tmp/finemotion-build && rm -rf /tmp/finemotion-build

FROM ${PYTHON_IMAGE} AS runtime
RUN groupadd --system --gid 10001 finemotion \
    && useradd --system --uid 10001 --gid finemotion --no-create-home --home-dir /nonexistent \
       --shell /usr/sbin/nologin finemotion
COPY --from=build /opt/finemotion /opt/finemotion
ENV PATH=/opt/finemotion/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    MPLCONFIGDIR=/tmp/matplotlib \
    FINEMOTION_HOST=0.0.0.0 \
    FINEMOTION_PORT=50051
USER 10001:10001
EXPOSE 50051
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 CMD ["python", "-m", "finemotion.service.health"]
# Options after the image name are passed on, e.g. `docker run finemotion --workers 4`.
ENTRYPOINT ["finemotion", "serve"]
