"""Task: a reward on a predicted step motion and a score for a whole episode."""

from __future__ import annotations

import abc

import attrs
import numpy as np

from ..planar import advance


@attrs.frozen
class TaskState:
    """What a task may know beyond the step: the robot's pose (x, y, yaw) in the episode's start
    heading frame before the step.

    * In a control episode it is the controller's **own** estimate, integrated from the
      self-model's predictions of every executed action, its heading optionally from the robot's
      gyro (``stages.control.heading``; never the simulator's true pose), and
      ``motion`` is a predicted step in the body frame at the step's start. A task that steers to
      a place (``goto``) reads ``x``, ``y`` and ``yaw`` from here.
    * In the gait stage (offline gait design, :mod:`egoframe.stages.gait`) the reward is taken on
      the *true* motion: each step's displacement expressed in the start heading frame (eq. 2
      measures it so: drifting sideways or turning away costs) from ``TaskState(x, y, 0)`` — the
      true position, the heading already folded into the motion, so ``state.advance(motion)`` is
      the true position after the step in both uses.
    """

    # floats; arrays (N,) of one pose per motion row for a task that declares ``vectorised_state``
    x: float = 0.0  # lateral, m, in the episode's start heading frame
    y: float = 0.0  # forward, m
    yaw: float = 0.0  # rad

    def advance(self, motion: np.ndarray) -> TaskState:
        """Integrate one step's (predicted) motion (dx, dy, …, dyaw)."""
        return TaskState(*advance(self.x, self.y, self.yaw, float(motion[0]), float(motion[1]), float(motion[5])))


class Task(abc.ABC):
    """Construct with the plugin's config: ``Task(config)``.

    A task declares which way it wants the robot to move, so the contract suite
    (:func:`egoframe.testing.check_task`) can check its reward and score have that direction:

    * ``reward_signs``: motion name (:data:`egoframe.records.MOTION_NAMES`: ``dx``, ``dy``,
      ``dz``, ``droll``, ``dpitch``, ``dyaw``) → ``+1`` (the reward grows with it), ``-1`` (it
      shrinks with it) or ``0`` (a step that way, either sign, is worse than none);
    * ``score_signs``: ``x``, ``y`` or ``yaw`` (the episode's net displacement and heading
      change) → the same signs for :meth:`score`.

    E.g. walking forward: ``reward_signs = {"dy": 1, "dx": 0}``, ``score_signs = {"y": 1, "yaw": 0}``.
    None (the default): undeclared, the suite cannot check the direction (and says so).

    A direction that is not along one axis (walk to a goal at 30° to the left) is declared as
    combinations: ``reward_directions = [({"dx": -0.5, "dy": 0.866}, 1), ({"dx": 0.866, "dy": 0.5}, 0)]``
    (a motion vector, normalised by the suite, and its sign, with the meaning above) and
    ``score_directions`` likewise over ``x``, ``y``, ``yaw``. Declarations may be instance
    attributes computed from the config. All are checked from the episode's start
    (``TaskState()``, the net displacement 0).

    Optional: ``vectorised_state = True`` declares that :meth:`reward` also takes a state whose
    ``x``, ``y`` and ``yaw`` are arrays (N,), one pose per motion row, and then gives the same
    rewards as N one-row calls (the contract suite checks it). Multi-step planning scores every
    candidate from its own predicted pose: with the flag in one call, without it in N calls.

    Optional: :meth:`arrived` — whether the task is accomplished at a pose (the controller's own
    estimate). An MPC controller whose estimate has arrived stops walking and holds the neutral
    stance (the zero action) for the rest of the episode; a task that is never accomplished
    before the episode ends (walking, turning: the default) never stops the robot.

    Optional: :meth:`settled` — whether, at a pose, the planned step (to the pose the self-model
    predicts it leads to) no longer serves the task: an MPC controller then stops as on arrival
    instead of taking it (``goto``: within its ``settle_distance`` of the goal, the best step found
    leads away from it — the closest approach by the robot's own account). Default: never.

    Optional: :meth:`episode_metrics` — task-specific measures of an episode beyond the score
    (``goto``: the final distance to the goal and success), reported by the control stage per
    controller as ``control.<task>.<controller>.<name>_mean`` (and the per-episode list).
    """

    name: str = ""
    reward_signs: dict[str, float] | None = None
    score_signs: dict[str, float] | None = None
    reward_directions: list[tuple[dict[str, float], float]] | None = None
    score_directions: list[tuple[dict[str, float], float]] | None = None
    vectorised_state: bool = False

    @abc.abstractmethod
    def reward(self, motion: np.ndarray, state: TaskState) -> np.ndarray:
        """Rewards (N,) for predicted step motions (N, 6) taken from ``state``."""

    @abc.abstractmethod
    def score(self, x: float, y: float, yaw: float) -> float:
        """Episode score from the net displacement (x lateral, y forward, m) and heading
        change (rad) in the episode's start heading frame."""

    def arrived(self, state: TaskState) -> bool:
        """Whether the task is accomplished at ``state`` (a scalar pose: the controller's own
        estimate): the controller then holds the neutral stance. Default: never."""
        return False

    def settled(self, state: TaskState, planned: TaskState) -> bool:
        """Whether the controller should stop at ``state`` (its own estimate) rather than take the
        planned step to ``planned`` (the estimate after it, from the model's prediction): the
        controller then holds the neutral stance as on :meth:`arrived`. Default: never."""
        return False

    def episode_metrics(self, x: float, y: float, yaw: float, path: np.ndarray | None = None) -> dict[str, float]:
        """Task-specific measures of an episode (default none) from its true net displacement and
        heading change, and ``path`` (T, 3): the true (x, y, yaw) in the start heading frame at every
        step, start included (None when unknown). Values are floats (a bool counts as 0/1)."""
        return {}
