#!/usr/bin/env bash
# Lints the API in proto/ with buf (rules in proto/buf.yaml: STANDARD and
# COMMENTS). Installs the pinned buf from the npm registry into .tools/ (not
# committed) when it is missing or another version. Extra arguments go to
# `buf lint`, e.g. --error-format=json.
# Exit status: 0 clean, 100 lint findings (buf's own code), other non-zero
# for an install or configuration failure.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

BUF_VERSION=1.76.0
TOOLS=.tools
BUF="$TOOLS/node_modules/.bin/buf"

installed=""
if [ -x "$BUF" ]; then
    installed="$("$BUF" --version 2>/dev/null || true)"
fi
if [ "$installed" != "$BUF_VERSION" ]; then
    command -v npm >/dev/null || { echo "proto-lint: npm is needed to install buf $BUF_VERSION" >&2; exit 2; }
    echo "proto-lint: installing buf $BUF_VERSION into $TOOLS/" >&2
    # The package brings its platform's binary as an optional dependency.
    npm install --prefix "$TOOLS" --no-audit --no-fund --loglevel=error "@bufbuild/buf@$BUF_VERSION" >&2
    installed="$("$BUF" --version)"
    [ "$installed" = "$BUF_VERSION" ] || { echo "proto-lint: buf reports version $installed, wanted $BUF_VERSION" >&2; exit 2; }
fi

"$BUF" lint proto "$@" && status=0 || status=$?
if [ "$status" -eq 0 ]; then
    echo "proto-lint: buf $BUF_VERSION lint proto: clean"
else
    echo "proto-lint: buf lint proto failed (exit $status)" >&2
fi
exit "$status"
