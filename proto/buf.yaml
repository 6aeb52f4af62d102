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
  ignore_only:
    # Verdict (PROVED, REFUTED, UNKNOWN) and Method (EXACT_RATIONAL, Z3_LRA,
    # SIMULATION) predate the rule. The names are part of the API: the proto3
    # JSON form of a certificate spells them, and so do the generated Python
    # constants (certificate_pb2.PROVED). Adding the VERDICT_ / METHOD_
    # prefixes is a breaking rename, left to an explicit API decision. The
    # exemption covers this one rule in this one file (ObligationKind there
    # already conforms); every other file keeps the rule.
    ENUM_VALUE_PREFIX:
      - finemotion/v1/certificate.proto
