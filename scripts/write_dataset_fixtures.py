"""Writes small datasets in the layouts loop-rl reads, for crates/loop-rl/tests/it/data.rs.

usage: python3 scripts/write_dataset_fixtures.py OUT_DIR

OUT_DIR gets:
  d4rl.hdf5          D4RL layout as h5py writes it (float32 arrays, bool terminals/timeouts,
                     next_observations, a `metadata/` group like D4RL's files)
  d4rl_legacy.hdf5   the older D4RL form: float64 observations, float32 terminals, no timeouts
  d4rl.npz           the D4RL arrays as numpy writes them (float64 rewards, bool flags)
  minari/            a Minari dataset (minari.create_dataset_from_buffers, HDF5 storage)
  bad_missing.hdf5   no `actions`
  bad_lengths.hdf5   `rewards` one row short
  bad_nan.hdf5       a NaN in `observations` row 3
  d4rl_compressed.npz  d4rl.npz as numpy's savez_compressed writes it (deflated members)
  bad_flag_<v>.hdf5/.npz  float32 `terminals` holding <v> (nan, 0.5, 7) in row 4; <v> = byte:
                     bool `terminals` whose row 4 is the byte 7 (a view of uint8 as bool)
  bad_lzf.hdf5       `terminals` compressed with h5py's lzf filter, which libhdf5 lacks
  bad_fill.hdf5      a 3 kB file whose arrays claim 2e9 rows of unwritten fill values
  expected.npz       what D4RL's qlearning_dataset returns for d4rl.hdf5 and d4rl_legacy.hdf5,
                     computed here by the rules of d4rl.qlearning_dataset (terminate_on_end=False)
  expected.json      per-file facts: rows, episodes, episode returns, Minari's task id
"""

import json
import os
import sys

import h5py
import numpy as np

OUT = sys.argv[1]
os.makedirs(OUT, exist_ok=True)
rng = np.random.default_rng(7)
OBS, ACT = 3, 2


def episodes(lengths, last_terminal):
    """Step-wise rows of consecutive episodes; episode k ends in a terminal if last_terminal[k],
    else in a timeout."""
    obs, acts, rews, terms, touts, nxt = [], [], [], [], [], []
    for length, terminal in zip(lengths, last_terminal):
        traj = rng.normal(size=(length + 1, OBS)).astype(np.float32)
        obs.append(traj[:-1])
        nxt.append(traj[1:])
        acts.append(rng.uniform(-1, 1, size=(length, ACT)).astype(np.float32))
        rews.append(rng.normal(size=length).astype(np.float32))
        t = np.zeros(length, dtype=bool)
        o = np.zeros(length, dtype=bool)
        (t if terminal else o)[-1] = True
        terms.append(t)
        touts.append(o)
    cat = np.concatenate
    return dict(
        observations=cat(obs),
        actions=cat(acts),
        rewards=cat(rews),
        terminals=cat(terms),
        timeouts=cat(touts),
        next_observations=cat(nxt),
    )


def qlearning(d, max_episode_steps=1000):
    """d4rl.qlearning_dataset's selection rules, terminate_on_end=False."""
    n = d["rewards"].shape[0]
    use_timeouts = "timeouts" in d
    out = dict(obs=[], next_obs=[], actions=[], rewards=[], terminated=[])
    episode_step = 0
    for i in range(n - 1):
        final = d["timeouts"][i] if use_timeouts else episode_step == max_episode_steps - 1
        if final:
            episode_step = 0
            continue
        if bool(d["terminals"][i]):
            episode_step = 0
        out["obs"].append(d["observations"][i])
        out["next_obs"].append(d["observations"][i + 1])
        out["actions"].append(d["actions"][i])
        out["rewards"].append(d["rewards"][i])
        out["terminated"].append(bool(d["terminals"][i]))
        episode_step += 1
    return {k: np.array(v) for k, v in out.items()}


def returns(d):
    ends = np.flatnonzero(np.logical_or(d["terminals"], d.get("timeouts", np.zeros(1, bool))))
    out, start = [], 0
    for e in ends:
        out.append(float(np.sum(d["rewards"][start : e + 1], dtype=np.float64)))
        start = e + 1
    if start < len(d["rewards"]):
        out.append(float(np.sum(d["rewards"][start:], dtype=np.float64)))
    return out


def write_h5(path, arrays, extra=None):
    with h5py.File(path, "w") as f:
        for k, v in arrays.items():
            f.create_dataset(k, data=v)
        if extra:
            extra(f)


expected = {}

main = episodes([5, 4, 6], [True, False, False])
write_h5(
    os.path.join(OUT, "d4rl.hdf5"),
    main,
    lambda f: f.create_dataset("metadata/algorithm", data="SAC"),
)
expected["d4rl.hdf5"] = dict(rows=15, episodes=3, returns=returns(main))

