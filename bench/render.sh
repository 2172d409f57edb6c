#!/usr/bin/env bash
# Renderer benchmark: views/s at 640x480 with depth noise, median render time, JIT warm-up,
# the 216-view rig capture time with writing, and peak RSS, as JSON.
exec "$(dirname "$0")/../.venv/bin/ptpnet" bench render --json "$@"
