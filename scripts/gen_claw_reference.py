#!/usr/bin/env python3
"""Writes reference trajectories of PDDM's D'Claw valve-turning task (Nagabandi et al. 2019,
google-research/pddm `pddm/envs/dclaw/dclaw_turn_env.py`, the LOOP paper's Claw-v1) for
loop-envs' parity test of Claw-v1.

The task's own code runs unchanged: DClawTurnEnv, its MujocoEnv base and its Robot (position
and velocity limits), from a clone of google-research/pddm (point PDDM at it), on PDDM's own
model files. What it needs but cannot have here is replaced by stand-ins:
  - mujoco_py (MuJoCo 2.0, not installable from PyPI) by a thin layer over the `mujoco` 3.17.0
    bindings: load_model_from_path, MjSim.step/forward/reset (mj_step, mj_forward, mj_resetData)
    and model.body_name2id;
  - gym (EzPickle, spaces, seeding, the registry) by empty stand-ins;
  - pddm.utils.helper_funcs (it imports TensorFlow) by its one function used here,
    angle_difference(x, y) = arctan2(sin(x - y), cos(x - y));
  - collections.Mapping (gone in Python 3.10) by collections.abc.Mapping.
PDDM's XML files end three includes with a stray `>` after `</mujocoinclude>`, which MuJoCo 2.0's
parser ignored and 3.x rejects: the script copies the files and drops it.

Each case starts an episode with the task's own reset (mj_resetData, then do_reset with the
hand's starting pose and a given valve angle and goal, instead of drawn ones), then applies fixed
float32 actions (Cases in crates/loop-envs/testdata/claw/<case>/):
  random:  valve 0.3, goal 2.0; 200 actions uniform in [-1.2, 1.2]^9 (some beyond the bounds,
           which the task clips; most ask for more than the 5 rad/s the Robot allows).
  slow:    valve -0.6, goal -2.5; 200 slow sinusoidal actions (within the velocity limit).
  near:    valve 0.5, goal 0.55 (within 0.1: both bonuses); 100 actions near the start pose.
Recorded per case: valve0 and goal [2] f64, actions [T, 9] f32, obs [T+1, 21] f64 (row 0: after
the reset), reward [T] f64, qpos [T+1, 19], qvel [T+1, 19].

Run: PDDM=/path/to/pddm PYTHONPATH=.deps/py python3 scripts/gen_claw_reference.py
"""
import collections
import collections.abc
import importlib
import os
import shutil
import sys
import tempfile
import types

import mujoco
import numpy as np

assert mujoco.__version__ == "3.17.0", f"need mujoco 3.17.0, found {mujoco.__version__}"
CLONE = os.environ.get("PDDM")
if not CLONE or not os.path.isfile(os.path.join(CLONE, "pddm/envs/dclaw/dclaw_turn_env.py")):
    sys.exit("set PDDM to a clone of github.com/google-research/pddm")
OUT = os.path.abspath(
    os.path.join(os.path.dirname(__file__), "..", "crates", "loop-envs", "testdata", "claw")
)


def module(name, **attrs):
    m = types.ModuleType(name)
    m.__dict__.update(attrs)
    sys.modules[name] = m
    return m


# --- stand-ins -----------------------------------------------------------------------------
collections.Mapping = collections.abc.Mapping


class EzPickle:
    def __init__(self, *args, **kwargs):
        pass


module("gym", Env=object)
module("gym.utils", EzPickle=EzPickle)
module("gym.utils.seeding", np_random=lambda seed=None: (np.random.RandomState(seed), seed))
module("gym.spaces", Box=lambda *a, **k: None, Dict=lambda *a, **k: None)
module("gym.envs")
module("gym.envs.registration", register=lambda **kwargs: None)
sys.modules["gym"].utils = sys.modules["gym.utils"]
sys.modules["gym"].spaces = sys.modules["gym.spaces"]
sys.modules["gym.utils"].seeding = sys.modules["gym.utils.seeding"]


class Model:
    """mujoco_py's PyMjModel, as far as the task uses it."""

    def __init__(self, m):
        self.__dict__["_m"] = m

    def __getattr__(self, name):
        return getattr(self._m, name)

    def body_name2id(self, name):
        return mujoco.mj_name2id(self._m, mujoco.mjtObj.mjOBJ_BODY, name)


