"""Closing the loop: controllers, the score function handed to a planner, and one control episode.

What a controller may read : only what the robot senses — camera frames, IMU
samples, joint positions and the fall flags — and its own predictions. The loop hands
controllers a :class:`SensedObservation`, which raises :class:`PrivilegedAccessError` when
``base_pose`` or ``motion`` is touched, so a controller (or a model inside it) that tries to
read the simulator's true pose fails loudly instead of silently cheating.

The heading a task needs ("how far have I turned so far") is a :class:`TaskState` integrated
from the model's *own predicted* motion of every executed action, or, with ``heading="gyro"``,
its position from those predictions and its heading from the robot's rate gyro
(:func:`gyro_heading_change`: sensed, never the simulator's pose). Only the episode's final
score, computed by :func:`run_control_episode` after the episode, uses the true torso poses.

Multi-step scoring (horizon H > 1, :func:`make_score_fn`): the model is asked about every step
of a sequence with the *current* context (the last observation's frames/IMU and the last
executed action as "previous action"); only the TaskState is rolled forward, by integrating
the predicted motions. The self-model interface predicts one step ahead from a real
observation, so this is an approximation: it assumes the next H steps look like the present
one. With H = 1 (the reference's greedy MPC) it is exact.

Span scoring (``score_on="span"``, H = 1): a model with ``span = k > 1`` predicts the motion over
the k steps that start with the candidate (egoframe/learn/span.py); the candidate is scored on the
task reward of that motion. With a servo slower than the control period, the next step shows only
part of an action's effect, and choosing on it alone is harmful even with perfect predictions
(experiments/oracle_mpc.py, docs/control.md).
"""

from __future__ import annotations

import abc
import copy
import time
from collections.abc import Callable, Sequence
from typing import Any

import attrs
import numpy as np

from . import planar
from .errors import PluginError
from .interfaces import Planner, ScoreFn, SelfModel, Simulator, Task, TaskState
from .records import Observation, motion_target
from .rollout import StepController, run_steps
from .seeding import rng_for


class PrivilegedAccessError(RuntimeError):
    """A controller tried to read a privileged field (true pose or motion) of an observation."""


class SensedObservation:
    """A read-only view of an :class:`Observation` with only what the robot senses.

    ``frames``, ``imu``, ``joint_positions``, ``fallen``, ``unstable`` and ``done`` read through;
    ``base_pose`` and ``motion`` raise :class:`PrivilegedAccessError`; ``info`` is empty (a
    simulator's diagnostics may carry ground truth).
    """

    __slots__ = ("_obs",)

    def __init__(self, obs: Observation):
        object.__setattr__(self, "_obs", obs)

    frames = property(lambda self: self._obs.frames)
    imu = property(lambda self: self._obs.imu)
    joint_positions = property(lambda self: self._obs.joint_positions)
    fallen = property(lambda self: self._obs.fallen)
    unstable = property(lambda self: self._obs.unstable)
    done = property(lambda self: self._obs.done)
    info = property(lambda self: {})

    @property
    def base_pose(self):
        raise PrivilegedAccessError("a controller read Observation.base_pose (the true torso pose); controllers may use only sensed data")

    @property
    def motion(self):
        raise PrivilegedAccessError("a controller read Observation.motion (the true step motion); controllers may use only sensed data")

    def __setattr__(self, name, value):
        raise AttributeError("SensedObservation is read-only")

    def __repr__(self) -> str:
        return f"SensedObservation(frames={self._obs.frames.shape}, imu={self._obs.imu.shape})"


# ------------------------------------------------------------------------ scoring
SCORE_ON = ("span", "step")


def tipping(motions: np.ndarray) -> np.ndarray:
    """|droll| + |dpitch| (rad) of predicted motions (..., 6): how far a step tips the torso."""
    return np.abs(motions[..., 3]) + np.abs(motions[..., 4])


def _check_weight(name: str, value: float) -> None:
    if not (value >= 0 and np.isfinite(value)):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


#: inside this distance of the goal the turn toward it counts less, linearly down to 0 at the goal: the
#: bearing to a goal so near swings with every step (0.3 m: goto's default success radius)
GOAL_TURN_FADE_M = 0.3


