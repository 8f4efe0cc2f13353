"""The operation-policy interfaces as env keyword arguments (departures A22, A26; DESIGN.md section 7).

========  =====================================================================================
name      what each policy's env gets
========  =====================================================================================
paper     the paper's letter: world-frame Table 1 errors in, joint torques out, and the bolt
          advancing with the engaged socket's axial feed (so the approach can screw it down)
bolt      the learnable default: the local policies observe the tool error in the bolt's frame and
          command a tool twist (``frame="bolt"``, A22); the bolt turns only under the socket's own
          spin torque, which only the tightening policy (and the single policy) commands
          (``tightening="spin"``, A26); the global and single policies keep joint torques; they and the
          approach also sense the arm's clearances to the obstacles (``proximity=True``, A32); a master decision ends
          early when the active sub-policy's sub-goal holds (``period="subgoal"``, A30), and so does a
          local policy's lead-in (A29)
========  =====================================================================================

Explicit ``env_kwargs`` of a run config override these.
"""
from __future__ import annotations

INTERFACES = ("bolt", "paper")

_BOLT: dict[str, dict[str, str | bool]] = {
    "global": {"tightening": "spin", "proximity": True},
    "approach": {"frame": "bolt", "tightening": "spin", "period": "subgoal", "proximity": True},
    "tighten": {"frame": "bolt", "tightening": "spin", "period": "subgoal"},
    "single": {"tightening": "spin", "proximity": True},
    "master": {"tightening": "spin", "period": "subgoal"},
}


def interface_kwargs(policy: str, interface: str) -> dict[str, str | bool]:
    """The env keyword arguments of ``policy``'s env under ``interface`` (see the module doc)."""
    if interface not in INTERFACES:
        raise ValueError(f"interface {interface!r}: allowed {', '.join(map(repr, INTERFACES))}")
    return dict(_BOLT.get(policy, {})) if interface == "bolt" else {}
