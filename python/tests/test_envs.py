"""Our tasks as Gymnasium environments: registration, check_env, bitwise parity with the CLI."""

import subprocess

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import loop_rl

TASKS = loop_rl.task_ids()


def test_every_cli_task_is_registered_under_the_namespace(cli):
    listed = subprocess.run([cli, "env", "list"], capture_output=True, text=True, check=True)
    cli_ids = [line.split()[0] for line in listed.stdout.splitlines()[1:] if line.strip()]
    assert cli_ids == TASKS
    for task in TASKS:
        assert f"loop_rl/{task}" in gymnasium.registry


@pytest.mark.parametrize("task", TASKS)
def test_check_env_passes(task):
    env = gymnasium.make(f"loop_rl/{task}")
    assert isinstance(env.unwrapped, gymnasium.Env)
    assert env.observation_space.dtype == np.float64
    assert env.action_space.dtype == np.float32
    check_env(env.unwrapped)
    # The registered time limit truncates, never terminates.
    assert env.spec.max_episode_steps is not None


@pytest.mark.parametrize("task", TASKS)
def test_a_trajectory_equals_the_cli_rollout_bit_for_bit(task, cli, tmp_path):
    env = gymnasium.make(f"loop_rl/{task}")
    env.reset(seed=0)
    state = env.unwrapped.state()
    if state is None:
        pytest.skip(f"{task} has no settable state (the CLI's rollout needs one)")
    rng = np.random.default_rng(7)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, size=(40, low.shape[0])).astype(np.float32)
    np.save(tmp_path / "state.npy", state)
    np.save(tmp_path / "actions.npy", actions)
    subprocess.run(
        [cli, "env", "rollout", "--env", task, "--init-state", tmp_path / "state.npy",
         "--actions", tmp_path / "actions.npy", "--out", tmp_path / "out.npz"],
        check=True, capture_output=True,
    )
    ref = np.load(tmp_path / "out.npz")

    # The CLI's rule: reset with seed 0, set the state, step every action.
    env.reset(seed=0)
    first = env.unwrapped.set_state(state)
    obs, rewards, terminated, truncated = [first], [], [], []
    for a in actions:
        o, r, term, trunc, _ = env.unwrapped.step(a)
        obs.append(o)
        rewards.append(r)
        terminated.append(term)
        truncated.append(trunc)
    assert np.array_equal(np.array(obs), ref["obs"])
    assert np.array_equal(np.array(rewards), ref["reward"])
    assert np.array_equal(np.array(terminated), ref["terminated"])
    assert np.array_equal(np.array(truncated), ref["truncated"])


def test_seeded_resets_repeat_and_actions_are_checked():
    env = gymnasium.make("loop_rl/HalfCheetah-v5")
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="takes shape"):
        env.unwrapped.step(np.zeros(2, dtype=np.float32))
    with pytest.raises(ValueError, match="non-finite"):
        env.unwrapped.step(np.full(6, np.nan, dtype=np.float32))


def test_cost_tasks_report_the_cost_in_info():
    env = gymnasium.make("loop_rl/Drift-v0-loop")
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert "cost" in info and isinstance(info["cost"], float)


def test_mujoco_tasks_render_rgb_frames():
    env = gymnasium.make("loop_rl/HalfCheetah-v5", render_mode="rgb_array", width=64, height=48)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 0  # a scene, not a blank image
    with pytest.raises(ValueError, match="no frames"):
        gymnasium.make("loop_rl/Pendulum-v1", render_mode="rgb_array")