def goal_turn(goal: Sequence[float], state: TaskState, dyaw: np.ndarray) -> np.ndarray:
    """How far steps with heading changes ``dyaw``, taken from ``state``, turn the robot toward
    ``goal`` (x lateral, y forward in the start heading frame): ``|e_before| − |e_after|`` (rad),
    ``e`` the wrapped angle between the heading and the bearing to the goal seen from where the step
    starts (the step's translation does not count), times ``min(1, d / GOAL_TURN_FADE_M)``."""
    x0, y0 = np.asarray(state.x, np.float64), np.asarray(state.y, np.float64)
    gx, gy = float(goal[0]), float(goal[1])
    bearing = np.arctan2(-(gx - x0), gy - y0)  # heading 0 faces +y, positive turns left (toward −x)

    def err(yaw):
        return np.abs(planar.wrap(bearing - yaw))

    fade = np.minimum(1.0, np.hypot(gx - x0, gy - y0) / GOAL_TURN_FADE_M)
    return fade * (err(np.asarray(state.yaw, np.float64)) - err(state.yaw + np.asarray(dyaw, np.float64)))


def _finite_motion(motion: np.ndarray, model: SelfModel, method: str) -> np.ndarray:
    """``motion``, or a PluginError naming the model when a prediction is NaN or infinite: the
    planner would rank such candidates last without a word and plan blind."""
    bad = ~np.isfinite(motion)
    if bad.any():
        raise PluginError(f"self-model {getattr(model, 'name', type(model).__name__)!r}: {method} gave NaN or infinite motion "
                          f"for {int(bad.any(axis=-1).sum())} of {len(motion)} candidate steps; predictions must be finite "
                          "(egoframe.testing.check_self_model probes for this)")
    return motion


def make_score_fn(model: SelfModel, task: Task, state: TaskState, *, discount: float = 1.0, score_on: str = "step",
                  tilt_cost: float = 0.0, goal_heading: float = 0.0) -> ScoreFn:
    """A :data:`ScoreFn` over action sequences (N, H, n_joints): the sum over the horizon of the
    task reward of the model's predicted motion, starting from ``state`` (the controller's own pose
    estimate: :class:`MPCController`). See the module docstring for the H > 1 approximation and
    for ``score_on="span"`` (used for H = 1 sequences of a model whose ``span`` exceeds 1).

    ``tilt_cost`` > 0 subtracts ``tilt_cost`` × :func:`tipping` of every predicted step (or span)
    from its reward: the controller's own preference for keeping the torso level, which no task
    reward expresses (a turn's reward is the yaw alone, so the planner may tip the robot over for
    a little more of it). 0: the task's reward alone.

    ``goal_heading`` > 0 adds ``goal_heading`` × :func:`goal_turn` of every predicted step (or span)
    for a task with a ``goal`` (goto; a task without one is unaffected): a greedy planner that
    values the heading only through the progress toward the goal walks on past a goal at an angle
    instead of turning to it."""
    if score_on not in SCORE_ON:
        raise ValueError(f"score_on must be one of {SCORE_ON}, got {score_on!r}")
    _check_weight("tilt_cost", tilt_cost)
    _check_weight("goal_heading", goal_heading)
    goal = getattr(task, "goal", None) if goal_heading else None

    def reward(motions: np.ndarray, st: TaskState) -> np.ndarray:
        r = np.asarray(task.reward(motions, st), dtype=np.float64)
        if tilt_cost:
            r = r - tilt_cost * tipping(motions)
        if goal is not None:
            r = r + goal_heading * goal_turn(goal, st, motions[:, 5])
        return r

    def score(seqs: np.ndarray) -> np.ndarray:
        seqs = np.asarray(seqs, dtype=np.float64)
        if seqs.ndim != 3:
            raise ValueError(f"score function expects sequences of shape (N, H, n_joints), got {seqs.shape}")
        n, horizon = seqs.shape[:2]
        if score_on == "span" and horizon == 1 and getattr(model, "span", 1) > 1:
            motion = np.asarray(model.predict_span(seqs[:, 0]), dtype=np.float64)
            if motion.shape != (n, 6):
                raise PluginError(f"self-model {getattr(model, 'name', type(model).__name__)!r}: predict_span gave shape "
                                  f"{motion.shape}, want ({n}, 6)")
            return reward(_finite_motion(motion, model, "predict_span"), state)
        # every step of every sequence has the same context: one batched prediction of all N·H steps
        motions = np.asarray(model.predict(seqs.reshape(n * horizon, seqs.shape[2])), dtype=np.float64)
        if motions.shape != (n * horizon, 6):
            raise PluginError(f"self-model {getattr(model, 'name', type(model).__name__)!r}: predict gave shape {motions.shape}, "
                              f"want ({n * horizon}, 6)")
        motions = _finite_motion(motions, model, "predict").reshape(n, horizon, 6)
        total = np.array(reward(motions[:, 0], state), dtype=np.float64)  # a copy: summed into below
        x, y, yaw = np.full(n, state.x), np.full(n, state.y), np.full(n, state.yaw)  # every candidate's own pose
        vectorised = getattr(task, "vectorised_state", False)  # (a duck-typed task may lack the attribute)
        for h in range(1, horizon):
            m = motions[:, h - 1]
            x, y, yaw = planar.advance(x, y, yaw, m[:, 0], m[:, 1], m[:, 5])
            if vectorised:
                r = reward(motions[:, h], TaskState(x, y, yaw))
            else:
                r = np.concatenate([reward(motions[i : i + 1, h], TaskState(x[i], y[i], yaw[i])) for i in range(n)])
            total += (discount**h) * r
        return total

    return score


