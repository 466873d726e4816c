"""Configuration of each pipeline stage (the ``stages:`` section of a scenario)."""

from __future__ import annotations

import math
from typing import ClassVar

import attrs

from ..config import check_cross_fields, field

#: the gait objectives of the old ``stages.gait.objective`` (each now a task plugin's reward)
OBJECTIVES = ("forward", "backward", "turn_left", "turn_right")

# Upper bounds of the counts: generous for any real study, small enough that a typo
# (episodes: 1.0e+12) is refused at validation instead of spinning for ever.
MAX_EPISODES = 100_000
MAX_STEPS = 100_000  # control steps of one episode or rollout
MAX_GENERATIONS = 10_000
MAX_POPULATION = 10_000
MAX_ROLLOUTS = 1_000  # rollouts averaged per gait candidate
MAX_SHARDS = 10_000
MAX_TEXTURE_SEEDS = 1_000
MAX_EPOCHS = 10_000.0


@attrs.frozen
class GaitStageConfig:
    generations: int = field(10, "hill-climbing generations (each evaluates a population)", ge=0, le=MAX_GENERATIONS)
    population: int = field(20, "population per generation (supplement §3: 20)", ge=2, le=MAX_POPULATION)
    rollout_steps: int = field(200, "control steps per candidate rollout (supplement §3: 200)", ge=1, le=MAX_STEPS)
    rollout_episodes: int = field(1, "rollouts (seeds) averaged per candidate", ge=1, le=MAX_ROLLOUTS)
    rollout_sigma: float = field(
        0.0, "std of the action noise (eq. 3) in the candidate rollouts, drawn from the rollout seeds (the same for every "
        "candidate): 0 (the supplement's objective) climbs the gait that walks best without noise; the planner's "
        "sigma (stages.control.sigma) climbs the one that walks best when the MPC perturbs it", ge=0, le=1)
    wall_time_s: float | None = field(None, "stop after this many seconds (None: no limit)", gt=0)
    objective: str | None = field(
        None,
        "null (the default): one gait per task of `tasks:`, each hill-climbed on that task's own step reward on the "
        "true motion; a task plugin name (e.g. the old 'forward', 'backward', 'turn_left', 'turn_right'): the old "
        "behaviour, one gait climbed on that task's reward (its default configuration) drives every task")
    reward_scale: float = field(
        50.0, "the task's step reward is multiplied by this in the gait objective: 50 makes forward's 2δy − |δx| "
        "the supplement's eq. 2, 100Δy − 50|Δx|, so fall_penalty keeps its meaning", gt=0)
    gaits: dict = field(
        factory=dict,
        help="gaits given instead of hill-climbed, per task name: {TASK: {params: [..]}} (the gait plugin's parameters) or "
        "{TASK: {path: FILE}} (a gait.json written by a run); the other tasks are climbed as usual")
    fall_penalty: float = field(1000.0, "reward subtracted for a fall", ge=0)
    verify_episodes: int = field(20, "seeded episodes measuring the final gait", ge=1, le=MAX_EPISODES)
    verify_steps: int = field(56, "steps per verification episode (56 = 14 s)", ge=1, le=MAX_STEPS)
    initial: tuple[float, ...] | None = field(None, "start from these parameters instead of the plugin's default")

    def __attrs_post_init__(self):
        """Cross-field rules: every entry of ``gaits`` gives parameters or a file, and gaits per task
        do not mix with one shared ``objective`` gait."""
        check_cross_fields(gait_entry_problems(self.gaits, self.objective))


def gait_entry_problems(gaits: dict, objective: str | None) -> list[tuple[tuple, str]]:
    """Problems of a ``stages.gait.gaits`` mapping, keyed relative to the gait stage config."""
    out: list[tuple[tuple, str]] = []
    if gaits and objective is not None:
        out.append((("gaits",), f"gives gaits per task, but objective: {objective!r} asks for one shared gait; "
                                 "set objective: null (gaits per task) or drop gaits"))
    for task, entry in gaits.items():
        at = ("gaits", str(task))
        if not isinstance(entry, dict) or len(entry) != 1 or next(iter(entry)) not in ("params", "path"):
            out.append((at, f"expected {{params: [numbers]}} or {{path: gait.json}}, got {entry!r}"))
            continue
        (kind, value), = entry.items()
        if kind == "path" and (not isinstance(value, str) or not value):
            out.append((at + ("path",), f"expected a file path, got {value!r}"))
        if kind == "params":
            ok = isinstance(value, list | tuple) and len(value) > 0 and all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value)
            if not ok:
                out.append((at + ("params",), f"expected a list of finite numbers, got {value!r}"))
    return out


