"""Configuration of the ``mpc`` planner (light: no heavy imports)."""

from __future__ import annotations

import attrs

from egoframe.config import field

MODES = ("greedy", "cem", "mppi")


@attrs.frozen
class MPCConfig:
    """Sampling MPC around the gait's nominal actions.

    * ``greedy`` (default, the reference's): ``candidates`` actions = nominal + N(0, sigma),
      clipped to [-1, 1], scored one step ahead, the best executed.
    * ``cem``: ``iterations`` rounds of sampling ``candidates`` sequences of ``horizon`` steps from
      a Gaussian, refitting it to the ``elites`` best (smoothed by ``momentum``); the best sequence
      seen gives the action.
    * ``mppi``: ``iterations`` rounds of sampling; the mean is the reward-weighted average with
      weights exp((R − max R) / (temperature · std R)); the mean's first action is executed.

    Multi-step modes warm-start from the previous step's plan shifted by one step (its last
    step filled with the nominal action) when ``warm_start`` is set.
    """

    mode: str = field("greedy", "planning mode", choices=MODES)
    candidates: int = field(50, "candidates (action sequences) sampled per iteration (reference: 50)", ge=1, le=100_000)
    sigma: float = field(0.2, "std of the Gaussian around the nominal action (reference: 0.2)", ge=0)
    include_nominal: bool = field(False, "also score the nominal (gait) action itself as one candidate")
    horizon: int = field(1, "planning horizon in control steps (greedy: must be 1)", ge=1, le=1000)
    iterations: int = field(3, "CEM/MPPI iterations per control step", ge=1, le=1000)
    elites: int = field(5, "CEM elites refitted per iteration", ge=1, le=100_000)
    momentum: float = field(0.1, "CEM: share of the previous mean/std kept at each refit", ge=0, lt=1)
    min_sigma: float = field(0.02, "CEM: lower bound of the sampling std", ge=0)
    temperature: float = field(0.5, "MPPI temperature, relative to the std of the rewards", gt=0)
    warm_start: bool = field(True, "CEM/MPPI: start from the previous plan shifted by one step")
    action_cost: float = field(
        0.0,
        "subtracted from each sequence's score: action_cost × mean squared deviation from the gait's nominal "
        "actions (0: the reference's pure task reward; > 0 keeps the planner near the gait unless the model "
        "predicts a clear gain)",
        ge=0,
    )

    def __attrs_post_init__(self):
        if self.mode == "greedy" and self.horizon != 1:
            raise ValueError("'horizon' must be 1 in mode greedy (use mode cem or mppi for horizon > 1)")
        if self.mode == "cem" and self.elites > self.candidates:
            raise ValueError(f"'elites' must be <= candidates ({self.candidates}): {self.elites}")
