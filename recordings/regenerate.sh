#!/usr/bin/env bash
# Regenerates every recording (and its ground-truth map) from its scene:
#   bash recordings/regenerate.sh
# Deterministic: the same scene gives byte-identical files.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
for scene in recordings/scenes/*.toml; do
  name=$(basename "$scene" .toml)
  ./target/release/digit-planner simulate "$scene" --out "recordings/$name.mcap"
done
