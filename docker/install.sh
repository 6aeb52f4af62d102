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
# Two more, for files that a build receives as BuildKit secrets (the
# Dockerfile); each is used only if the file it names exists and is not empty:
#   INSTALL_CA_BUNDLE   PEM bundle of the certificate authorities pip trusts
#                       (a TLS-intercepting gateway's, say); becomes PIP_CERT
#   INSTALL_PIP_CONFIG  a pip configuration file (index, credentials);
#                       becomes PIP_CONFIG_FILE
#
# VENV_DIR holds what the service runs and nothing it only builds or tests
# with: no pip or setuptools, no test suites of the dependencies, no C
# headers, no numpy build tools (f2py, distutils), no z3 command-line solver,
# and identical large files (z3-solver ships libz3.so twice) stored once.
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

if [ -n "${INSTALL_CA_BUNDLE:-}" ] && [ -s "$INSTALL_CA_BUNDLE" ]; then
    step "pip trusts the certificate authorities in $INSTALL_CA_BUNDLE"
    PIP_CERT=$INSTALL_CA_BUNDLE
    export PIP_CERT
fi
if [ -n "${INSTALL_PIP_CONFIG:-}" ] && [ -s "$INSTALL_PIP_CONFIG" ]; then
    step "pip reads the configuration file $INSTALL_PIP_CONFIG"
    PIP_CONFIG_FILE=$INSTALL_PIP_CONFIG
    export PIP_CONFIG_FILE
fi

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
#    versions CI tests (constraints.txt).  The tool environment's pip
#    installs into it (--python), so it needs no pip of its own.
step "installing $(basename "$WHEEL") into $VENV"
"$PYTHON" -m venv --without-pip "$VENV"
# shellcheck disable=SC2086
"$WORK/tools/bin/pip" --python "$VENV/bin/python" install $PIP -c "$WORK/src/constraints.txt" "$WHEEL"

# 5. Leave out what only builds or tests, keep one copy of identical files.
step "pruning $VENV"
"$VENV/bin/python" - "$VENV" <<'EOF'
import hashlib, os, shutil, sys, sysconfig

venv = sys.argv[1]
site = sysconfig.get_path("purelib", vars={"base": venv, "platbase": venv})


def size(top):
    return sum(os.lstat(os.path.join(d, f)).st_size for d, _, files in os.walk(top) for f in files)


before = size(venv)
doomed = [os.path.join(site, p) for p in ("numpy/f2py", "numpy/distutils", "numpy/_core/include", "z3/include")]
# numpy's build tools, and z3's command-line solver (22 MB; the service calls
# the library, z3/lib/libz3.so).
doomed += [os.path.join(venv, "bin", p) for p in ("f2py", "numpy-config", "z3")]
for top in sorted(os.listdir(site)):
    if top.startswith("finemotion"):
        continue  # the project's own files stay as the wheel has them
    for d, dirs, _ in os.walk(os.path.join(site, top)):
        doomed += [os.path.join(d, x) for x in dirs if x == "tests"]
        dirs[:] = [x for x in dirs if x != "tests"]
for path in doomed:
    if os.path.isdir(path) and not os.path.islink(path):
        shutil.rmtree(path)
    elif os.path.lexists(path):
        os.remove(path)
# Identical files of 1 MiB or more: each later one becomes a relative symlink.
first = {}
for d, dirs, files in os.walk(site):
    dirs.sort()
    for f in sorted(files):
        path = os.path.join(d, f)
        if os.path.islink(path) or os.path.getsize(path) < 1 << 20:
            continue
        with open(path, "rb") as fh:
            digest = hashlib.sha256(fh.read()).hexdigest()
        if digest in first:
            os.remove(path)
            os.symlink(os.path.relpath(first[digest], d), path)
        else:
            first[digest] = path
print(f"install.sh: {venv}: {before / 1e6:.0f} MB, pruned to {size(venv) / 1e6:.0f} MB", file=sys.stderr)
EOF
"$VENV/bin/finemotion" serve --help >/dev/null
# What the server and its worker processes import, and the health probe.
"$VENV/bin/python" -I -c "import finemotion.service.server, finemotion.service.worker_jobs, finemotion.service.health"
step "done: $VENV/bin/finemotion"
