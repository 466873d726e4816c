"""What the frames resolve of the ground under the feet, measured on a mixed-terrain run.

    python experiments/ground_probe.py runs/forward_mixed/<run> --json docs/data/terrain/ground_probe.json
    python experiments/ground_probe.py --table docs/data/terrain/ground_probe.json --doc docs/terrain.md

docs/terrain.md found that ``cnn_imu`` captures none of the friction oracle's gain. Two
explanations are possible: the gray frames do not tell the patch families apart (or do not show the
ground under the feet at the lags the model remembers), or they do and the residual network did not
learn it. This script separates them with the run's own dataset and split:

1. **Probe.** Per observation, 26 texture statistics of its last (gray) frame, the frame the models
   see: an 8-bin intensity histogram, mean and std, mean absolute gradients at 32 and 64 px, the
   log power in 8 radial frequency bands and the spread of 8 × 8 block means. A small softmax
   classifier (one hidden layer of 64, full-batch L-BFGS, fixed seed) reads the statistics of the
   frames ``lag`` steps back (the episode's first frame stands in before it) and predicts, for each
   foot, the PRIVILEGED material under it now (``foot_material``: training labels only). Trained on
   the split's training episodes, scored on its test episodes: accuracy against chance (the most
   frequent material) per lag, and for the frames ``cnn``'s ``memory`` shows it (now, 6, 12, 20).
   A second probe, a small CNN (:class:`CnnProbe`), reads the frames of ``CNN_LAGS`` as image channels
   (32 × 32), so it also knows *where* in each frame a texture lies.
2. **Does it carry the oracle's gain?** ``friction_oracle_imu``'s network (the scenario's
   configuration, the same trainer, budget and seed as the run's oracle) trained and evaluated with the probe's *expected*
   friction under each foot (Σ_k p_k μ_k) in place of the true friction:
   a visual model (frames → material → friction, plus the IMU) with nothing privileged at
   prediction time, once per probe. Training rows get out-of-fold estimates (two folds over the training episodes),
   test rows the estimate of a probe fitted on all training episodes. Its R² is compared with
   ``imu_ekf`` and the true oracle from the run's evaluate stage on the same test rows (paired
   bootstrap intervals over rows), overall and after a crossing.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

LAGS = (0, 3, 6, 9, 12, 16, 20, 27, 35)
MEMORY = (0, 6, 12, 20)
#: the CNN probe's frames: lags spread over the 6-27 steps after which the feet reach the ground a frame
#: shows (docs/world.md, "What the camera sees"; fixed from that geometry, not from these results)
CNN_LAGS = (6, 9, 12, 16, 20, 27)
OUTPUTS = ("dx", "dy", "dyaw")


def texture_stats(frame: np.ndarray) -> np.ndarray:
    """26 statistics of one gray frame (module docstring)."""
    f = np.asarray(frame, np.float64)
    h, w = f.shape
    s64 = f[: h // (h // 64) * (h // 64), : w // (w // 64) * (w // 64)].reshape(64, h // 64, 64, w // 64).mean(axis=(1, 3))
    s32 = s64.reshape(32, 2, 32, 2).mean(axis=(1, 3))
    hist = np.histogram(s32, bins=8, range=(0, 255))[0] / s32.size
    grads = [np.abs(np.diff(s, axis=a)).mean() for s in (s32, s64) for a in (0, 1)]
    p = np.abs(np.fft.fftshift(np.fft.fft2(s64 - s64.mean()))) ** 2
    yy, xx = np.mgrid[-32:32, -32:32]
    r = np.hypot(yy, xx)
    bands = [np.log1p(p[(r >= lo) & (r < hi)].mean()) for lo, hi in zip(np.geomspace(1, 32, 9)[:-1], np.geomspace(1, 32, 9)[1:], strict=True)]
    blocks = s64.reshape(8, 8, 8, 8).mean(axis=(1, 3))
    return np.r_[hist, s32.mean() / 255, s32.std() / 255, np.array(grads) / 255, bands, blocks.std() / 255]


def lagged(ds, obs: np.ndarray, lag: int) -> np.ndarray:
    """The observation ``lag`` steps before each of ``obs`` in its episode (its first one before that)."""
    ep = np.asarray(ds.obs_episode)
    start = np.searchsorted(ep, ep[obs], side="left")  # observations are stored episode by episode
    return np.maximum(obs - lag, start)


class Probe:
    """Softmax classifier per foot on standardised statistics (one hidden layer, L-BFGS)."""

    def __init__(self, n_classes: int, seed: int = 0, hidden: int = 64, iters: int = 300):
        self.k, self.seed, self.hidden, self.iters = n_classes, seed, hidden, iters

    def fit(self, X: np.ndarray, Y: np.ndarray) -> Probe:
        import torch

        torch.manual_seed(self.seed)
        self.mean, self.std = X.mean(axis=0), X.std(axis=0) + 1e-9
        Xt = torch.tensor((X - self.mean) / self.std, dtype=torch.float32)
        Yt = torch.tensor(Y, dtype=torch.long)
        n_feet = Y.shape[1]
        self.net = torch.nn.Sequential(torch.nn.Linear(X.shape[1], self.hidden), torch.nn.Tanh(), torch.nn.Linear(self.hidden, n_feet * self.k))
        opt = torch.optim.LBFGS(self.net.parameters(), max_iter=self.iters, history_size=20, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            logits = self.net(Xt).reshape(-1, n_feet, self.k)
            loss = torch.nn.functional.cross_entropy(logits.reshape(-1, self.k), Yt.reshape(-1))
            loss = loss + 1e-4 * sum((p ** 2).sum() for p in self.net.parameters())
            loss.backward()
            return loss

        opt.step(closure)
        self.n_feet = n_feet
        return self

    def proba(self, X: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            logits = self.net(torch.tensor((X - self.mean) / self.std, dtype=torch.float32)).reshape(-1, self.n_feet, self.k)
            return torch.softmax(logits, dim=-1).numpy().astype(np.float64)


class CnnProbe:
    """A small CNN per foot on the lagged frames as channels (32 × 32, block means of the gray
    frames): three 3 × 3 convolutions (16, 32, 32 channels, two 2 × 2 max-pools), then 64 → one
    softmax per foot. The flattened map keeps where in the frame a texture lies, which decides
    which foot will stand on it. Adam (lr 1e-3, batch 256, ``epochs``), fixed seed."""

    def __init__(self, n_classes: int, seed: int = 0, epochs: int = 12):
        self.k, self.seed, self.epochs = n_classes, seed, epochs

    def _net(self, channels: int, n_feet: int):
        import torch.nn as nn

        return nn.Sequential(nn.Conv2d(channels, 16, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
                             nn.Conv2d(16, 32, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
                             nn.Conv2d(32, 32, 3, padding=1), nn.ReLU(), nn.Flatten(),
                             nn.Linear(32 * 8 * 8, 64), nn.ReLU(), nn.Linear(64, n_feet * self.k))

    def fit(self, X: np.ndarray, Y: np.ndarray) -> CnnProbe:
        import torch

        torch.manual_seed(self.seed)
        self.n_feet = Y.shape[1]
        self.net = self._net(X.shape[1], self.n_feet)
        opt = torch.optim.Adam(self.net.parameters(), lr=1e-3)
        rng = np.random.default_rng(self.seed)
        Yt = torch.tensor(Y, dtype=torch.long)
        for _ in range(self.epochs):
            order = rng.permutation(len(X))
            for i in range(0, len(X), 256):
                b = order[i:i + 256]
                logits = self.net(torch.tensor(X[b], dtype=torch.float32) / 255.0).reshape(-1, self.k)
                loss = torch.nn.functional.cross_entropy(logits, Yt[b].reshape(-1))
                opt.zero_grad()
                loss.backward()
                opt.step()
        return self

    def proba(self, X: np.ndarray) -> np.ndarray:
        import torch

        out = []
        with torch.no_grad():
            for i in range(0, len(X), 1024):
                logits = self.net(torch.tensor(X[i:i + 1024], dtype=torch.float32) / 255.0).reshape(-1, self.n_feet, self.k)
                out.append(torch.softmax(logits, dim=-1).numpy().astype(np.float64))
        return np.concatenate(out)


class GroundView:
    """A dataset with its ``foot_friction`` replaced (everything else read through)."""

    def __init__(self, ds, foot_friction: np.ndarray):
        self._ds, self.foot_friction = ds, foot_friction

    def __getattr__(self, name):
        return getattr(self._ds, name)

    def __len__(self):
        return len(self._ds)


def render(doc: dict, path: str) -> str:
    """The docs block (markdown) of a results file."""
    acc = doc["accuracy"]
    lags = [k for k in acc if not k.startswith("cnn") and "," not in k]
    feet = ", ".join(f"{v:.2f}" for v in acc[next(k for k in acc if k.startswith("cnn"))]["per foot"])
    lines = [f"Generated by `python experiments/ground_probe.py --table {path} --doc docs/terrain.md` (from run `{doc['run']}`; "
             f"materials {', '.join(f'{n} μ {m:.2f}' for n, m in zip(doc['materials'], doc['friction'], strict=True))}).", "",
             "Accuracy of the material under each foot on the test episodes (chance: the most frequent material, "
             f"{doc['chance']:.2f}), from the gray frame `lag` steps back:", "",
             "| probe | " + " | ".join(f"lag {k}" for k in lags) + " | memory frames " + next(k for k in acc if "," in k and not k.startswith("cnn"))
             + " | CNN on lags " + next(k for k in acc if k.startswith("cnn"))[4:] + " |",
             "|---|" + "---|" * (len(lags) + 2),
             "| accuracy | " + " | ".join(f"{acc[k]['all feet']:.2f}" for k in lags) + " | "
             + f"{acc[next(k for k in acc if ',' in k and not k.startswith('cnn'))]['all feet']:.2f} | "
             + f"{acc[next(k for k in acc if k.startswith('cnn'))]['all feet']:.2f} (per foot {feet}) |", "",
             f"Friction estimated from the probes' probabilities (Σ p·μ): RMSE {doc['visual_friction_rmse']['stats']:.3f} (statistics probe), "
             f"{doc['visual_friction_rmse']['cnn']:.3f} (CNN probe), against the friction's own spread {doc['friction_std']:.3f} "
             "(std on the test rows).", "",
             "R² differences (A − B, the same test rows, [95 % interval]); `visual_friction_imu` is `friction_oracle_imu`'s network "
             "with the probe's friction estimate in place of the true friction:", "",
             "| rows | A − B | dx | dy | dyaw |", "|---|---|---|---|---|"]
    for subset, cmp in doc["comparisons"].items():
        for pair, vals in cmp.items():
            if pair == "rows":
                continue
            cells = [f"{d:+.3f} [{lo:+.3f}, {hi:+.3f}] " + (f"**{v}**" if v in ("better", "worse") else "no detectable difference")
                     for d, lo, hi, v in (vals[o] for o in OUTPUTS)]
            lines.append(f"| {subset} ({cmp['rows']}) | {pair.replace(' - ', ' − ')} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path, nargs="?", help="a finished run of scenarios/forward_mixed.yaml (collect, train, evaluate)")
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--table", type=Path, help="only render the docs block of a results file written by --json")
    ap.add_argument("--doc", type=Path, help="with --table: replace the <!-- probe:begin --> … <!-- probe:end --> block of this file")
    args = ap.parse_args()
    if args.table is not None:
        text = render(json.loads(args.table.read_text()), str(args.table))
        if args.doc is None:
            sys.stdout.write(text)
            return 0
        from experiments.study_tables import replace_block

        replace_block(args.doc, "probe", text)
        print(f"wrote the probe block of {args.doc}")
        return 0
    if args.run is None:
        ap.error("give a run folder (or --table)")

    from egoframe.records import MOTION_NAMES
    from egoframe.registry import default_registry
    from egoframe.scenario import load_scenario
    from egoframe.seeding import derive_seed, stage_seed
    from egoframe.stage_artifacts import load_split
    from egoframe.stats import compare_predictions

    run = args.run
    for need in ("collect/split.npz", "evaluate/predictions.npz", "scenario.yaml"):
        if not (run / need).exists():
            raise SystemExit(f"{run / need} does not exist: give a finished run of scenarios/forward_mixed.yaml")
    t0 = time.perf_counter()
    ds, split = load_split(run / "collect")
    if not ds.has_ground:
        raise SystemExit(f"{run}: its dataset has no ground arrays (collected on a ground of materials, e.g. the patches texture)")
    mat = np.asarray(ds.foot_material, np.int64)
    mu_obs = np.asarray(ds.foot_friction, np.float64)
    k = int(mat.max()) + 1
    mu_of = np.array([np.nanmedian(mu_obs[mat == c]) for c in range(k)])
    names = next((e["materials"] for e in ds.episodes if e.get("materials")), [str(c) for c in range(k)])
    feats = np.stack([texture_stats(ds.frames[o, -1]) for o in range(len(ds.frames))])
    row_obs = np.asarray(ds.row_obs, np.int64)
    ep_rows = np.asarray(ds.episode)

    def X_of(rows, lags):
        return np.hstack([feats[lagged(ds, row_obs[rows], L)] for L in lags])

    small = ds.frames[:, -1].reshape(len(ds.frames), 32, ds.frames.shape[2] // 32, 32, ds.frames.shape[3] // 32).mean(axis=(2, 4))
    small = small.astype(np.float32)

    def images_of(rows, lags):
        return np.stack([small[lagged(ds, row_obs[rows], L)] for L in lags], axis=1)

    tr, te = np.asarray(split.train), np.asarray(split.test)
    y_tr, y_te = mat[row_obs[tr]], mat[row_obs[te]]
    chance = float(max(np.mean(y_te == c) for c in range(k)))
    out = {"run": str(run), "materials": names, "friction": mu_of.tolist(), "chance": chance, "accuracy": {}}
    for lags in [(L,) for L in LAGS] + [MEMORY]:
        probe = Probe(k).fit(X_of(tr, lags), y_tr)
        p = probe.proba(X_of(te, lags))
        acc = float(np.mean(p.argmax(-1) == y_te))
        out["accuracy"][",".join(map(str, lags))] = {"all feet": acc, "per foot": np.mean(p.argmax(-1) == y_te, axis=0).tolist()}
        print(f"lags {lags}: accuracy {acc:.3f} (chance {chance:.3f})", file=sys.stderr)
        if lags == MEMORY:
            conf = np.zeros((k, k), int)
            np.add.at(conf, (y_te.ravel(), p.argmax(-1).ravel()), 1)
            out["confusion_memory"] = conf.tolist()

    # the CNN probe on the frames of CNN_LAGS
    cnn = CnnProbe(k).fit(images_of(tr, CNN_LAGS), y_tr)
    p = cnn.proba(images_of(te, CNN_LAGS))
    out["accuracy"]["cnn " + ",".join(map(str, CNN_LAGS))] = {"all feet": float(np.mean(p.argmax(-1) == y_te)),
                                                              "per foot": np.mean(p.argmax(-1) == y_te, axis=0).tolist()}
    conf = np.zeros((k, k), int)
    np.add.at(conf, (y_te.ravel(), p.argmax(-1).ravel()), 1)
    out["confusion_cnn"] = conf.tolist()
    print(f"cnn probe {CNN_LAGS}: accuracy {np.mean(p.argmax(-1) == y_te):.3f}", file=sys.stderr)

    # 2. a visual friction estimate in the oracle's place
    reg = default_registry()
    scn = load_scenario(run / "scenario.yaml", registry=reg)
    spec = scn.models["friction_oracle_imu"]
    # the train stage's seed of the oracle: the networks differ in their friction input alone
    seed = derive_seed(stage_seed(scn.seed, "train", space=scn.study.seed_space), "train", "friction_oracle_imu")
    pred = np.load(run / "evaluate" / "predictions.npz", allow_pickle=False)
    rows = np.asarray(pred["rows"], np.int64)
    test = ~np.asarray(pred["heldout"], bool)
    cols = [MOTION_NAMES.index(o) for o in OUTPUTS]
    y = np.asarray(pred["motion"], np.float64)[:, cols]
    preds = {m: np.asarray(pred[f"pred/{m}"], np.float64)[:, cols] for m in ("imu_ekf", "cnn_imu", "friction_oracle_imu")}
    train_eps = np.unique(ep_rows[tr])
    folds = [train_eps[0::2], train_eps[1::2]]
    other = np.setdiff1d(np.arange(len(ds)), tr)
    probes = {"stats": (lambda: Probe(k), lambda r: X_of(r, MEMORY)), "cnn": (lambda: CnnProbe(k), lambda r: images_of(r, CNN_LAGS))}
    out["visual_friction_rmse"] = {}
    for pname, (make, inputs) in probes.items():
        est = np.full(mu_obs.shape, np.nan)
        for i, held in enumerate(folds):  # out-of-fold estimates for the training rows
            fit_rows = tr[np.isin(ep_rows[tr], folds[1 - i])]
            pred_rows = tr[np.isin(ep_rows[tr], held)]
            est[row_obs[pred_rows]] = make().fit(inputs(fit_rows), mat[row_obs[fit_rows]]).proba(inputs(pred_rows)) @ mu_of
        est[row_obs[other]] = make().fit(inputs(tr), y_tr).proba(inputs(other)) @ mu_of
        known = np.isfinite(est[row_obs[te]])
        out["visual_friction_rmse"][pname] = float(np.sqrt(np.mean((est[row_obs[te]][known] - mu_obs[row_obs[te]][known]) ** 2)))
        view = GroundView(ds, est.astype(np.float32))
        model = spec.build(reg)
        model.fit(view, split.train, split.val, seed=seed)
        preds[f"visual_friction_imu ({pname})"] = np.asarray(model.predict_rows(view, rows), np.float64)[:, cols]
    out["friction_std"] = float(np.nanstd(mu_obs[row_obs[te]]))
    _, crossed = ds.ground_of_rows()
    out["comparisons"] = {}
    for subset, idx in (("all", np.flatnonzero(test)), ("after a crossing", np.flatnonzero(test & crossed[rows]))):
        cmp = {}
        pairs = [("friction_oracle_imu", "imu_ekf")] + [(f"visual_friction_imu ({p})", b) for p in probes for b in ("imu_ekf", "cnn_imu")]
        for a, b in pairs:
            cs = compare_predictions(a, b, preds[a][idx] - y[idx], preds[b][idx] - y[idx], y[idx], metric="r2", outputs=OUTPUTS, seed=1)
            cmp[f"{a} - {b}"] = {c.metric.split(".")[1]: [c.diff, c.lo, c.hi, c.verdict] for c in cs}
        out["comparisons"][subset] = {"rows": int(len(idx)), **cmp}
    out["seconds"] = time.perf_counter() - t0
    text = json.dumps(out, indent=1)
    if args.json:
        args.json.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
