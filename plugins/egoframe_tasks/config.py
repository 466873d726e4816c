"""Configuration of the built-in tasks (light: no heavy imports)."""

from __future__ import annotations

import attrs

from egoframe.config import check_cross_fields, field

#: the farthest goal, m (about 50 times what an episode of the built-in robot walks)
MAX_GOAL_M = 100.0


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

    a: float = field(10.0, "score constant a of eqs. 8-11 (displacement weight / turn offset)", gt=0)
    b: float = field(10.0, "score constant b of eqs. 8-11 (heading weight; 0: the heading does not count)", ge=0)
    progress_weight: float = field(2.0, "weight of the forward (or backward) step displacement in the reward (eqs. 4, 7: 2)", ge=0)
    lateral_weight: float = field(1.0, "weight of |dx| (sideways drift) in the walking rewards (eqs. 4, 7: 1)", ge=0)
    heading_weight: float = field(
        0.0,
        "weight of |integrated predicted heading after the step| in the walking rewards "
        "(0 = eqs. 4, 7; > 0 keeps the walk straight using the model's own predicted yaw)",
        ge=0,
    )
    turn_weight: float = field(1.0, "weight of the yaw change in the turning rewards (eqs. 5, 6: 1)", gt=0)


@attrs.frozen
class GotoConfig:
    """Walk to a goal given in the episode's start heading frame and be there when the episode ends.

    The goal is ``distance`` m away at ``bearing`` degrees (0 straight ahead, positive to the
    left), or ``goal: [ahead, left]`` in metres. Step reward (MPC and gait design): the progress
    toward the goal, ``progress_weight·(d_before − d_after)``, where the position comes from the
    state — in a control episode the controller's own odometry, integrated from its self-model's
    predictions, never the simulator's pose. Episode score on the true final position:
    ``a·(d_start − d_end)``; success when the final true distance is within ``radius``. An MPC
    controller whose own estimate comes within ``stop_distance`` of the goal stops and stands; with
    ``settle_distance`` it also stops within that distance once the best step it plans would lead
    away from the goal (its closest approach by its own account).
    """

    distance: float = field(1.5, "distance of the goal from the start, m", gt=0, le=MAX_GOAL_M)
    bearing: float = field(0.0, "bearing of the goal, degrees (0: straight ahead; positive: to the left)", ge=-180, le=180)
    goal: tuple[float, float] | None = field(
        None, "the goal as [ahead, left] metres in the start heading frame, at most 100 m away (overrides distance and bearing)")
    radius: float = field(0.3, "success radius around the goal, m", gt=0)
    stop_distance: float = field(
        0.1, "the controller stops and stands once its own estimate is this close to the goal, m (0: it never stops)", ge=0)
    settle_distance: float = field(
        0.0, "the controller also stops once its own estimate is this close to the goal and the best step its planner "
        "finds would take it farther away (the closest approach by its own account), m (0: only stop_distance stops it)",
        ge=0)
    progress_weight: float = field(2.0, "weight of the step's progress toward the goal in the reward (2: as forward's 2·δy)", gt=0)
    a: float = field(10.0, "score weight of the progress toward the goal over the episode (10: as forward's a·y)", gt=0)
    label: str | None = field(
        None, "the task's name in results (control.<label>.…, its gait); None: 'goto' (repeated: goto_2, …)")

    def __attrs_post_init__(self):
        """Cross-field rules: the goal lies outside the success radius; a label names a folder."""
        import math
        import re

        g = self.goal
        problems = []
        if g is not None and (len(g) != 2 or not all(math.isfinite(v) for v in g)):
            problems.append(("goal", f"expected [ahead, left] in metres, got {g!r}"))
        else:
            d = math.hypot(*g) if g is not None else self.distance
            if g is not None and d > MAX_GOAL_M:
                problems.append(("goal", f"the goal is {d:.4g} m away: at most {MAX_GOAL_M:g} m (as 'distance')"))
            if d <= self.radius:
                problems.append(("goal" if g is not None else "distance",
                                 f"the goal ({d:.3g} m away) must lie outside the success radius ({self.radius} m)"))
            if self.stop_distance >= d:
                problems.append(("stop_distance", f"{self.stop_distance} m would stop the robot at the start: use less than "
                                                  f"the goal's distance ({d:.3g} m)"))
            if self.settle_distance >= d:
                problems.append(("settle_distance", f"{self.settle_distance} m would let the robot stop at the start: use less "
                                                    f"than the goal's distance ({d:.3g} m)"))
        if self.stop_distance >= self.radius:
            problems.append(("stop_distance", f"{self.stop_distance} m would stop the robot outside the success radius "
                                              f"({self.radius} m): use less than the radius"))
        if self.label is not None and not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]{0,63}", self.label):
            problems.append(("label", f"use a letter, then letters, digits and '_' (at most 64), got {self.label!r}"))
        check_cross_fields(problems)
