"""Scratch (not part of the package): local approach with another dense reward in the *training* envs
(evaluation keeps eq. 14 with a_a = b_a = 0.25). Seed 0, 30,000 env steps.

    python approach_reward_scratch.py effort C CONFIG OUT_DIR         eq. 14 - C * sum (u_i/u_lim_i)^2 / 4
    python approach_reward_scratch.py weights A_A B_A CONFIG OUT_DIR  A_A * M_tp + B_A * M_ta

A monkeypatch of the env's reward; the trainer is otherwise unchanged (1 worker, in-process).
"""
import sys

import sim2d.envs as envs
from agents.trainer import build_trainer, make_config

mode, args = sys.argv[1], sys.argv[2:]
if mode == "effort":
    c = float(args[0])
    dense = lambda r, m, effort: r - c * effort / 4.0  # noqa: E731
    config, out = args[1:3]
elif mode == "weights":
    a_a, b_a = float(args[0]), float(args[1])
    dense = lambda r, m, effort: a_a * m.m_tp_local + b_a * m.m_ta  # noqa: E731
    config, out = args[2:4]
else:
    raise SystemExit(f"mode {mode!r}: allowed effort, weights")

orig_reward, orig_init = envs.PlanarLineEnv._reward, envs.LocalApproachEnv.__init__


def _reward(self, e, m, effort):
    r, success = orig_reward(self, e, m, effort)
    if self.task == "approach" and not success and getattr(self, "_train_reward", False):
        r = dense(r, m, effort)
    return r, success


def _init(self, *a, train_reward=False, **k):
    orig_init(self, *a, **k)
    self._train_reward = train_reward


envs.PlanarLineEnv._reward, envs.LocalApproachEnv.__init__ = _reward, _init
cfg = make_config(config, {"steps": 30000, "seed": 0, "train_env_kwargs": {"train_reward": True}})
print(build_trainer(cfg, out, quiet=True).run().get("final_eval"))
