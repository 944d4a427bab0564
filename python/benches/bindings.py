"""Environment steps per second of loop-rl's SAC and LOOP-SAC through the Python bindings on
Gymnasium's own (Python) HalfCheetah-v5, against the same learners on the native Rust task and
against Stable-Baselines3's SAC on the same Python environment, all in one run.

Each loop-rl run trains ``--steps`` steps with an evaluation at ``--warmup`` and at the end; the
rate is the metrics row's ``env_steps_per_s`` at the end: the training steps between the two
evaluations (act, env step, learn; evaluation time excluded) per second of their wall time. The
warm-up covers SAC's random start (``sac.start_steps``) so that every timed step learns (and
LOOP-SAC plans). SB3 runs ``sb3_sac.py`` (same hyperparameters, same window) in a subprocess.

    PYTHONPATH=.deps/py python3 python/benches/bindings.py                 # loop-rl only
    PYTHONPATH=.deps/py python3 python/benches/bindings.py --sb3 /work/benchpy

``--sb3 DIR``: where PyTorch and stable-baselines3 are installed (pip --target DIR); benchmarks
only, never the tests. One thread each (``run.threads = 1``, ``torch.set_num_threads(1)``).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium

import loop_rl

HERE = Path(__file__).resolve().parent


def loop_rate(env, algo, steps, warmup, out, extra):
    config = {"run.eval_every": warmup, "run.eval_episodes": 1, "run.threads": 1,
              "run.checkpoint_every": steps, **extra}
    t = time.perf_counter()
    run = loop_rl.train(env, algo, steps=steps, seed=0, config=config, out=out, progress=False)
    wall = time.perf_counter() - t
    m = run.metrics
    assert m["step"][-1] == steps
    row = {"env_steps_per_s": float(m["env_steps_per_s"][-1]), "run_wall_s": round(wall, 1)}
    for col in ("plan_ms", "sac_ms", "model_ms"):
        if col in m:
            row[col] = round(float(m[col][-1]), 2)
    return row


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sac-steps", type=int, default=3000)
    p.add_argument("--loop-steps", type=int, default=2000)
    p.add_argument("--warmup", type=int, default=1500, help="SAC's timed window starts here")
    p.add_argument("--loop-warmup", type=int, default=1200)
    p.add_argument("--sb3", type=Path, help="pip --target directory with torch and SB3")
    p.add_argument("--skip-loop", action="store_true")
    args = p.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cases = [("sac", args.sac_steps, args.warmup, {})]
        if not args.skip_loop:
            cases.append(("loop-sac", args.loop_steps, args.loop_warmup, {}))
        for algo, steps, warmup, extra in cases:
            for where, env in (("native", "HalfCheetah-v5"),
                               ("python", gymnasium.make("HalfCheetah-v5"))):
                row = loop_rate(env, algo, steps, warmup, tmp / f"{algo}-{where}", extra)
                row.update(impl=f"loop-rl {algo}", env=f"{where} HalfCheetah-v5")
                print(json.dumps(row), flush=True)
                results.append(row)
        if args.sb3:
            env = {**os.environ, "PYTHONPATH": f"{args.sb3}:{os.environ.get('PYTHONPATH', '')}"}
            out = subprocess.run(
                [sys.executable, str(HERE / "sb3_sac.py"), "--steps", str(args.sac_steps),
                 "--warmup", str(args.warmup)],
                env=env, capture_output=True, text=True, check=True,
            )
            row = json.loads(out.stdout.strip().splitlines()[-1])
            row["env"] = "python HalfCheetah-v5"
            print(json.dumps(row), flush=True)
            results.append(row)
    rate = {(r["impl"], r["env"]): r["env_steps_per_s"] for r in results}
    print("\nratios (same run):")
    for algo in ("sac", "loop-sac"):
        n = rate.get((f"loop-rl {algo}", "native HalfCheetah-v5"))
        b = rate.get((f"loop-rl {algo}", "python HalfCheetah-v5"))
        if n and b:
            print(f"  {algo}: bindings / native = {b:.1f} / {n:.1f} = {b / n:.2f}")
    sb3 = rate.get(("sb3-sac", "python HalfCheetah-v5"))
    b = rate.get(("loop-rl sac", "python HalfCheetah-v5"))
    if sb3 and b:
        print(f"  sac: loop-rl bindings / SB3 = {b:.1f} / {sb3:.1f} = {b / sb3:.2f}")


if __name__ == "__main__":
    main()
