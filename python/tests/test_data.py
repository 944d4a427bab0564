"""Datasets as D4RL dicts, and offline training through Python."""

import gymnasium
import numpy as np
import pytest

import loop_rl
from conftest import QUICK


def random_dataset(rows=600, seed=0):
    """Random-policy Pendulum episodes in D4RL's layout (200-step episodes end in a timeout)."""
    env = gymnasium.make("loop_rl/Pendulum-v1")
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    cols = {k: [] for k in ("observations", "actions", "rewards", "terminals", "timeouts")}
    for _ in range(rows):
        a = rng.uniform(-2, 2, size=1).astype(np.float32)
        nxt, r, term, trunc, _ = env.step(a)
        for k, v in zip(cols, (obs, a, r, term, trunc)):
            cols[k].append(v)
        obs = env.reset()[0] if term or trunc else nxt
    return {
        "observations": np.array(cols["observations"], dtype=np.float32),
        "actions": np.array(cols["actions"], dtype=np.float32),
        "rewards": np.array(cols["rewards"], dtype=np.float32),
        "terminals": np.array(cols["terminals"]),
        "timeouts": np.array(cols["timeouts"]),
    }


def test_write_read_and_qlearning_follow_d4rl(tmp_path):
    data = random_dataset()
    for name in ("d.hdf5", "d.npz"):
        loop_rl.write_dataset(data, tmp_path / name, env_id="Pendulum-v1", kind="random")
        back = loop_rl.read_dataset(tmp_path / name)
        for k in data:
            assert np.array_equal(back[k], data[k]), (name, k)
    q = loop_rl.qlearning_dataset(tmp_path / "d.hdf5")
    # Every row but the last and the timeout rows (D4RL's qlearning_dataset).
    keep = np.flatnonzero(~data["timeouts"][:-1])
    assert np.array_equal(q["observations"], data["observations"][keep])
    assert np.array_equal(q["next_observations"], data["observations"][keep + 1])
    assert np.array_equal(q["terminals"], data["terminals"][keep])
    assert np.array_equal(loop_rl.qlearning_dataset(data)["rewards"], q["rewards"])
    with pytest.raises(ValueError, match="next_obs"):
        loop_rl.qlearning_dataset(data, next_obs="later")
    with pytest.raises(KeyError, match="no `actions`"):
        loop_rl.qlearning_dataset({"observations": data["observations"]})
    with pytest.raises(FileNotFoundError):
        loop_rl.read_dataset(tmp_path / "missing.hdf5")


@pytest.mark.parametrize("algo", ["crr", "loop-crr"])
def test_offline_training_from_a_dict_and_from_a_file_agree(tmp_path, algo):
    data = random_dataset()
    config = {**QUICK, "run.eval_every": 50, "model.max_epochs": 3, "planner.population": 30}
    loop_rl.write_dataset(data, tmp_path / "d.npz", env_id="Pendulum-v1", kind="random")
    from_file = loop_rl.train(algo=algo, dataset=tmp_path / "d.npz", steps=100, seed=0,
                              config=config, out=tmp_path / "file", progress=False)
    from_dict = loop_rl.train("Pendulum-v1", algo, dataset=data, steps=100, seed=0,
                              config=config, out=tmp_path / "dict", progress=False)
    assert from_file.task == from_dict.task == "Pendulum-v1"
    a, b = from_file.metrics, from_dict.metrics
    for col in ("step", "eval_return", "q_loss"):
        assert np.array_equal(a[col], b[col], equal_nan=True), col
    agent = loop_rl.load(from_dict.run_dir)
    assert agent.act(np.zeros(3)).shape == (1,)
    with pytest.raises(ValueError, match="acts deterministically only"):
        agent.act(np.zeros(3), deterministic=False)
