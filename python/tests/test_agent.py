"""loop_rl.load: a trained agent in a user's own loop, with RecordVideo, and its parts."""

import gymnasium
import numpy as np
import pytest

import loop_rl
from conftest import QUICK

LOOP_QUICK = {**QUICK, "sac.start_steps": 200, "model.train_every": 200, "model.max_epochs": 3,
              "planner.population": 50}


@pytest.fixture(scope="module")
def loop_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("agent") / "loop"
    return loop_rl.train("HalfCheetah-v5", "loop-sac", steps=400, seed=0, config=LOOP_QUICK,
                         out=out, progress=False)


def test_a_loaded_loop_agent_replays_its_own_evaluation(loop_run):
    agent = loop_rl.load(loop_run.run_dir)
    assert (agent.algo, agent.task, agent.step) == ("loop-sac", "HalfCheetah-v5", 400)
    # The run's last evaluation, replayed in our own loop: the same episode seed, the same
    # deterministic planner (its noise restarts after every evaluation) and the same return.
    env = gymnasium.make("loop_rl/HalfCheetah-v5")
    obs, _ = env.reset(seed=agent.eval_seed)
    agent.reset()
    total, done = 0.0, False
    while not done:
        action = agent.act(obs)
        assert action.shape == (6,) and action.dtype == np.float32
        assert np.all(np.abs(action) <= 1.0)
        obs, r, term, trunc, _ = env.step(action)
        total += r
        done = term or trunc
    assert total == agent.metrics["eval_return"][-1]
    sampled = agent.act(obs, deterministic=False)
    assert sampled.shape == (6,)


def test_actor_q_and_model_on_batches(loop_run):
    agent = loop_rl.load(loop_run.run_dir)
    obs = np.random.default_rng(0).normal(size=(5, 17))
    actions = agent.actor(obs)
    assert actions.shape == (5, 6)
    assert np.array_equal(agent.actor(obs[0]), actions[0])
    q = agent.q(obs, actions)
    assert q.shape == (5,) and np.all(np.isfinite(q))
    assert isinstance(agent.q(obs[0], actions[0]), float)
    q_min, q_mean = agent.q(obs, actions, which="min"), agent.q(obs, actions, which="mean")
    assert np.all(q_min <= q_mean + 1e-6)
    mean, var = agent.model.predict(obs, actions)
    members = mean.shape[0]
    assert mean.shape == var.shape == (members, 5, 18)  # next obs and the learned reward
    assert members >= len(agent.model.elites) > 0 and np.all(var > 0)
    with pytest.raises(ValueError, match="has 3 values per row, this agent's task has 17"):
        agent.actor(np.zeros(3))
    with pytest.raises(ValueError, match="which"):
        agent.q(obs, actions, which="max")


def test_an_agent_drives_a_recorded_episode(loop_run, tmp_path):
    pytest.importorskip("moviepy")
    agent = loop_rl.load(loop_run.run_dir)
    env = gymnasium.make("loop_rl/HalfCheetah-v5", render_mode="rgb_array", width=96, height=64)
    env = gymnasium.wrappers.RecordVideo(env, str(tmp_path / "videos"), disable_logger=True)
    obs, _ = env.reset(seed=0)
    agent.reset()
    for _ in range(20):
        obs, _, term, trunc, _ = env.step(agent.act(obs))
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 0


def test_agents_without_a_model_or_actor_say_so(tmp_path):
    run = loop_rl.train("Pendulum-v1", "sac", steps=200, seed=0, config=QUICK,
                        out=tmp_path / "sac", progress=False)
    agent = loop_rl.load(run.run_dir)
    assert agent.model is None
    obs = np.zeros(3)
    assert np.array_equal(agent.act(obs), agent.actor(obs))  # SAC's deterministic action
    with pytest.raises(FileNotFoundError):
        loop_rl.load(tmp_path / "nowhere")


def test_a_python_env_run_loads_with_its_env(tmp_path):
    run = loop_rl.train(gymnasium.make("Pendulum-v1"), "sac", steps=200, seed=0, config=QUICK,
                        out=tmp_path / "py", progress=False)
    with pytest.raises(ValueError, match="only the Python package can step"):
        loop_rl.load(run.run_dir)
    agent = loop_rl.load(run.run_dir, env=gymnasium.make("Pendulum-v1"))
    obs, _ = gymnasium.make("Pendulum-v1").reset(seed=0)
    assert agent.act(obs).shape == (1,)
