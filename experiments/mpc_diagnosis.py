"""Does a trained self-model capture the one-step effect of an action perturbation?

  python experiments/mpc_diagnosis.py runs [scenarios/forward_grass.yaml]

For held-out rows of the scenario's cached dataset, compares each model's prediction with the
recorded (noisy) action against its prediction with the gait's nominal action, and regresses
that predicted effect on the true residual motion. Slope ≈ 1 and a positive correlation mean
the model knows what the perturbation does (the planner's premise).
"""

import json
import sys
from pathlib import Path

import numpy as np

from egoframe.pipeline import Pipeline
from egoframe.registry import default_registry
from egoframe.scenario import load_scenario
from egoframe.stage_artifacts import load_model, load_split


class _ActionView:
    """The dataset with another action array (every other field read through)."""

    def __init__(self, ds, action):
        self._ds, self.action = ds, action

    def __getattr__(self, name):
        return getattr(self._ds, name)


def main() -> None:
    scn = load_scenario(sys.argv[2] if len(sys.argv) > 2 else "scenarios/forward_grass.yaml")
    reg = default_registry()
    cache = Path(sys.argv[1] if len(sys.argv) > 1 else "runs") / ".cache"
    pipe = Pipeline(scn, runs_root=cache.parent)
    for name in ("gait", "collect", "train"):
        pipe.keys[name] = pipe.stage_key(pipe.stage(name))
    gait_dir, coll, train = (cache / f"{s}-{pipe.keys[s]}" for s in ("gait", "collect", "train"))
    ds, split = load_split(coll)
    gait = reg.build("gait", scn.gait.plugin, scn.gait.config)
    gait.with_params(np.array(json.loads((gait_dir / "gait.json").read_text())["params"]))
    rows = np.sort(split.test)[:3000]
    steps = np.asarray(ds.step)[rows]
    nominal = np.stack([gait.action(int(t)) for t in steps]).astype(np.float32)
    noise = np.asarray(ds.action[rows]) - nominal
    print(f"action noise std {noise.std():.3f} (σ = 0.2 before clipping)")
    full = np.asarray(ds.action).copy()
    full[rows] = nominal
    with_nominal = _ActionView(ds, full)  # the same rows with the gait's nominal action
    y = np.asarray(ds.motion[rows])
    for name in ["action_only", "imu_ekf", "cnn"]:
        m = load_model(reg, scn, train, name)
        p_true = m.predict_rows(ds, rows)
        p_nom = m.predict_rows(with_nominal, rows)
        for j, o in [(1, "dy"), (0, "dx"), (5, "dyaw")]:
            d_pred = p_true[:, j] - p_nom[:, j]
            d_true = y[:, j] - p_nom[:, j]
            print(name, o, "corr(pred effect of noise, true residual) = %.3f" % np.corrcoef(d_pred, d_true)[0, 1],
                  "slope %.3f" % (np.dot(d_pred, d_true) / np.dot(d_pred, d_pred)), "std pred effect %.4f" % d_pred.std())


if __name__ == "__main__":
    main()
