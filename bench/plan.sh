#!/usr/bin/env bash
# RRT expert benchmark: plan time, success per family and scan, collision checks per second.
exec "$(dirname "$0")/../.venv/bin/ptpnet" bench plan --json "$@"
