"""Fixed observation normalisation of the DDPG networks (``[ddpg] obs_norm = "indicators"``, departure A14).

The Table 1 state indicators (:data:`sim2d.tasks.INDICATORS`) come in very different units and sizes:
joint angles of a few radians, platform and conductor offsets of millimetres, error vectors of
centimetres, metrics in (0, 1]. Fed raw, the millimetre-sized inputs are invisible to Glorot-initialised
first layers and the radian-sized ones dominate. The networks therefore see ``(S - offset) / scale``
per input, with ``scale`` the *typical magnitude* of that input below: fixed, deterministic (no running
statistics), derived from each indicator's meaning and the model constants, and registered as buffers
in the actor and the critic so it travels with every checkpoint.

Every entry is per element of the indicator (its size in :data:`sim2d.tasks.INDICATORS`). Offsets are
zero everywhere (all indicators are already centred on a natural zero, except the metrics, which are
bounded in (0, 1] and need no centring).
"""
from __future__ import annotations

import numpy as np

#: typical magnitude of each element of every Table 1 indicator (same order and sizes as INDICATORS)
INDICATOR_SCALES: dict[str, tuple[float, ...]] = {
    # platform offset from rest (m, m, rad): sways by millimetres at low wind, centimetres at high wind
    "P_m": (0.02, 0.02, 0.02),
    # platform velocity (m/s, m/s, rad/s)
    "V_m": (0.05, 0.05, 0.05),
    # joint angles (rad): already O(1), limits about +-2.8 rad
    "P_j": (1.0, 1.0, 1.0, 1.0),
    # joint rates (rad/s): the local policies' full-torque rate is 0.5 rad/s (20/40, 10/20, 2.5/5)
    "V_j": (0.5, 0.5, 0.5, 0.5),
    # sub-conductor node offsets from rest (m): millimetres at low wind, about a centimetre at high wind
    "C": (0.01,) * 8,
    # bolt head relative to the arm base (m, ~0.3 m reach of a link) and the unit bolt-axis direction
    "D": (0.3, 0.3, 1.0, 1.0),
    # metric in (0, 1], then the wrist error vector (m) at its metric scale (TaskThresholds 0.10 m)
    "M_wp": (1.0, 0.1, 0.1),
    # metric, then the tool error to the stand-off point (m) at its metric scale (0.10 m)
    "M_tp_g": (1.0, 0.1, 0.1),
    # metric, then the tool error to the bolt head (m) at its metric scale (0.03 m)
    "M_tp_a": (1.0, 0.03, 0.03),
    # metric, then the signed posture error (rad) at its metric scale (0.30 rad)
    "M_ta": (1.0, 0.3),
    # coaxiality metric in (0, 1]
    "M_tc": (1.0,),
    # metric to the screwed-down head, tightening progress (0-1)
    "M_tp_t": (1.0, 1.0),
}


def _check_table() -> None:
    from sim2d.tasks import INDICATORS

    names = [name for name, _, _ in INDICATORS]
    if sorted(names) != sorted(INDICATOR_SCALES):
        raise RuntimeError(f"INDICATOR_SCALES covers {sorted(INDICATOR_SCALES)}, the indicators are {sorted(names)}")
    for name, size, _ in INDICATORS:
        if len(INDICATOR_SCALES[name]) != size:
            raise RuntimeError(f"INDICATOR_SCALES[{name!r}] has {len(INDICATOR_SCALES[name])} entries, the indicator {size}")


def policy_obs_scale(policy: str, extra: tuple[str, ...] = (), proximity: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``(offset, scale)`` float32 vectors for the observation of sim2d policy ``policy`` (Table 1 subset),
    followed by the ``extra`` indicators its env observes (``env.unwrapped.extra_indicators``), and with
    ``proximity`` by the proximity features (A32; scale 1: they are already in 0..1 and -1..1)."""
    from sim2d.proximity import PROXIMITY_SIZE
    from sim2d.tasks import POLICY_INDICATORS

    _check_table()
    if policy not in POLICY_INDICATORS:
        raise ValueError(f"unknown policy {policy!r}: allowed {', '.join(POLICY_INDICATORS)}")
    names = POLICY_INDICATORS[policy] + tuple(extra)
    scale = np.concatenate([np.asarray(INDICATOR_SCALES[n], dtype=np.float32) for n in names]
                           + [np.ones(PROXIMITY_SIZE if proximity else 0, np.float32)])
    return np.zeros_like(scale), scale
