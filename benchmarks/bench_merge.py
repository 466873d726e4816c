"""Peak memory of merging collection shards into one dataset (the collect stage's last step).

  python benchmarks/bench_merge.py --episodes 100     # 2 shards × 100 episodes × 100 steps

Writes two synthetic shard datasets (random 5×128×128 frames) to a temporary folder, then
merges them in a fresh process and prints that process's peak resident memory.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile

MAKE = """
import sys, numpy as np
from pathlib import Path
from egoframe.dataset import DatasetWriter
from egoframe.records import EpisodeRecord, Observation
out, n_eps = Path(sys.argv[1]), int(sys.argv[2])
frames = np.random.default_rng(0).integers(0, 255, (5, 128, 128), dtype=np.uint8)
for shard in range(2):
    w = DatasetWriter(out / f"s{shard}", textures=["rug"])
    for e in range(n_eps):
        obs = [Observation(frames=frames, imu=np.zeros((60, 6)), joint_positions=np.zeros(12),
                           base_pose=[0, 0, 0, 1, 0, 0, 0], motion=np.zeros(6)) for _ in range(101)]
        w.add_episode(obs, [np.zeros(12)] * 100, EpisodeRecord(shard * n_eps + e, e, "rug", 0, 100, False, False))
    w.close()
"""

MERGE = """
import resource, sys, time
from pathlib import Path
from egoframe.dataset import merge
out = Path(sys.argv[1]); t = time.perf_counter()
ds = merge([out / "s0", out / "s1"], out / "merged")
print(f"merged {len(ds)} rows, {ds.frames.nbytes / 2**30:.2f} GiB of frames in {time.perf_counter() - t:.1f} s; "
      f"peak RSS of the merging process {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=100, help="episodes of 100 steps per shard")
    args = ap.parse_args()
    from egoframe.bench import machine_line

    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-c", MAKE, tmp, str(args.episodes)], check=True)
        subprocess.run([sys.executable, "-c", MERGE, tmp], check=True)


if __name__ == "__main__":
    main()
