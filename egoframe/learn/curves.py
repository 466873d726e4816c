"""Learning curves: CSV, PNG, and TensorBoard when it is installed."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

HEADER = ("samples_seen", "seconds", "train_loss", "val_loss")


def write_curve(log_dir: Path, rows: Sequence[Sequence[float]], title: str = "") -> None:
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    with open(log_dir / "curve.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(HEADER)
        w.writerows([[f"{v:.6g}" for v in r] for r in rows])
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    if rows:
        s = [r[0] for r in rows]
        ax.plot(s, [r[2] for r in rows], label="train", marker=".")
        ax.plot(s, [r[3] for r in rows], label="validation", marker=".")
    ax.set_xlabel("training samples seen")
    ax.set_ylabel("MSE (normalised targets)")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(log_dir / "curve.png", dpi=100)
    plt.close(fig)
    try:
        from torch.utils.tensorboard import SummaryWriter  # needs the tensorboard package
    except Exception:  # noqa: BLE001 - optional
        return
    writer = SummaryWriter(str(log_dir / "tensorboard"))
    for r in rows:
        writer.add_scalar("loss/train", r[2], int(r[0]))
        writer.add_scalar("loss/val", r[3], int(r[0]))
    writer.close()
