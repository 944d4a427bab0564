#!/usr/bin/env bash
# SAC speed, ours against Stable-Baselines3 in the same command: env steps per second of training
# (one update per step, batch 256, 256x256 networks) after 1000 random steps, one thread each.
# Needs torch and stable-baselines3 importable from TORCH_PY (not installed by setup or CI):
#   pip install --target /work/torch-py torch==2.15.0
#   pip install --target /work/sb3-py --no-deps stable-baselines3 cloudpickle
# usage: scripts/bench_sac_speed.sh [ENV=HalfCheetah-v5] [STEPS=3000]
set -euo pipefail
cd "$(dirname "$0")/.."
ENV=${1:-HalfCheetah-v5}
STEPS=${2:-3000}
BIN=${LOOP_RL_BIN:-./target/release/loop-rl}
[ -x "$BIN" ] || { scripts/setup.sh && cargo build --release --locked -p loop-rl; }
TORCH_PY=${TORCH_PY:-/work/sb3-py:/work/torch-py}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT

"$BIN" train --algo sac --env "$ENV" --steps "$STEPS" --seed 0 --out "$OUT/ours" \
  --set run.eval_every=1000 --set run.eval_episodes=1 --set run.threads=1 >/dev/null 2>&1
ours=$(awk -F, 'NR==1{for(i=1;i<=NF;i++)h[$i]=i; next} $1>1000{t+=1000/$h["env_steps_per_s"]; n+=1000} END{printf "%.2f", n/t}' "$OUT/ours/metrics.csv")
sb3=$(OMP_WAIT_POLICY=PASSIVE PYTHONPATH="$TORCH_PY:.deps/py" python3 scripts/bench_sb3_sac.py \
  --env "$ENV" --steps "$STEPS" --start 1000 --threads 1 | python3 -c 'import json,sys; print("%.2f" % json.load(sys.stdin)["env_steps_per_s"])')
echo "$ENV SAC env steps/s after 1000 random steps, 1 thread: loop-rl $ours, SB3 $sb3, ratio $(python3 -c "print('%.2f' % ($ours / $sb3))")x"
