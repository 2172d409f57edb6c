#!/usr/bin/env bash
# PtPNet latency at batch 1 (compact and densenet169 in one run), UNet latency, as JSON.
# Extra arguments go to the verb, e.g. `bench/inference.sh --n 100`.
set -euo pipefail
cd "$(dirname "$0")/.."
PTPNET=ptpnet
if [[ -x .venv/bin/ptpnet ]]; then
    PTPNET=.venv/bin/ptpnet
fi
exec "$PTPNET" bench inference --json "$@"
