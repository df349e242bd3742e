#!/usr/bin/env bash
# Reproduces every number and figure of pipeline/benches/BENCHMARKS.md (about 20 minutes on
# two cores; run it on a quiet machine):
#   bash pipeline/benches/run_all.sh
# Criterion's reports land in target/criterion/; the scaling figures and scaling.json in
# pipeline/benches/figures/ (committed); the OMPL table needs `pip install ompl`.
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo build --release
cargo bench -p pipeline --features bench --bench hot_paths
cargo bench -p pipeline --features bench --bench stages
cargo bench -p pipeline --features bench --bench planning
cargo run --release -p pipeline --example scaling
cargo run --release -p pipeline --example replan_timing -- 20
cargo run --release -p pipeline --example sweep_timing -- 5
if python3 -c "import ompl" 2>/dev/null; then
  python3 pipeline/benches/vs_ompl.py 5
else
  echo "the OMPL comparison is skipped: pip install ompl"
fi
