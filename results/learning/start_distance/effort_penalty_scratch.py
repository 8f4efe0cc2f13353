"""Scratch (not part of the package), run as `python effort_penalty_scratch.py C CONFIG OUT_DIR`: local approach with an effort penalty -c * sum (u_i/u_lim_i)^2 / 4 added to the eq. 14 dense reward (training envs only)."""
import sys
import sim2d.envs as envs
from agents.trainer import build_trainer, make_config
c = float(sys.argv[1])
orig = envs.PlanarLineEnv._reward
def _reward(self, e, m, effort):
    r, success = orig(self, e, m, effort)
    if self.task == "approach" and not success and getattr(self, "_train_effort", False):
        r -= c * effort / 4.0
    return r, success
envs.PlanarLineEnv._reward = _reward
orig_init = envs.LocalApproachEnv.__init__
def _init(self, *a, train_effort=False, **k):
    orig_init(self, *a, **k)
    self._train_effort = train_effort
envs.LocalApproachEnv.__init__ = _init
cfg = make_config(sys.argv[2], {"steps": 30000, "seed": 0, "train_env_kwargs": {"train_effort": True}})
print(build_trainer(cfg, sys.argv[3], quiet=True).run().get("final_eval"))
