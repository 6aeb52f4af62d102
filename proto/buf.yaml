# buf configuration of the finemotion API (package finemotion.v1).
# Run from the repository root with tools/proto-lint.sh (or `buf lint proto`).
version: v2
modules:
  # The module root is this directory, the same include root as `make gen`
  # (protoc -I proto), so imports read "finemotion/v1/task.proto".
  - path: .
lint:
  use:
    - STANDARD
    # A non-empty leading comment on every message, field, oneof, enum, enum
    # value, service and RPC.
    - COMMENTS