# ---------------------------------------------------------------------- heading
#: where an MPC controller's heading estimate comes from (``stages.control.heading``)
HEADINGS = ("model", "gyro")


def gyro_heading_change(imu: np.ndarray, control_dt: float) -> float:
    """The heading change (rad) of one step as the robot's rate gyro measures it: the z rate
    (rad/s, about the torso's up axis) of the step's IMU samples (S, 6: gyro x, y, z, then the
    accelerometer), evenly spaced over ``control_dt`` s, integrated. The torso's tilt is neglected:
    the heading rate is (ω_y·sin φ + ω_z·cos φ) / cos θ for roll φ and pitch θ (z-y-x angles), so
    the neglected terms are of the order of the tilt times the body rates (with an ideal IMU, a
    step's gyro heading is within 0.005 rad of its true heading change for steps that tip the torso
    by up to about 0.15 rad: tests/test_dart.py, tests/test_urdf_robots.py)."""
    imu = np.asarray(imu, np.float64)
    if imu.ndim != 2 or imu.shape[1] != 6 or not len(imu):
        raise ValueError(f"a gyro heading needs the step's IMU samples of shape (S, 6), got {imu.shape}")
    return float(imu[:, 2].sum() * (float(control_dt) / len(imu)))


# ---------------------------------------------------------------------- controllers
class Controller(abc.ABC):
    """Chooses the action of every step. Sees only :class:`SensedObservation` objects."""

    name: str = ""
    horizon: int = 1

    def start_episode(self) -> None:  # noqa: B027
        """Forget the previous episode."""

    def observe(self, obs: SensedObservation, action: np.ndarray) -> None:  # noqa: B027
        """Take in an observation and the action that produced it (zeros after a reset)."""

    @abc.abstractmethod
    def act(self, t: int, nominal: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The action (n_joints,) for step ``t``; ``nominal`` (H, n_joints) is the gait's."""

    #: the controller's own estimate of its pose (x, y, yaw); NaN when it keeps none
    estimate: tuple[float, float, float] = (float("nan"),) * 3
    #: planning seconds of the last :meth:`act` (NaN when it did not plan)
    last_plan_seconds: float = float("nan")


class OpenLoopController(Controller):
    """The gait alone: no model, no planning."""

    name = "open_loop"

    def act(self, t, nominal, rng):
        return np.clip(np.asarray(nominal, dtype=np.float64)[0], -1.0, 1.0)


class MPCController(Controller):
    """A planner choosing among candidates scored by a self-model under a task.

    The pose used by the task's reward is integrated from the model's prediction of every
    executed action (made with the context the action was chosen in), its heading either so or
    from the gyro (``heading``, below), never from the truth.
    Once the task says it has arrived at that estimate (:meth:`Task.arrived`) the controller
    stops planning and holds the neutral stance (the zero action) to the episode's end, its
    estimate kept where it stopped (``stop_on_arrival=False``: it never stops, as the damage
    monitor needs: its episodes compare predictions of walking with what the robot sensed).
    ``tilt_cost``, ``goal_heading``: see :func:`make_score_fn`.

    ``heading="gyro"`` (:data:`HEADINGS`): once an executed step's observation arrives, the heading
    of the estimate is the heading before the step plus the step's :func:`gyro_heading_change`
    (``control_dt``: the simulator's control period) instead of the model's predicted heading change;
    the position keeps the model's predicted step. Between the plan and that observation (the
    pose the loop records after the step, and the ``settled`` check) the estimate holds the
    predicted heading, so a step's gyro heading shows in the estimate recorded one step later.

    ``alternatives``: further gait generators to plan around (``stages.control.plan_gaits: all``).
    The planner then plans once around each gait's nominal actions of the step (the task's own
    gait first; each alternative with a copy of the planner of its own, so a planner that keeps a
    plan between steps keeps its own gait's) and the plan whose action the score function rates
    best is executed: the planner can steer by switching gaits where noise around one gait cannot.
    The plans are compared on the score function the planner sees (the model's predicted task
    reward less the tilt cost, plus the turn toward a goal), not on a planner's internal regularisers (the ``mpc`` planner's
    ``action_cost`` ranks candidates around one gait only). Alternatives need a one-step planner
    (horizon 1): the plans are compared on their first action. Without alternatives the planner
    is called exactly as before (once, with the loop's nominal).

    After planning, a task that is :meth:`~egoframe.interfaces.Task.settled` at the estimate,
    given the pose the planned step is predicted to reach (the model's one-step prediction, as
    for the estimate itself), stops the robot as on arrival.
    """

    def __init__(self, model: SelfModel, planner: Planner, task: Task, *, name: str = "mpc", score_on: str = "step",
                 stop_on_arrival: bool = True, tilt_cost: float = 0.0, goal_heading: float = 0.0,
                 alternatives: Sequence[Any] = (), heading: str = "model", control_dt: float | None = None):
        if score_on not in SCORE_ON:
            raise ValueError(f"score_on must be one of {SCORE_ON}, got {score_on!r}")
        if heading not in HEADINGS:
            raise ValueError(f"heading must be one of {HEADINGS}, got {heading!r}")
        if heading == "gyro" and not (control_dt is not None and np.isfinite(control_dt) and control_dt > 0):
            raise ValueError(f"heading 'gyro' integrates the gyro over a step and needs the control period control_dt > 0 (s), got {control_dt!r}")
        self.heading, self.control_dt = heading, control_dt
        _check_weight("tilt_cost", tilt_cost)
        self.model, self.planner, self.task, self.name, self.score_on = model, planner, task, name, score_on
        _check_weight("goal_heading", goal_heading)
        self.tilt_cost, self.goal_heading = float(tilt_cost), float(goal_heading)
        self.alternatives = tuple(alternatives)
        self.horizon = int(getattr(planner, "horizon", 1))
        if self.alternatives and self.horizon != 1:
            raise ValueError(f"planning around alternative gaits needs a one-step planner (horizon 1), got horizon {self.horizon}")
        self._alternative_planners = [copy.deepcopy(planner) for _ in self.alternatives]
        #: per executed step, which nominal its action was planned around: 0 the task's gait, k the k-th alternative
        self.gait_choices: list[int] = []
        self.stop_on_arrival = bool(stop_on_arrival)
        self.state = TaskState()
        self.holding = False
        self._yaw_before: float | None = None  # the heading before the last planned step, until its gyro heading is in

    @property
    def estimate(self):
        return (self.state.x, self.state.y, self.state.yaw)

    def start_episode(self) -> None:
        self.model.start_episode()
        self.planner.reset()
        for p in self._alternative_planners:
            p.reset()
        self.state = TaskState()
        self.holding = False  # the task has arrived (by the controller's own estimate): stand
        self.gait_choices = []
        self._yaw_before = None

    def observe(self, obs, action):
        self.model.observe(obs, np.asarray(action, dtype=np.float64))
        if self._yaw_before is not None:  # heading "gyro": the step just executed was planned
            s = self.state
            self.state = TaskState(s.x, s.y, self._yaw_before + gyro_heading_change(obs.imu, self.control_dt))
            self._yaw_before = None

    def act(self, t, nominal, rng):
        arrived = getattr(self.task, "arrived", None) if self.stop_on_arrival else None  # (a duck-typed task may lack it)
        self.holding = self.holding or (arrived is not None and bool(arrived(self.state)))
        self._yaw_before = None
        if self.holding:  # the neutral stance; the estimate stays where the robot stopped (a self-model
            return np.zeros(np.shape(nominal)[-1])  # trained on walking never saw it stand)
        score = make_score_fn(self.model, self.task, self.state, score_on=self.score_on, tilt_cost=self.tilt_cost,
                              goal_heading=self.goal_heading)
        t0 = time.perf_counter()
        action = np.clip(np.asarray(self.planner.plan(score, nominal, rng), dtype=np.float64), -1.0, 1.0)
        chosen = 0
        if self.alternatives:
            plans = [action] + [
                np.clip(np.asarray(p.plan(score, np.asarray(g.action(t), np.float64)[None], rng), dtype=np.float64), -1.0, 1.0)
                for p, g in zip(self._alternative_planners, self.alternatives, strict=True)
            ]
            chosen = int(np.argmax(score(np.stack(plans)[:, None, :])))
            action = plans[chosen]
        self.last_plan_seconds = time.perf_counter() - t0
        predicted = np.asarray(self.model.predict(action[None]), dtype=np.float64)[0]
        planned = self.state.advance(predicted)
        settled = getattr(self.task, "settled", None) if self.stop_on_arrival else None
        if settled is not None and bool(settled(self.state, planned)):
            self.holding = True
            return np.zeros(np.shape(nominal)[-1])
        self.gait_choices.append(chosen)
        if self.heading == "gyro":
            self._yaw_before = float(self.state.yaw)
        self.state = planned
        return action


def parse_controller(name: str) -> tuple[str, str | None]:
    """``"open_loop"`` → ("open_loop", None); ``"mpc+cnn"`` → ("mpc", "cnn")."""
    if name == "open_loop":
        return "open_loop", None
    kind, plus, model = name.partition("+")
    if kind == "mpc" and plus and model:
        return "mpc", model
    raise ValueError(f"unknown controller {name!r}: use 'open_loop' or 'mpc+<model key>'")


# ---------------------------------------------------------------------- episodes
@attrs.frozen(eq=False)
class EpisodeResult:
    """One control episode. ``x, y, yaw`` (true, start heading frame) and ``score`` are privileged
    measurements taken after the episode; ``estimates`` is what the controller believed."""

    controller: str
    task: str
    episode: int
    seed: int
    steps: int
    fell: bool
    unstable: bool
    x: float
    y: float
    yaw: float
    score: float
    poses: np.ndarray  # (steps + 1, 7) true torso poses, start included
    actions: np.ndarray  # (steps, n_joints) executed actions
    estimates: np.ndarray  # (steps + 1, 3) controller's own (x, y, yaw) estimate; NaN for open loop
    plan_seconds: np.ndarray  # (steps,) planning time per step; NaN when not planned
    frames: np.ndarray | None = None  # (steps + 1, F, H, W) uint8 when recorded
    #: the task's own measures of the episode (:meth:`Task.episode_metrics`: goto's final distance, success, …)
    metrics: dict = attrs.field(factory=dict)
    #: per planned step, the nominal its action was planned around (0: the task's gait, k: the k-th
    #: alternative gait); None unless the controller planned around alternative gaits
    gait_choices: np.ndarray | None = None

    @property
    def drift(self) -> tuple[float, float]:
        """Odometry drift at the end: the distance (m) between the controller's own (x, y) estimate and
        the true net displacement, and its heading error (rad); NaN when it keeps no estimate."""
        if not len(self.estimates):
            return float("nan"), float("nan")
        k = -2 if self.unstable and len(self.estimates) > 1 else -1  # where the score was taken
        ex, ey, eyaw = (float(v) for v in self.estimates[k])
        return float(np.hypot(ex - self.x, ey - self.y)), float(eyaw - self.yaw)


def net_motion(poses: np.ndarray) -> tuple[float, float, float]:
    """Net (x lateral, y forward) displacement in the start heading frame, and the heading
    change — the sum of per-step heading changes (each wrapped to (−π, π]) so that turning
    more than half a circle is counted in full."""
    poses = np.asarray(poses, dtype=np.float64)
    d = motion_target(poses[0], poses[-1])
    return float(d[0]), float(d[1]), float(np.sum(planar.heading_changes(poses)))


def true_path(poses: np.ndarray) -> np.ndarray:
    """(T, 3): the true (x lateral, y forward, yaw) at every pose, in the first pose's heading frame
    (yaw summed from the wrapped per-step heading changes, as :func:`net_motion`):
    :func:`egoframe.planar.start_frame_path`."""
    return planar.start_frame_path(poses)


class _ClosedLoop(StepController):
    """A :class:`Controller` in the episode loop (:func:`egoframe.rollout.run_steps`): it sees only
    :class:`SensedObservation` views, gets the gait's nominal actions of its horizon and the planner's
    generator; the true poses (and frames) of every step are kept to score the episode afterwards."""

    def __init__(self, sim: Simulator, controller: Controller, gait: Any, seed, record_frames: bool,
                 on_step: Callable[[int], None] | None):
        self.sim, self.controller, self.gait, self.seed = sim, controller, gait, seed
        self.record_frames, self.on_step = record_frames, on_step

    def start(self, obs):
        ctrl = self.controller
        self.n_joints = int(getattr(self.sim, "n_joints", 12))
        self.poses = [np.array(obs.base_pose, dtype=np.float64)]
        self.frames = [np.array(obs.frames)] if self.record_frames else None
        ctrl.start_episode()
        ctrl.observe(SensedObservation(obs), np.zeros(self.n_joints))
        self.estimates = [ctrl.estimate]
        self.rng = rng_for(self.seed, "control", "planner")
        self.horizon = max(int(ctrl.horizon), 1)
        self.plan_s: list[float] = []

    def act(self, t, obs):
        ctrl = self.controller
        nominal = np.stack([np.asarray(self.gait.action(t + h), dtype=np.float64) for h in range(self.horizon)])
        ctrl.last_plan_seconds = float("nan")
        action = np.asarray(ctrl.act(t, nominal, self.rng), dtype=np.float64)
        if action.shape != (self.n_joints,) or not np.all(np.isfinite(action)):
            raise ValueError(f"controller {ctrl.name} returned an invalid action of shape {action.shape}")
        return action

    def stepped(self, t, obs, action):
        ctrl = self.controller
        self.plan_s.append(ctrl.last_plan_seconds)
        self.poses.append(np.array(obs.base_pose, dtype=np.float64))
        if self.record_frames:
            self.frames.append(np.array(obs.frames))
        self.estimates.append(ctrl.estimate)
        if self.on_step is not None:
            self.on_step(t)
        if not obs.done:
            ctrl.observe(SensedObservation(obs), action)


def run_control_episode(
    sim: Simulator,
    schedule: Any,
    controller: Controller,
    gait: Any,
    *,
    seed: int,
    steps: int,
    task: Task,
    texture: Any = None,
    episode: int = 0,
    record_frames: bool = False,
    on_step: Callable[[int], None] | None = None,
) -> EpisodeResult:
    """Run one episode of ``controller`` and score it with ``task`` on the true net motion.

    Everything random comes from ``seed`` only (randomizations via ``schedule.begin_episode``,
    the simulator's reset, the planner's generator), so every controller given the same seed
    meets the same start state, world and perturbations. ``schedule`` may be None. The steps run
    in the one episode loop, :func:`egoframe.rollout.run_steps`.
    """
    if texture is not None:
        sim.set_texture(texture)
    loop = _ClosedLoop(sim, controller, gait, seed, record_frames, on_step)
    done = run_steps(sim, loop, seed=seed, max_steps=steps, schedule=schedule)
    actions, fell, unstable = done.actions, done.fell, done.unstable
    poses_a = np.stack(loop.poses)
    # an unstable step's arrays are sanitised but meaningless: score where the robot was before it
    scored = poses_a[:-1] if unstable and len(poses_a) > 1 else poses_a
    x, y, yaw = net_motion(scored)
    measure = getattr(task, "episode_metrics", None)
    metrics = {k: float(v) for k, v in (measure(x, y, yaw, path=true_path(scored)) if measure is not None else {}).items()}
    return EpisodeResult(
        controller=controller.name,
        task=getattr(task, "name", ""),
        episode=episode,
        seed=int(seed),
        steps=len(actions),
        fell=fell,
        unstable=unstable,
        x=x,
        y=y,
        yaw=yaw,
        score=float(task.score(x, y, yaw)),
        poses=poses_a,
        actions=np.stack(actions) if actions else np.zeros((0, loop.n_joints)),
        estimates=np.asarray(loop.estimates, dtype=np.float64),
        plan_seconds=np.asarray(loop.plan_s, dtype=np.float64),
        frames=np.stack(loop.frames) if record_frames else None,
        metrics=metrics,
        gait_choices=np.asarray(controller.gait_choices, np.int64) if getattr(controller, "alternatives", ()) else None,
    )
