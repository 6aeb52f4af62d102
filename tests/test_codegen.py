"""The generated protobuf code in the tree must match the .proto files."""

import importlib.resources
from pathlib import Path

import pytest
from grpc_tools import protoc

ROOT = Path(__file__).resolve().parent.parent
PROTO_DIR = ROOT / "proto"
PROTOS = sorted(PROTO_DIR.glob("finemotion/v1/*.proto"))
SUFFIXES = ("_pb2.py", "_pb2.pyi", "_pb2_grpc.py")


def _generate(out: Path) -> None:
    # Same invocation as `make gen` (python -m grpc_tools.protoc also adds
    # the bundled well-known-type protos to the include path).
    well_known = importlib.resources.files("grpc_tools") / "_proto"
    args = [
        "protoc",
        f"-I{PROTO_DIR}",
        f"--python_out={out}",
        f"--pyi_out={out}",
        f"--grpc_python_out={out}",
        *map(str, PROTOS),
        f"-I{well_known}",
    ]
    assert protoc.main(args) == 0, "protoc failed"


def test_there_are_protos():
    assert PROTO_DIR / "finemotion/v1/task.proto" in PROTOS


@pytest.mark.parametrize("proto", PROTOS, ids=lambda p: p.name)
def test_generated_code_is_current(proto, tmp_path):
    _generate(tmp_path)
    rel = proto.relative_to(PROTO_DIR).with_suffix("")
    for suffix in SUFFIXES:
        fresh = tmp_path / f"{rel}{suffix}"
        in_tree = ROOT / f"{rel}{suffix}"
        assert in_tree.exists(), f"{in_tree.relative_to(ROOT)} is missing: run `make gen`"
        assert in_tree.read_bytes() == fresh.read_bytes(), f"{in_tree.relative_to(ROOT)} is stale: run `make gen`"
