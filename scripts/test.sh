#!/usr/bin/env bash
# The whole test suite, as README.md gives it and .ci/run calls it.
# Installs what the tests need itself, so that it passes on a fresh machine.
set -euo pipefail
cd "$(dirname "$0")/.."

# Debian tools the tests call (the vcan and cantools tests install their own).
if ! command -v systemd-analyze >/dev/null 2>&1; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq systemd >/dev/null
fi

echo "== format and lints"
cargo fmt --all -- --check
cargo clippy --all-targets --release -- -D warnings

echo "== tests"
cargo test --release --all-targets

echo "== docs"
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --quiet
