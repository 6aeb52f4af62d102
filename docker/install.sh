#!/bin/sh
# Build the finemotion wheel from a source tree and install it into a fresh
# virtual environment.  This is the container's build stage (Dockerfile) and
# what tests/test_container.py runs, so the two cannot drift apart.
#
#   docker/install.sh SOURCE_DIR VENV_DIR [WORK_DIR]
#
# SOURCE_DIR  the project (pyproject.toml, proto/, finemotion/core/, ...); not modified.
# VENV_DIR    created; afterwards VENV_DIR/bin/finemotion is the entrypoint.
# WORK_DIR    scratch space (default: a new temporary directory).
#
# Environment: PYTHON (default python3) creates both virtual environments;
# pip reads its usual PIP_* variables and configuration (index, find-links).
set -eu

if [ $# -lt 2 ]; then
    echo "usage: $0 SOURCE_DIR VENV_DIR [WORK_DIR]" >&2
    exit 2
fi
SRC=$(cd "$1" && pwd)
VENV=$2
WORK=${3:-$(mktemp -d)}
PYTHON=${PYTHON:-python3}
PIP="--no-cache-dir --disable-pip-version-check --quiet"

step() { echo "install.sh: $*" >&2; }

# 1. Stage a clean copy of the sources: no virtual environment, no build
#    leftovers, no generated code from the working tree.
step "staging sources from $SRC"
rm -rf "$WORK/src" "$WORK/dist"
mkdir -p "$WORK/src" "$WORK/dist"
for part in pyproject.toml constraints.txt proto finemotion; do
    cp -R "$SRC/$part" "$WORK/src/"
done
find "$WORK/src" -name __pycache__ -type d -prune -exec rm -rf {} +
rm -f "$WORK/src/finemotion/v1/"*_pb2.py "$WORK/src/finemotion/v1/"*_pb2.pyi \
      "$WORK/src/finemotion/v1/"*_pb2_grpc.py "$WORK/src/finemotion/v1/.gen-stamp"

# 2. A throw-away tool environment with the pinned code generator (the
#    project's "gen" extra), then the protobuf modules, generated into the
#    staged tree exactly as `make gen` does.
GEN_REQ=$("$PYTHON" -c 'import sys, tomllib; print(" ".join(tomllib.load(open(sys.argv[1], "rb"))["project"]["optional-dependencies"]["gen"]))' "$WORK/src/pyproject.toml")
step "tool environment: $GEN_REQ"
"$PYTHON" -m venv "$WORK/tools"
# shellcheck disable=SC2086
"$WORK/tools/bin/pip" install $PIP -c "$WORK/src/constraints.txt" $GEN_REQ
step "generating protobuf modules"
(cd "$WORK/src" && "$WORK/tools/bin/python" -m grpc_tools.protoc -I proto \
    --python_out=. --pyi_out=. --grpc_python_out=. proto/finemotion/v1/*.proto)

# 3. The wheel; it must contain the generated modules.
step "building the wheel"
# shellcheck disable=SC2086
"$WORK/tools/bin/pip" wheel $PIP --no-deps --wheel-dir "$WORK/dist" "$WORK/src"
set -- "$WORK/dist"/finemotion-*.whl
WHEEL=$1
"$PYTHON" - "$WHEEL" "$WORK/src/proto" <<'EOF'
import pathlib, sys, zipfile
names = set(zipfile.ZipFile(sys.argv[1]).namelist())
protos = sorted(pathlib.Path(sys.argv[2]).glob("finemotion/v1/*.proto"))
missing = [f"finemotion/v1/{p.stem}{suffix}" for p in protos for suffix in ("_pb2.py", "_pb2_grpc.py")
           if f"finemotion/v1/{p.stem}{suffix}" not in names]
if missing or not protos:
    sys.exit(f"install.sh: the wheel lacks generated modules: {missing or 'no protos found'}")
EOF

# 4. The runtime environment: the wheel and its dependencies only, at the
#    versions CI tests (constraints.txt).
step "installing $(basename "$WHEEL") into $VENV"
"$PYTHON" -m venv "$VENV"
# shellcheck disable=SC2086
"$VENV/bin/pip" install $PIP -c "$WORK/src/constraints.txt" "$WHEEL"
"$VENV/bin/finemotion" serve --help >/dev/null
step "done: $VENV/bin/finemotion"
