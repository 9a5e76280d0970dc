#!/usr/bin/env bash
# The main job on the shipped CartPole model: export the C, compile it, and verify it
# bit-exact against the Python reference in the closed loop and on random inputs.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-env.sh
.venv/bin/hypersnn-codegen export examples/cartpole/snn8-hdc.pt --out out/cartpole
.venv/bin/hypersnn-codegen verify examples/cartpole/snn8-hdc.pt --episodes 100 --max-steps 2000 \
  --random-inputs 1000000 --json out/cartpole/verify.json --quiet