@attrs.frozen
class CollectStageConfig:
    episodes: int = field(200, "episodes to collect (over all textures; training needs at least 3: the split gives the "
                          "training, validation and test parts an episode each)", ge=1, le=MAX_EPISODES)
    max_steps: int = field(100, "steps per episode at most (episodes end early on a fall)", ge=1, le=MAX_STEPS)
    sigma: float = field(0.2, "std of the Gaussian action noise around the gait (eq. 3)", ge=0)
    shards: int | None = field(None, "collection shards (default: 2 per worker)", ge=1, le=MAX_SHARDS)
    texture_seeds: int = field(4, "texture variants (seeds) per texture used for training", ge=1, le=MAX_TEXTURE_SEEDS)
    holdout_texture_seeds: int = field(1, "extra texture seeds per texture kept out of training, for held-out evaluation", ge=0, le=MAX_TEXTURE_SEEDS)
    holdout_episodes: int = field(8, "episodes collected on the held-out texture seeds", ge=0, le=MAX_EPISODES)
    val_fraction: float = field(0.1, "share of episodes for validation", ge=0, lt=1)
    test_fraction: float = field(0.2, "share of episodes for the test split", ge=0, lt=1)
    gait_mix: dict = field(
        factory=dict,
        help="share of the episodes per gait (task name → weight ≥ 0, normalised; a gait left out gets 0); empty: every "
        "gait of the gait stage in equal shares. Episodes are assigned per texture, in exact quotas, shuffled with the seed")

    def __attrs_post_init__(self):
        """Cross-field rules: validation and test leave episodes to train on; the gait mix has
        finite non-negative weights, one of them positive."""
        problems = []
        if self.val_fraction + self.test_fraction >= 1:
            problems.append(("test_fraction", f"val_fraction + test_fraction must be < 1 (training needs episodes), got "
                                              f"{self.val_fraction} + {self.test_fraction}"))
        for name, w in self.gait_mix.items():
            if isinstance(w, bool) or not isinstance(w, int | float) or not math.isfinite(w) or w < 0:
                problems.append((("gait_mix", str(name)), f"expected a finite weight >= 0, got {w!r}"))
        if self.gait_mix and not problems and not any(w > 0 for w in self.gait_mix.values()):
            problems.append(("gait_mix", "needs at least one positive weight"))
        check_cross_fields(problems)


@attrs.frozen
class TrainStageConfig:
    models: tuple[str, ...] | None = field(None, "names (keys of `models:`) to train; None: all")
    threads: int | None = field(
        None, "torch CPU threads (null: the machine's core count); results are bitwise reproducible for a fixed thread "
        "count on one machine, and may differ in the last bits between thread counts", ge=1, le=512)


@attrs.frozen
class EvaluateStageConfig:
    trajectory_steps: int = field(56, "steps of the test trajectory drawn in the Fig. 2 plot", ge=2, le=MAX_STEPS)


