#!/usr/bin/env python3
"""Writes reference trajectories of gymnasium-robotics 1.4.2's AdroitHandPen-v1 (MuJoCo 3.17.0) for
loop-envs' parity test of AdroitHandPen-v1 and PenGoal-v1 (same physics, observation and reward).

Each case resets the environment with a given target orientation, running the task's own
reset_model with its random draw replaced by that goal, then applies 200 fixed float32 actions.
Cases (crates/loop-envs/testdata/adroit/<case>/):
  uniform: goal from Euler angles (-0.6, 0.45, 0), actions uniform in [-1.1, 1.1] (about 9 % of
           the components beyond the bounds, which the task clips); the pen drops.
  aligned: goal equal to the pen's starting orientation, actions uniform in [-0.4, 0.4]: the
           orientation bonuses (+10, +50) are earned, and the pen drops later.
Recorded per case: goal_quat [4] f64, actions [T, 24] f32, obs [T+1, 45] f64 (row 0: after the
reset), reward [T] f64, dropped [T] bool (the pen's height under 0.075 after the step).

Run: PYTHONPATH=.deps/py:/tmp/grpy python3 scripts/gen_adroit_reference.py, after
  python3 -m pip install --target /tmp/grpy --no-deps gymnasium-robotics==1.4.2 pettingzoo==1.25.0 jinja2 markupsafe
(importing gymnasium_robotics needs PettingZoo; the tests need only the files written here).
"""
import os
import warnings

import gymnasium as gym
import gymnasium_robotics
import mujoco
import numpy as np
from gymnasium_robotics.utils.rotations import euler2quat

assert gym.__version__ == "1.4.0", f"need gymnasium 1.4.0, found {gym.__version__}"
assert mujoco.__version__ == "3.17.0", f"need mujoco 3.17.0, found {mujoco.__version__}"
assert gymnasium_robotics.__version__ == "1.4.2", gymnasium_robotics.__version__
warnings.filterwarnings("ignore")

OUT = os.path.abspath(
    os.path.join(os.path.dirname(__file__), "..", "crates", "loop-envs", "testdata", "adroit")
)
STEPS = 200


def reset_with_goal(env, quat):
    """The task's reset (mj_resetData, then reset_model) with the target orientation `quat`."""
    env.reset(seed=0)
    mujoco.mj_resetData(env.model, env.data)
    # reset_model's body, with the drawn quaternion replaced:
    env.model.body_quat[env.target_obj_body_id] = quat
    env.set_state(env.init_qpos, env.init_qvel)
    env.pen_length = np.linalg.norm(
        env.data.site_xpos[env.obj_t_site_id] - env.data.site_xpos[env.obj_b_site_id]
    )
    env.tar_length = np.linalg.norm(
        env.data.site_xpos[env.tar_t_site_id] - env.data.site_xpos[env.tar_b_site_id]
    )
    return env._get_obs()


def main():
    gym.register_envs(gymnasium_robotics)
    env = gym.make("AdroitHandPen-v1").unwrapped
    env.reset(seed=0)
    pen_start = env.data.xquat[env.obj_body_id].copy()
    cases = {
        "uniform": (euler2quat(np.array([-0.6, 0.45, 0.0])), 1.1, 1),
        "aligned": (pen_start, 0.4, 2),
    }
    for name, (quat, scale, seed) in cases.items():
        rng = np.random.default_rng(seed)
        actions = rng.uniform(-scale, scale, size=(STEPS, 24)).astype(np.float32)
        obs = [reset_with_goal(env, quat)]
        rewards, dropped = [], []
        for a in actions:
            o, r, terminated, truncated, _ = env.step(a)
            assert not terminated and not truncated
            obs.append(o)
            rewards.append(r)
            dropped.append(bool(env.data.xpos[env.obj_body_id][2] < 0.075))
        d = os.path.join(OUT, name)
        os.makedirs(d, exist_ok=True)
        np.save(os.path.join(d, "goal_quat.npy"), np.asarray(quat, dtype=np.float64))
        np.save(os.path.join(d, "actions.npy"), actions)
        np.save(os.path.join(d, "obs.npy"), np.array(obs, dtype=np.float64))
        np.save(os.path.join(d, "reward.npy"), np.array(rewards, dtype=np.float64))
        np.save(os.path.join(d, "dropped.npy"), np.array(dropped, dtype=bool))
        r = np.array(rewards)
        print(
            f"{name}: reward {r.min():.3f}..{r.max():.3f}, bonus steps {(r > 5).sum()}, "
            f"+50 steps {(r > 30).sum()}, dropped steps {sum(dropped)}"
        )


if __name__ == "__main__":
    main()