# Legacy: a terminal at row 400, then 1200 rows without timeouts. D4RL's rule cuts where its step
# counter reaches 999; the terminal row resets it to 0 and is then counted, so row 401 is step 1
# and the cut (which qlearning_dataset skips) is row 1399.
legacy = episodes([401, 1200], [True, False])
legacy.pop("timeouts")
legacy.pop("next_observations")
legacy["observations"] = legacy["observations"].astype(np.float64)
legacy["terminals"] = legacy["terminals"].astype(np.float32)
write_h5(os.path.join(OUT, "d4rl_legacy.hdf5"), legacy)
legacy_q = qlearning(legacy)
expected["d4rl_legacy.hdf5"] = dict(rows=1601, transitions=int(legacy_q["rewards"].shape[0]))

main_q = qlearning(main)
np.savez(
    os.path.join(OUT, "expected.npz"),
    **{f"d4rl_{k}": v for k, v in main_q.items()},
    **{f"legacy_{k}": v for k, v in legacy_q.items()},
)

np.savez(
    os.path.join(OUT, "d4rl.npz"),
    observations=main["observations"],
    actions=main["actions"],
    rewards=main["rewards"].astype(np.float64),
    terminals=main["terminals"],
    timeouts=main["timeouts"],
)

missing = dict(main)
missing.pop("actions")
write_h5(os.path.join(OUT, "bad_missing.hdf5"), missing)
short = dict(main)
short["rewards"] = short["rewards"][:-1]
write_h5(os.path.join(OUT, "bad_lengths.hdf5"), short)
nan = {k: v.copy() for k, v in main.items()}
nan["observations"][3, 1] = np.nan
write_h5(os.path.join(OUT, "bad_nan.hdf5"), nan)

np.savez_compressed(
    os.path.join(OUT, "d4rl_compressed.npz"),
    observations=main["observations"],
    actions=main["actions"],
    rewards=main["rewards"].astype(np.float64),
    terminals=main["terminals"],
    timeouts=main["timeouts"],
)
for label, value in [("nan", np.nan), ("0.5", 0.5), ("7", 7.0)]:
    flagged = {k: v.copy() for k, v in main.items()}
    flagged["terminals"] = flagged["terminals"].astype(np.float32)
    flagged["terminals"][4] = value
    write_h5(os.path.join(OUT, f"bad_flag_{label}.hdf5"), flagged)
    np.savez(os.path.join(OUT, f"bad_flag_{label}.npz"), **flagged)
flagged = {k: v.copy() for k, v in main.items()}
raw = flagged["terminals"].astype(np.uint8)
raw[4] = 7
flagged["terminals"] = raw.view(bool)
write_h5(os.path.join(OUT, "bad_flag_byte.hdf5"), flagged)
np.savez(os.path.join(OUT, "bad_flag_byte.npz"), **flagged)
with h5py.File(os.path.join(OUT, "bad_lzf.hdf5"), "w") as f:
    for k, v in main.items():
        f.create_dataset(k, data=v, compression="lzf" if k == "terminals" else None)
with h5py.File(os.path.join(OUT, "bad_fill.hdf5"), "w") as f:
    rows = 2_000_000_000
    f.create_dataset("observations", shape=(rows, OBS), dtype="f4")
    f.create_dataset("actions", shape=(rows, ACT), dtype="f4")
    f.create_dataset("rewards", shape=(rows,), dtype="f4")
    f.create_dataset("terminals", shape=(rows,), dtype=bool)
    f.create_dataset("timeouts", shape=(rows,), dtype=bool)

# Minari: three episodes of Pendulum-v1's spaces (3-D obs, 1-D action), HDF5 storage.
os.environ["MINARI_DATASETS_PATH"] = os.path.join(OUT, "minari-root")
import gymnasium as gym  # noqa: E402
import minari  # noqa: E402
from minari.data_collector.episode_buffer import EpisodeBuffer  # noqa: E402

buffers, minari_returns, minari_rows = [], [], 0
for k, (length, terminal) in enumerate([(4, False), (3, True), (5, False)]):
    o = rng.normal(size=(length + 1, 3)).astype(np.float32)
    a = rng.uniform(-2, 2, size=(length, 1)).astype(np.float32)
    r = rng.normal(size=length)
    term = np.zeros(length, dtype=bool)
    trunc = np.zeros(length, dtype=bool)
    (term if terminal else trunc)[-1] = True
    buffers.append(
        EpisodeBuffer(
            id=k, observations=o, actions=a, rewards=r, terminations=term, truncations=trunc
        )
    )
    minari_returns.append(float(np.sum(r)))
    minari_rows += length
    if k == 0:
        np.savez(os.path.join(OUT, "minari_episode0.npz"), observations=o, actions=a)
minari.create_dataset_from_buffers(
    "pendulum/fixture-v0",
    buffers,
    env=gym.make("Pendulum-v1"),
    algorithm_name="random",
    data_format="hdf5",
)
expected["minari"] = dict(
    rows=minari_rows,
    episodes=3,
    returns=minari_returns,
    env_id="Pendulum-v1",
    path="minari-root/pendulum/fixture-v0",
)

with open(os.path.join(OUT, "expected.json"), "w") as f:
    json.dump(expected, f, indent=1)
print("wrote", OUT)