@attrs.frozen
class ControlStageConfig:
    terrain: str | None = field(None, "texture plugin the robot is controlled on (None: the first of `textures:`)")
    episodes: int = field(5, "episodes per task and controller", ge=1, le=MAX_EPISODES)
    steps: int = field(56, "control steps per episode (56 = 14 s)", ge=1, le=MAX_STEPS)
    controllers: tuple[str, ...] | None = field(
        None, "controllers to compare: 'open_loop' and 'mpc+<model>'; None: open_loop and MPC with every model"
    )
    video: bool = field(True, "write an egocentric video of one episode")
    score_on: str = field(
        "span",
        "what MPC scores a candidate on: 'span' — the model's predicted motion over its span of steps starting with "
        "the candidate (`models.<key>.span`; the next step when that is 1), 'step' — the next step only (the reference). "
        "(Formerly `objective`: that word now means only the gait stage's walking direction, stages.gait.objective.)",
        choices=("span", "step"),
    )

    plan_gaits: str = field(
        "task",
        "which gaits MPC plans around: 'task' — the task's own gait; 'all' — every gait of the scenario, the task's own "
        "and the other tasks' (the planner plans around each and the step the model scores best is taken: it steers by "
        "switching gaits; docs/control.md)",
        choices=("task", "all"),
    )
    tilt_cost: float = field(
        0.0,
        "subtracted from each MPC candidate's score: tilt_cost × (|droll| + |dpitch|) of its predicted motion, rad: how "
        "far the step (or span) is predicted to tip the torso, not its absolute tilt (0: the task's reward alone; > 0 "
        "prefers candidates that tip it least: a turn's reward is its yaw alone; docs/tasks.md, 'Turns that stay up')",
        ge=0, le=1e6,
    )
    goal_heading: float = field(
        0.0,
        "added to each MPC candidate's score for a task with a goal (goto): goal_heading × its turn toward the goal, the "
        "reduction (rad) of the angle between the heading and the bearing to the goal seen from where the step starts, "
        "faded inside 0.3 m of the goal (0: the task's reward alone; > 0: a greedy planner that values the heading only "
        "through the progress walks on past a goal at an angle instead of turning to it; docs/control.md)",
        ge=0, le=1e6,
    )
    heading: str = field(
        "model",
        "where each MPC controller's heading estimate comes from: 'model' — the heading change its self-model "
        "predicts for every executed step, integrated (the paper's odometry: position and heading from the model "
        "alone); 'gyro' — the robot's rate gyro, its yaw rate integrated over each executed step (the IMU as the "
        "simulator models it, noise and bias included), the position still integrated from the model's predicted "
        "steps (docs/control.md)",
        choices=("model", "gyro"),  # egoframe.control.HEADINGS
    )

    plan_precision: str = field(
        "fp32",
        "arithmetic of the MPC models' candidate predictions in this stage (the self-model ability `plan_precision`): "
        "fp32, or bf16 (1.4x less CPU per batch of candidates on a CPU with AMX, differences 1-3 % of the candidates' "
        "spread; docs/performance.md, 'Planning'); a model without the ability plans in its own arithmetic "
        "(logged); the adapt stage plans in fp32",
        choices=("fp32", "bf16"),  # egoframe.interfaces.selfmodel.PLAN_PRECISIONS
    )

    #: keys of older scenarios → where they live now (egoframe.config: an old key is refused with that hint)
    MOVED_KEYS: ClassVar[dict[str, str]] = {"objective": "score_on"}


@attrs.frozen
class AdaptDetectConfig:
    """``stages.adapt.detect``: the damage detector — who drives the monitored episodes, the running
    discrepancy statistic and its calibrated threshold (docs/adaptation.md, Method 2)."""

    monitor: str = field(
        "open_loop",
        "controller of the monitoring episodes (calibration, false alarms, detection): the open-loop gait, whose "
        "every action the model predicts, or the MPC itself; task scores always come from MPC episodes",
        choices=("open_loop", "mpc"),
    )
    statistic: str = field(
        "cusum",
        "running discrepancy statistic: 'cusum' — Page's CUSUM of the per-step squared standardised error, "
        "'energy' — its mean over the last `window` steps, 'mean' — the squared windowed mean of the standardised "
        "errors (a persistent bias only); docs/adaptation.md",
        choices=("cusum", "energy", "mean"),  # egoframe.odometry.STATISTICS (not imported: keeps numpy out of start-up)
    )
    window: int = field(5, "steps of the windowed discrepancy statistics (energy, mean; unused by cusum)", ge=1, le=MAX_STEPS)
    cusum_drift: float = field(2.0, "CUSUM reference: a step adds to the sum what its squared standardised error exceeds "
                               "this many times the intact mean", gt=0)
    calibration_quantile: float = field(0.999, "quantile of the intact statistic used as the threshold", gt=0, le=1)
    threshold_margin: float = field(1.5, "safety factor on the calibrated threshold (threshold = quantile × margin)", ge=1)


@attrs.frozen
class AdaptFineTuneConfig:
    """``stages.adapt.fine_tune``: the damaged robot's new data (its labels, the held-out episodes that
    measure the prediction error) and the fine-tuning of the monitored model on it."""

    episodes: int = field(20, "episodes of new data collected on the damaged robot (80 % train, 20 % validate)", ge=1, le=MAX_EPISODES)
    heldout_episodes: int = field(4, "extra damaged episodes (true labels) measuring the prediction error before/after", ge=0, le=MAX_EPISODES)
    labels: str = field("odometry", "labels of the new data: the robot's own odometry, or privileged truth", choices=("odometry", "privileged"))
    mode: str = field("full", "fine-tune every weight or only the head", choices=("full", "head"))
    seconds: float | None = field(None, "wall-clock cap on fine-tuning (null: none; a run that hits it is budget-limited, not reproducible)", gt=0)
    epochs: float = field(30.0, "epoch budget of fine-tuning", gt=0, le=MAX_EPOCHS)
    lr: float | None = field(None, "fine-tuning learning rate (None: the model's own lr)", gt=0)


