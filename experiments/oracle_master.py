"""The learned sub-policies under the oracle master (not part of the package).

    python oracle_master.py GLOBAL.pt APPROACH.pt TIGHTEN.pt EPISODES

``sim2d.scripted.ScriptedMaster`` switches global -> approach -> tightening from the true errors
(stand-off reached, then the bolt head), while the three *learned* checkpoints drive the arm in
``plmr/Master-v0`` (FD-5, low). Episode i is reset with seed 1,000,000 + i, as ``plmr evaluate
--seed 1000000``, so the numbers sit beside the learned master's on the same episodes.
"""
import sys
import numpy as np
from agents.checkpoint import load_policy
from agents.trainer import EnvFactory
from agents.evaluate import evaluate_policy
from sim2d.scripted import ScriptedMaster
subs = {"global": sys.argv[1], "approach": sys.argv[2], "tighten": sys.argv[3]}
factory = EnvFactory(policy="master", damper="FD-5", difficulty="low", sub_policies=subs)
env = factory()
res = evaluate_policy(ScriptedMaster(env), lambda: env, int(sys.argv[4]), 1_000_000, max_steps=100)
print({k: res[k] for k in ("success_rate", "collision_rate", "episodes")})
