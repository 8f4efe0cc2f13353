"""Scratch (not part of the package), run as `python approach_weights_scratch.py A_A B_A CONFIG OUT_DIR`: local approach
with other eq. 14 weights a_a, b_a in the training envs' dense reward (evaluation keeps 0.25 / 0.25)."""
import sys
import sim2d.envs as envs
from sim2d import tasks
from agents.trainer import build_trainer, make_config
a_a, b_a = float(sys.argv[1]), float(sys.argv[2])
orig = envs.PlanarLineEnv._reward
def _reward(self, e, m, effort):
    r, success = orig(self, e, m, effort)
    if self.task == "approach" and not success and getattr(self, "_train_weights", False):
        r = a_a * m.m_tp_local + b_a * m.m_ta
    return r, success
envs.PlanarLineEnv._reward = _reward
orig_init = envs.LocalApproachEnv.__init__
def _init(self, *a, train_weights=False, **k):
    orig_init(self, *a, **k)
    self._train_weights = train_weights
envs.LocalApproachEnv.__init__ = _init
cfg = make_config(sys.argv[3], {"steps": 30000, "seed": 0, "train_env_kwargs": {"train_weights": True}})
print(build_trainer(cfg, sys.argv[4], quiet=True).run().get("final_eval"))
