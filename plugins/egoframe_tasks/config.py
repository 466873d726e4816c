"""Configuration of the built-in tasks (light: no heavy imports)."""

from __future__ import annotations

import attrs

from egoframe.config import field


@attrs.frozen
class TaskConfig:
    """Weights of the step reward (supplement eqs. 4-7) and of the episode score (eqs. 8-11).

    Step rewards on a predicted step motion (dx lateral, dy forward, dyaw):

    * forward:  ``progress_weight·dy − lateral_weight·|dx| − heading_weight·|yaw + dyaw|``
    * backward: ``−progress_weight·dy − lateral_weight·|dx| − heading_weight·|yaw + dyaw|``
    * turn_left:  ``turn_weight·dyaw``;  turn_right: ``−turn_weight·dyaw``

    With the defaults (2, 1, 0, 1) these are exactly eqs. 4-7. ``yaw`` is the heading integrated
    from the model's own predictions (never the simulator's true pose).

    Episode scores on the net displacement (x, y) and heading change (yaw) in the start heading
    frame: forward ``a·y − b·|yaw|``; left ``a + b·yaw``; right ``a − b·yaw``; backward
    ``−a·y − b·|yaw|`` (a = b = 10 as in the supplement).
    """

    a: float = field(10.0, "score constant a of eqs. 8-11 (displacement weight / turn offset)")
    b: float = field(10.0, "score constant b of eqs. 8-11 (heading weight)")
    progress_weight: float = field(2.0, "weight of the forward (or backward) step displacement in the reward (eqs. 4, 7: 2)", ge=0)
    lateral_weight: float = field(1.0, "weight of |dx| (sideways drift) in the walking rewards (eqs. 4, 7: 1)", ge=0)
    heading_weight: float = field(
        0.0,
        "weight of |integrated predicted heading after the step| in the walking rewards "
        "(0 = eqs. 4, 7; > 0 keeps the walk straight using the model's own predicted yaw)",
        ge=0,
    )
    turn_weight: float = field(1.0, "weight of the yaw change in the turning rewards (eqs. 5, 6: 1)", gt=0)
