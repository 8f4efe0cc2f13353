"""Claim rules on synthetic curves: each verdict is reachable (no rule that cannot fail)."""
from __future__ import annotations

from reproductions.claims import INCONCLUSIVE, NOT_REPRODUCED, REPRODUCED, claim_c2_eval

STEPS = [0.0, 1000.0, 2000.0, 3000.0, 4000.0, 5000.0]


def _seeds(curves: list[list[float]]) -> list[dict[str, list[float]]]:
    return [{"env_steps": STEPS, "return_mean": c, "success_rate": [0.5] * len(c), "collision_rate": [0.1] * len(c),
             "seed": [float(k)] * len(c)} for k, c in enumerate(curves)]


PLAIN = _seeds([[-200, -190, -150, -120, -100, -90], [-200, -180, -160, -110, -95, -85], [-200, -195, -140, -130, -100, -95]])


def test_c2_reproduced_when_imitation_starts_at_plain_ddpgs_final_level_and_keeps_it():
    imit = _seeds([[30, 20, 25, 28, 30, 31], [25, 22, 20, 26, 29, 30], [35, 30, 28, 31, 33, 34]])
    c = claim_c2_eval({"imitation": imit, "ddpg": PLAIN})
    assert c.verdict == REPRODUCED and "t* = 0" in c.numbers[0]


def test_c2_not_reproduced_when_fine_tuning_loses_the_clone():
    imit = _seeds([[30, -200, -200, -199, -180, -150], [25, -200, -190, -195, -170, -140], [35, -199, -200, -185, -160, -145]])
    c = claim_c2_eval({"imitation": imit, "ddpg": PLAIN})
    assert c.verdict == NOT_REPRODUCED and "ends below" in c.cause


def test_c2_not_reproduced_when_imitation_is_slow():
    imit = _seeds([[-200, -199, -198, -150, -95, -80]] * 3)
    assert claim_c2_eval({"imitation": imit, "ddpg": PLAIN}).verdict == NOT_REPRODUCED


def test_c2_inconclusive_with_too_few_seeds():
    imit = _seeds([[30, 20, 25, 28, 30, 31]])
    assert claim_c2_eval({"imitation": imit, "ddpg": PLAIN}).verdict == INCONCLUSIVE
