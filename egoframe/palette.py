"""One colour per self-model, the same in every figure (Fig. 2, trajectories, report plots).

:func:`model_colour` maps a model key (``cnn``, ``imu_ekf``, …) to a matplotlib colour:
the built-in keys have fixed colours; any other key gets one from a spare list, picked by
a stable hash of the key (so a key keeps its colour whatever else the scenario holds).
:func:`controller_colour` colours a controller like its model (``mpc+cnn`` like ``cnn``);
``open_loop`` (no model) is grey. Ground truth is drawn in :data:`TRUTH`.
"""

from __future__ import annotations

import hashlib

#: ground truth in every figure
TRUTH = "#000000"
#: the controller without a model
OPEN_LOOP = "#7f7f7f"

#: fixed colours of the model keys the scenarios use (tab10, plus shades of blue for the vision controls)
MODEL_COLOURS: dict[str, str] = {
    "cnn": "#1f77b4",           # blue
    "action_only": "#ff7f0e",   # orange
    "imu_ekf": "#2ca02c",       # green
    "cnn_imu": "#9467bd",       # purple
    "proprio": "#8c564b",       # brown
    "ridge": "#e377c2",         # pink
    "cnn_shuffled": "#17becf",  # cyan
    "cnn_blank": "#bcbd22",     # olive
    "cnn_noaug": "#393b79",     # indigo
}

#: colours for other keys (none of them grey, black or one of the above)
SPARE = ("#d62728", "#637939", "#843c39", "#7b4173", "#e7ba52", "#3182bd", "#31a354", "#756bb1", "#e6550d", "#a55194")


def model_colour(key: str) -> str:
    """The colour of self-model ``key`` (a ``#rrggbb`` string)."""
    if key in MODEL_COLOURS:
        return MODEL_COLOURS[key]
    h = int.from_bytes(hashlib.sha1(key.encode()).digest()[:4], "big")
    return SPARE[h % len(SPARE)]


def controller_colour(name: str) -> str:
    """The colour of controller ``name``: its model's (``mpc+<key>``), grey for ``open_loop``."""
    kind, plus, model = name.partition("+")
    if plus and model:
        return model_colour(model)
    return OPEN_LOOP


def bgr(colour: str) -> tuple[int, int, int]:
    """``#rrggbb`` as an OpenCV (blue, green, red) tuple."""
    c = colour.lstrip("#")
    r, g, b = (int(c[i : i + 2], 16) for i in (0, 2, 4))
    return (b, g, r)


__all__ = ["MODEL_COLOURS", "OPEN_LOOP", "TRUTH", "bgr", "controller_colour", "model_colour"]
