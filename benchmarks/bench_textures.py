"""Texture generation speed at the default size, cache speed, and a preview image.

    python benchmarks/bench_textures.py [--size 2048] [--seeds 5] [--preview docs/img/textures_preview.png]

For each procedural texture, in a fresh subprocess (so nothing is cached or warmed up): the
first generation (cold: includes one-time FFT planning and imports), then ``--seeds`` more
seeds (warm: each a new tile, no cache hit). Then an in-memory LRU hit and an on-disk cache
load. Prints a Markdown table. The preview shows, per texture: the whole tile tiled 2×2
(seams would show), a 0.5 m × 0.5 m crop at full resolution, and the egocentric camera's
view from the ``dart`` simulator when it is installed.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

NAMES = ("rug", "grids", "color_dots", "grass")

_CHILD = r"""
import json, sys, time, tempfile, os
t0 = time.perf_counter()
from egoframe.registry import default_registry
from egoframe_textures.base import clear_memory_cache
name, size, seeds = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
reg = default_registry()
tex = reg.build("texture", name, {"size": size})
c = time.process_time(); t = time.perf_counter(); img = tex.generate(0)
cold, cold_cpu = time.perf_counter() - t, time.process_time() - c
warm, warm_cpu = [], []
for s in range(1, seeds + 1):
    c = time.process_time(); t = time.perf_counter(); tex.generate(s)
    warm.append(time.perf_counter() - t); warm_cpu.append(time.process_time() - c)
t = time.perf_counter(); tex.generate(0); lru = time.perf_counter() - t
with tempfile.TemporaryDirectory() as d:
    disk_tex = reg.build("texture", name, {"size": size, "cache_dir": d})
    clear_memory_cache(); disk_tex.generate(0)
    clear_memory_cache()
    t = time.perf_counter(); disk_tex.generate(0); disk = time.perf_counter() - t
print(json.dumps({"cold": cold, "cold_cpu": cold_cpu, "warm": warm, "warm_cpu": warm_cpu, "lru": lru, "disk": disk, "shape": list(img.pixels.shape),
                  "texel": img.texel_size}))
"""


def bench(size: int, seeds: int) -> dict:
    env = dict(os.environ)
    env.pop("EGOFRAME_TEXTURE_CACHE", None)
    out = {}
    for name in NAMES:
        res = subprocess.run([sys.executable, "-c", _CHILD, name, str(size), str(seeds)], capture_output=True, text=True, env=env, check=True)
        out[name] = json.loads(res.stdout.strip().splitlines()[-1])
    return out


def machine(facts: dict | None = None) -> str:
    """The harness's machine line (egoframe.bench: CPU, cores, load, versions) and OpenCV's threads."""
    import cv2

    from egoframe.bench import machine_line

    return f"{machine_line(facts).removeprefix('machine: ')}, OpenCV {cv2.__version__} ({cv2.getNumThreads()} threads)"


def preview(path: str, size: int) -> None:
    import cv2
    import numpy as np

    from egoframe.registry import default_registry

    reg = default_registry()
    sim = None
    if "dart" in reg.names("simulator"):
        try:
            sim = reg.build("simulator", "dart", {})
        except Exception as exc:  # noqa: BLE001 - the preview works without the camera row
            print(f"(no egocentric row: {exc})", file=sys.stderr)
    tiles, crops, views = [], [], []
    cell = 384
    for name in NAMES:
        img = reg.build("texture", name, {"size": size}).generate(0)
        p = img.pixels if img.pixels.ndim == 3 else np.repeat(img.pixels[..., None], 3, -1)
        tiles.append(cv2.resize(np.tile(p, (2, 2, 1)), (cell, cell), interpolation=cv2.INTER_AREA))
        k = int(round(0.5 / img.texel_size))
        crops.append(cv2.resize(p[:k, :k], (cell, cell), interpolation=cv2.INTER_NEAREST))
        if sim is not None:
            sim.set_texture(img)
            obs = sim.reset(0)
            f = np.asarray(obs.frames[-1])
            views.append(np.repeat(cv2.resize(f, (cell, cell), interpolation=cv2.INTER_NEAREST)[..., None], 3, -1))
    rows = [np.concatenate(tiles, 1), np.concatenate(crops, 1)]
    labels = [f"2x2 tiles of one {size * img.texel_size:.2f} m tile", "0.5 m x 0.5 m at full resolution"]
    if views:
        rows.append(np.concatenate(views, 1))
        labels.append("egocentric camera (dart, 128x128 gray)")
    pad = 28
    canvas = np.full((len(rows) * (cell + pad) + pad, 4 * cell, 3), 255, np.uint8)
    for j, name in enumerate(NAMES):
        cv2.putText(canvas, name, (j * cell + 8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 2, cv2.LINE_AA)
    for i, (row, label) in enumerate(zip(rows, labels)):
        y = pad + i * (cell + pad)
        canvas[y : y + cell] = row
        cv2.putText(canvas, label, (8, y + cell + 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (60, 60, 60), 1, cv2.LINE_AA)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    cv2.imwrite(path, cv2.cvtColor(canvas, cv2.COLOR_RGB2BGR))
    print(f"preview written to {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=2048)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--preview", default="docs/img/textures_preview.png")
    ap.add_argument("--no-preview", action="store_true")
    args = ap.parse_args()
    from egoframe.bench import machine_facts

    facts = machine_facts()  # its load: before the run
    res = bench(args.size, args.seeds)
    print(f"machine: {machine(facts)}; load average before the run {facts['load'][0] if facts['load'] else '?'}")
    print(f"size {args.size}² texels; warm = {args.seeds} further seeds (each a new tile)\n")
    print("| texture | tile | cold first call: wall / CPU (s) | warm median: wall / CPU (s) | warm max wall (s) | LRU hit (ms) | disk-cache load (ms) |")
    print("|---|---|---|---|---|---|---|")
    for name, r in res.items():
        w, wc = sorted(r["warm"]), sorted(r["warm_cpu"])
        side = r["shape"][0] * r["texel"]
        print(f"| {name} | {r['shape'][0]}² × {r['texel'] * 1000:.1f} mm = {side:.2f} m | {r['cold']:.3f} / {r['cold_cpu']:.3f} "
              f"| {w[len(w) // 2]:.3f} / {wc[len(wc) // 2]:.3f} | {max(w):.3f} | {r['lru'] * 1e3:.3f} | {r['disk'] * 1e3:.1f} |")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    if not args.no_preview:
        preview(args.preview, args.size)


if __name__ == "__main__":
    main()
