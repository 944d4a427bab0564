"""Environment steps per second of loop-rl's SAC and LOOP-SAC through the Python bindings on
Gymnasium's own (Python) HalfCheetah-v5, against the same learners on the native Rust task and
against Stable-Baselines3's SAC on the same Python environment, all in one run.

Each measurement is a fresh process (a process's history — allocator, caches — moves a run's
speed by tens of percent on these shared machines), native and bindings alternate, and each
pair repeats ``--repeats`` times; the report gives every rate and the ratio of the medians.
A loop-rl run trains ``steps`` steps with an evaluation at ``warmup`` and at the end; its rate
is the final metrics row's ``env_steps_per_s``: the training steps between the two evaluations
(act, env step, learn; evaluation excluded) per second. The warm-up covers SAC's random start
(``sac.start_steps`` = 1000), so every timed step learns (and LOOP-SAC plans). SB3 runs
``sb3_sac.py`` (the same hyperparameters and window).

    scripts/bench_python.sh                  # installs torch + SB3 into .deps/bench, runs this
    PYTHONPATH=.deps/py python3 python/benches/bindings.py                 # loop-rl only

``--sb3 DIR``: where PyTorch and stable-baselines3 are installed (pip --target DIR); benchmarks
only, never the tests. One thread each (``run.threads = 1``, ``torch.set_num_threads(1)``).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCHEDULE = {"sac": (3000, 1500), "loop-sac": (1600, 1100)}  # steps, warm-up


def one(algo, where, python_env, out):
    """One training run in this process; prints its JSON row."""
    import gymnasium

    import loop_rl

    steps, warmup = SCHEDULE[algo]
    env = "HalfCheetah-v5" if where == "native" else gymnasium.make(python_env)
    config = {"run.eval_every": warmup, "run.eval_episodes": 1, "run.threads": 1,
              "run.checkpoint_every": steps}
    run = loop_rl.train(env, algo, steps=steps, seed=0, config=config, out=out, progress=False)
    m = run.metrics
    row = {"impl": f"loop-rl {algo}", "env": f"{where} "
           + ("HalfCheetah-v5" if where == "native" else python_env),
           "env_steps_per_s": float(m["env_steps_per_s"][-1])}
    for col in ("plan_ms", "sac_ms", "model_ms"):
        if col in m:
            row[col] = round(float(m[col][-1]), 2)
    print(json.dumps(row), flush=True)


def spawn(args_list, env=None):
    out = subprocess.run([sys.executable, *args_list], env=env, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sb3", type=Path, help="pip --target directory with torch and SB3")
    p.add_argument("--only", choices=list(SCHEDULE), help="one learner only")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--python-env", default="HalfCheetah-v5",
                   help="the Gymnasium id stepped from Python (loop_rl/HalfCheetah-v5: our task "
                        "through the wrapper, the same trajectories as the native one)")
    p.add_argument("--one", nargs=3, metavar=("ALGO", "WHERE", "OUT"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one:
        one(args.one[0], args.one[1], args.python_env, args.one[2])
        return
    rates = {}
    with tempfile.TemporaryDirectory() as tmp:
        for algo in SCHEDULE:
            if args.only and algo != args.only:
                continue
            for k in range(args.repeats):
                order = ("native", "python") if k % 2 == 0 else ("python", "native")
                for where in order:
                    row = spawn([__file__, "--python-env", args.python_env, "--one", algo, where,
                                 f"{tmp}/{algo}-{where}-{k}"])
                    print(json.dumps(row), flush=True)
                    rates.setdefault((algo, where), []).append(row["env_steps_per_s"])
        if args.sb3 and args.only != "loop-sac":
            env = {**os.environ, "PYTHONPATH": f"{args.sb3}:{os.environ.get('PYTHONPATH', '')}"}
            for _ in range(args.repeats):
                row = spawn([str(HERE / "sb3_sac.py"), "--steps", "3000", "--warmup", "1500"],
                            env=env)
                print(json.dumps(row), flush=True)
                rates.setdefault(("sb3", "python"), []).append(row["env_steps_per_s"])
    med = {k: statistics.median(v) for k, v in rates.items()}
    print("\nmedians and ratios (same run):")
    for algo in SCHEDULE:
        n, b = med.get((algo, "native")), med.get((algo, "python"))
        if n and b:
            print(f"  {algo}: bindings {b:.2f} / native {n:.2f} env steps/s = {b / n:.2f}")
    if med.get(("sb3", "python")) and med.get(("sac", "python")):
        b, s = med[("sac", "python")], med[("sb3", "python")]
        print(f"  sac: loop-rl bindings {b:.1f} / SB3 {s:.1f} env steps/s = {b / s:.2f}")


if __name__ == "__main__":
    main()
