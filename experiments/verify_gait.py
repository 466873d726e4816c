"""Measure a scenario's gait (no optimisation): the gait stage with generations=0.

    python experiments/verify_gait.py [scenario.yaml] [key=value ...]

Prints the gait's parameters and the stage's ``verify`` block (20 episodes of 56 steps clean, 20 × collect.max_steps
with σ noise, with and without the randomizers).
"""

import json
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

if __name__ == "__main__":
    from egoframe.pipeline import run_stage
    from egoframe.registry import default_registry
    from egoframe.scenario import load_scenario

    scenario = sys.argv[1] if len(sys.argv) > 1 else str(REPO / "scenarios" / "forward_rug.yaml")
    over = ["stages.gait.generations=0", "stages.gait.verify_episodes=20", "stages.gait.verify_steps=56", *sys.argv[2:]]
    reg = default_registry()
    sc = load_scenario(scenario, [*over, "executor.plugin=local", "executor.workers=2"], registry=reg)
    t = time.time()
    doc = run_stage(sc, "gait", Path(tempfile.mkdtemp(prefix="egoframe-verify-")), registry=reg, seed=sc.seed)
    print(json.dumps({"params": [round(v, 4) for v in doc["params"]], "reward": doc["reward"],
                      "generations": doc["generations"], "verify": doc["verify"]}, indent=1), f"\n{time.time() - t:.1f} s")