class MjSim:
    def __init__(self, model):
        self.model = model
        self.data = mujoco.MjData(model._m)

    def step(self):
        mujoco.mj_step(self.model._m, self.data)

    def forward(self):
        mujoco.mj_forward(self.model._m, self.data)

    def reset(self):
        mujoco.mj_resetData(self.model._m, self.data)


def load_model_from_path(path):
    return Model(mujoco.MjModel.from_xml_path(path))


module("mujoco_py", load_model_from_path=load_model_from_path, MjSim=MjSim)
module("mujoco_py.builder", cymj=types.SimpleNamespace(set_warning_callback=lambda fn: None))


def angle_difference(x, y):
    return np.arctan2(np.sin(x - y), np.cos(x - y))


# --- PDDM's files, copied with the stray `>` dropped ----------------------------------------
TMP = tempfile.mkdtemp(prefix="pddm-")
for part in ["pddm/envs", "pddm/env_models"]:
    shutil.copytree(os.path.join(CLONE, part), os.path.join(TMP, part))
for root, _, files in os.walk(os.path.join(TMP, "pddm")):
    for f in files:
        if f.endswith(".xml"):
            p = os.path.join(root, f)
            text = open(p).read()
            fixed = text.replace("</mujocoinclude>>", "</mujocoinclude>")
            if fixed != text:
                open(p, "w").write(fixed)
# The packages, without pddm/envs/__init__.py (it imports every PDDM task and their deps).
module("pddm", __path__=[os.path.join(TMP, "pddm")])
module("pddm.envs", __path__=[os.path.join(TMP, "pddm/envs")])
module("pddm.utils", __path__=[])
module("pddm.utils.helper_funcs", angle_difference=angle_difference)
DClawTurnEnv = importlib.import_module("pddm.envs.dclaw.dclaw_turn_env").DClawTurnEnv


def start(env, valve, goal):
    """The task's reset with a given valve angle and goal instead of drawn ones."""
    env.sim.reset()
    env.sim.forward()
    pose = np.append(env.init_qpos[: env.n_jnt], valve)
    vel = np.append(env.init_qvel[: env.n_jnt], env.object_qv_init)
    return env.do_reset(pose, vel, [goal])


def run(case, env, valve, goal, actions):
    obs = [start(env, valve, goal)]
    qpos, qvel, reward = [env.sim.data.qpos.copy()], [env.sim.data.qvel.copy()], []
    for a in actions:
        o, r, done, _ = env.step(a.astype(np.float64))
        assert not done
        obs.append(o)
        reward.append(r)
        qpos.append(env.sim.data.qpos.copy())
        qvel.append(env.sim.data.qvel.copy())
    d = os.path.join(OUT, case)
    os.makedirs(d, exist_ok=True)
    np.save(os.path.join(d, "start.npy"), np.array([valve, goal], dtype=np.float64))
    np.save(os.path.join(d, "actions.npy"), actions.astype(np.float32))
    np.save(os.path.join(d, "obs.npy"), np.array(obs, dtype=np.float64))
    np.save(os.path.join(d, "reward.npy"), np.array(reward, dtype=np.float64))
    np.save(os.path.join(d, "qpos.npy"), np.array(qpos, dtype=np.float64))
    np.save(os.path.join(d, "qvel.npy"), np.array(qvel, dtype=np.float64))
    r = np.array(reward)
    print(f"{case}: reward mean {r.mean():.3f}, min {r.min():.3f}, max {r.max():.3f}; "
          f"final valve {obs[-1][-3]:.3f}")


def main():
    env = DClawTurnEnv()
    rng = np.random.default_rng(0)
    run("random", env, 0.3, 2.0, rng.uniform(-1.2, 1.2, (200, 9)).astype(np.float32))
    t = np.arange(200)[:, None]
    phase = np.arange(9)[None, :]
    run("slow", env, -0.6, -2.5, (0.3 * np.sin(t / 15.0 + phase)).astype(np.float32))
    # Near the starting pose in action units: act_mid + a * act_rng = init pose.
    base = (env.init_qpos[:9] - env.act_mid) / env.act_rng
    run("near", env, 0.5, 0.55,
        (base + 0.02 * rng.standard_normal((100, 9))).astype(np.float32))
    shutil.rmtree(TMP)


if __name__ == "__main__":
    main()
