"""The imitation expert of the global obstacle-avoidance policy (Sect. 2.2.3 of Zheng & Wu 2021).

* :mod:`agents.expert.checker` — batched collision checks (agree with ``sim2d.geometry.collisions``);
* :mod:`agents.expert.planner` — the planner expert pi*_g: RRT forest in joint space, dynamic
  re-checking, joint-rate tracking (:class:`~agents.expert.planner.PlannerExpert`);
* :mod:`agents.expert.dataset` — the dataset D = {<S, u*>} rolled out with the planner expert;
* :mod:`agents.expert.forest` — the learnable expert: a scikit-learn random forest fitted on D.
"""
