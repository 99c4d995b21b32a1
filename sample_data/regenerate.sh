#!/usr/bin/env bash
# Regenerate the bundled sample logs and their ground truth (deterministic: fixed seeds).
#   bash sample_data/regenerate.sh
set -euo pipefail
cd "$(dirname "$0")"
rcatool simulate --scenario case-a  --seed 0 --output case_a.parquet
rcatool simulate --scenario case-b  --seed 0 --output case_b.parquet
rcatool simulate --scenario healthy --seed 0 --output healthy.parquet
rcatool simulate --scenario case-b  --seed 0 --timestamps datetime --start 2026-03-01T08:00:00Z \
    --output case_b_timestamps.csv