@attrs.frozen
class AdaptRegaitConfig:
    """``stages.adapt.regait``: re-optimising the gait on the damaged robot before its new data is
    collected (egoframe/stages/adapt/regait.py). Its settings are its own, except ``population``,
    which is the gait stage's unless given here."""

    generations: int = field(
        0, "hill-climbing generations re-optimising the gait on the damaged robot before its new data is collected (0: keep "
        "the intact gait)", ge=0, le=MAX_GENERATIONS)
    population: int | None = field(
        None, "candidates per generation; null (the default): the gait stage's stages.gait.population (one owner: set it "
        "there; a number here re-optimises with a population of its own)", ge=2, le=MAX_POPULATION)
    steps: int = field(200, "steps per rollout (re-gait's own setting; the intact gait's is stages.gait.rollout_steps)", ge=1, le=MAX_STEPS)
    episodes: int = field(1, "rollouts per candidate, seeds shared by every candidate (re-gait's own setting; the intact "
                          "gait's is stages.gait.rollout_episodes)", ge=1, le=MAX_ROLLOUTS)
    sigma: float = field(0.1, "action noise of the rollouts (robustness to the MPC's perturbations)", ge=0)
    fitness: str = field(
        "odometry", "what the re-optimisation maximises: the gait objective on the robot's own odometry, or on the "
        "simulator's truth (an upper bound)", choices=("odometry", "privileged"))


@attrs.frozen
class AdaptStageConfig:
    """``stages.adapt`` (egoframe/stages/adapt/, docs/adaptation.md): the damage, the monitored model and the
    control episodes per condition, then one section per step — ``detect``, ``fine_tune``, ``regait``. Each
    setting has one owner: re-gait's population is the gait stage's unless ``regait.population`` gives one."""

    enabled: bool = field(False, "run damage detection and adaptation (and the odometry stage it reads)")
    damage: dict = field(factory=dict, help="simulator configuration keys that describe the damage (merged into `simulator:`)")
    model: str = field("cnn", "the self-model that is monitored and fine-tuned (a key of `models:`)")
    episodes: int = field(5, "control episodes per condition (calibration, intact, damaged, adapted)", ge=1, le=MAX_EPISODES)
    steps: int = field(56, "steps per control episode", ge=1, le=MAX_STEPS)
    detect: AdaptDetectConfig = field(factory=AdaptDetectConfig, help="the damage detector: monitor, statistic and threshold")
    fine_tune: AdaptFineTuneConfig = field(factory=AdaptFineTuneConfig, help="the damaged robot's new data and the fine-tuning on it")
    regait: AdaptRegaitConfig = field(factory=AdaptRegaitConfig, help="re-optimising the gait on the damaged robot")

    #: the flat keys of older scenarios → where they live now (egoframe.config: an old key is refused with that hint)
    MOVED_KEYS: ClassVar[dict[str, str]] = {
        "monitor": "detect.monitor",
        "statistic": "detect.statistic",
        "detect_window": "detect.window",
        "cusum_drift": "detect.cusum_drift",
        "calibration_quantile": "detect.calibration_quantile",
        "threshold_margin": "detect.threshold_margin",
        "adapt_episodes": "fine_tune.episodes",
        "heldout_episodes": "fine_tune.heldout_episodes",
        "labels": "fine_tune.labels",
        "finetune": "fine_tune.mode",
        "finetune_seconds": "fine_tune.seconds",
        "finetune_epochs": "fine_tune.epochs",
        "finetune_lr": "fine_tune.lr",
        "regait_generations": "regait.generations",
        "regait_population": "regait.population",
        "regait_steps": "regait.steps",
        "regait_episodes": "regait.episodes",
        "regait_sigma": "regait.sigma",
        "regait_fitness": "regait.fitness",
    }


@attrs.frozen
class ReportStageConfig:
    video_steps: int = field(56, "steps of the egocentric video", ge=1, le=MAX_STEPS)


@attrs.frozen
class StagesConfig:
    gait: GaitStageConfig = field(factory=GaitStageConfig, help="gait optimisation")
    collect: CollectStageConfig = field(factory=CollectStageConfig, help="data collection")
    train: TrainStageConfig = field(factory=TrainStageConfig, help="self-model training")
    evaluate: EvaluateStageConfig = field(factory=EvaluateStageConfig, help="prediction accuracy")
    control: ControlStageConfig = field(factory=ControlStageConfig, help="MPC task control")
    adapt: AdaptStageConfig = field(factory=AdaptStageConfig, help="damage detection and adaptation")
    report: ReportStageConfig = field(factory=ReportStageConfig, help="report")
