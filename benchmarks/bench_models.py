"""Self-model benchmarks (a script printing figures; not a test).

    python benchmarks/bench_models.py --rows 4000             # throughput + scoring latency
    python benchmarks/bench_models.py --rows 100000 --memory  # peak memory streaming from a memmap

Builds a synthetic dataset (egoframe.testing.selfmodel.make_synthetic_dataset) with 5 frames
of --size² px and 60 IMU samples per step, then measures for each model:
training samples/s (forward+backward+step, CPU), time to score 50 and 1,000 candidates after
one observation (encoder once, N head passes), and with --memory the peak resident memory
of a training run streaming frames from the memory-mapped dataset (anonymous and
file-backed pages reported separately: file-backed pages of the memmap are page cache that
the kernel can reclaim). The machine, its load and the versions come first and the load at the
end last (``egoframe.bench``, the harness ``egoframe bench`` runs).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import threading
import time
from pathlib import Path

import numpy as np


def _status_kb(field: str) -> int:
    for line in open("/proc/self/status"):
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return 0


class PeakMem:
    def __init__(self):
        self.anon = self.file = self.rss = 0
        self._stop = False
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop:
            self.anon = max(self.anon, _status_kb("RssAnon"))
            self.file = max(self.file, _status_kb("RssFile"))
            self.rss = max(self.rss, _status_kb("VmRSS"))
            time.sleep(0.05)

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *a):
        self._stop = True
        self._t.join()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=4000, help="dataset size in steps")
    ap.add_argument("--size", type=int, default=128, help="frame side in pixels")
    ap.add_argument("--seconds", type=float, default=20.0, help="training seconds per model")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: robust when the 2 cores are shared; see docs)")
    ap.add_argument("--models", default="action_only,imu_ekf,cnn,cnn_imu,cnn_large")
    ap.add_argument("--memory", action="store_true", help="only the memory measurement (cnn, one epoch chunk)")
    ap.add_argument("--data", default="/tmp/egoframe_bench_data")
    args = ap.parse_args()

    import torch

    from egoframe.bench import load_avg, machine_line
    from egoframe.dataset import Dataset, split_by_episode
    from egoframe.testing.selfmodel import episode_observations, make_synthetic_dataset

    if args.threads:
        torch.set_num_threads(args.threads)
    print(machine_line(), flush=True)
    path = Path(args.data) / f"r{args.rows}_s{args.size}"
    if not (path / "meta.json").is_file():
        shutil.rmtree(path, ignore_errors=True)
        t = time.perf_counter()
        eps = max(4, args.rows // 100)
        make_synthetic_dataset(path, episodes=eps, steps=args.rows // eps, size=args.size, imu_samples=60)
        print(f"built dataset {path} in {time.perf_counter() - t:.1f} s")
    ds = Dataset(path)
    sp = split_by_episode(ds, val_fraction=0.05, test_fraction=0.05, seed=0)
    frames_gb = ds.frames.nbytes / 2**30
    print(f"dataset: {len(ds)} rows, frames {ds.frames.shape} = {frames_gb:.2f} GiB; torch threads {torch.get_num_threads()}")

    from egoframe_baselines.config import ActionOnlyConfig, ImuEkfConfig
    from egoframe_baselines.model import ActionOnlyModel, ImuEkfModel
    from egoframe_cnn.config import CnnConfig, CnnImuConfig
    from egoframe_cnn.model import CnnImuModel, CnnModel

    budget = {"max_seconds": args.seconds, "max_epochs": 1000.0, "patience": 1000, "val_max_rows": 512}
    if args.memory:
        m = CnnModel(CnnConfig(base=None, **{**budget, "max_epochs": 1.0}))  # the standalone visual model
        with PeakMem() as pk:
            t = time.perf_counter()
            rep = m.fit(ds, sp.train, sp.val, seed=0)
        print(json.dumps({
            "memory_rows": len(ds), "frames_GiB": round(frames_gb, 2), "samples_seen": rep.samples_seen, "seconds": round(time.perf_counter() - t, 1),
            "peak_rss_GiB": round(pk.rss / 2**20, 3), "peak_anon_GiB": round(pk.anon / 2**20, 3), "peak_file_backed_GiB": round(pk.file / 2**20, 3),
            "ru_maxrss_GiB": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20, 3),
        }))
        return

    builders = {
        "action_only": lambda: ActionOnlyModel(ActionOnlyConfig(**budget)),
        "imu_ekf": lambda: ImuEkfModel(ImuEkfConfig(**budget)),
        "cnn": lambda: CnnModel(CnnConfig(base=None, **budget)),  # standalone (the default is a residual on action_only)
        "cnn_large": lambda: CnnModel(CnnConfig(preset="large", base=None, **budget)),
        "cnn_imu": lambda: CnnImuModel(CnnImuConfig(**budget)),
    }
    trained: dict = {}
    observations, produced_by, _ = episode_observations(ds, int(np.asarray(ds.episode)[sp.test[0]]))
    rng = np.random.default_rng(0)
    for name in args.models.split(","):
        m = builders[name]()
        if name == "cnn_imu":
            m.set_base(trained.get("imu_ekf") or builders["imu_ekf"]())
            if m.base.net is None:
                m.base.fit(ds, sp.train, sp.val, seed=0)
        t = time.perf_counter()
        rep = m.fit(ds, sp.train, sp.val, seed=0)
        trained[name] = m
        res = {"model": name, "params": rep.info["parameters"], "train_samples_per_s": round(rep.samples_per_s, 1), "samples_seen": rep.samples_seen, "fit_wall_s": round(time.perf_counter() - t, 1)}
        for n in (50, 1000):
            times = []
            m.start_episode()
            for k in range(min(len(observations), 30)):
                cands = np.clip(rng.normal(0, 0.5, (n, 12)), -1, 1).astype(np.float32)
                t0 = time.perf_counter()
                m.observe(observations[k], produced_by[k])
                m.predict(cands)
                times.append(time.perf_counter() - t0)
            res[f"observe+score_{n}_ms_median"] = round(1000 * float(np.median(times[2:])), 2)
        t0 = time.perf_counter()
        m.predict_rows(ds, sp.test)
        res["predict_rows_per_s"] = round(len(sp.test) / (time.perf_counter() - t0), 1)
        print(json.dumps(res), flush=True)
    print(json.dumps({"load_after": load_avg()}))
    if os.environ.get("EGOFRAME_BENCH_KEEP") != "1" and args.rows >= 50000:
        shutil.rmtree(path, ignore_errors=True)


if __name__ == "__main__":
    main()
