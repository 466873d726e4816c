"""Configuration of the ``cpg`` gait generator."""

from __future__ import annotations

import attrs

from egoframe.config import check_cross_fields, field

LAYOUTS = ("shared", "free", "trot")
#: parameters of each layout (= ``egoframe_cpg.gait.LAYOUTS[name].n``; kept here so the config stays light)
LAYOUT_SIZES = {"shared": 16, "free": 36, "trot": 10}


@attrs.frozen
class CPGConfig:
    layout: str = field(
        "trot",
        "parameter layout: 'shared' (the reference's 16: one phase per leg, front/hind amplitudes and offsets, "
        "mirrored inner offsets), 'free' (36: a, b, c per joint) or 'trot' (10: a diagonal trot with a knee phase lag; the default: on the dart robot the shared layout "
        "cannot lag the knee behind the hip and barely walks)",
        choices=LAYOUTS,
    )
    inner_offsets: str = field(
        "symmetric",
        "sign of the shared layout's inner offsets p10/p11 on the right legs: 'symmetric' (the same value on both "
        "sides: a symmetric splay on robots whose joint signs are mirrored, like the dart robot) or 'mirrored' "
        "(+ left, − right: the reference's raw numbers, for robots with one joint sign convention for both sides)",
        choices=("symmetric", "mirrored"),
    )
    period: float | None = field(
        None, "gait period T in control steps (None: the layout's tuned period; trot: 4 = 1 s; shared/free: 8 = 2 s, the reference's)", gt=0
    )
    mirror: bool = field(
        False,
        "emit the mirror image of the gait: the left and right legs' commands swapped (LH↔RH, LF↔RF). On a robot that is "
        "left-right symmetric with mirrored joint signs (the dart robot) the mirror of a gait that turns or steps left "
        "turns or steps right by the same amount (docs/tasks.md, 'turn_right: the mirror of turn_left')",
    )
    initial: tuple[float, ...] | None = field(
        None, "initial parameters (None: the layout's built-in hand-tuned gait)"
    )
    population: int = field(20, "individuals per hill-climbing generation (supplement §3: 20)", ge=2, le=10_000)
    from_scratch: int = field(4, "individuals drawn entirely from scratch each generation (supplement §3: 4)", ge=0, le=10_000)
    mutation: str = field(
        "redraw",
        "how a copy changes its one coefficient: 'redraw' uniformly from its range (supplement §3) or "
        "'gaussian' (add N(0, mutation_std × range))",
        choices=("redraw", "gaussian"),
    )
    mutation_std: float = field(0.1, "relative std of a 'gaussian' mutation", gt=0)
    mutate_coefficients: int = field(1, "coefficients re-drawn per copy (supplement §3: 1)", ge=1, le=1000)

    def __attrs_post_init__(self):
        """Cross-field rule: ``initial`` has one value per parameter of ``layout``."""
        n = LAYOUT_SIZES[self.layout]
        check_cross_fields(
            [("initial", f"must have {n} values for layout '{self.layout}', got {len(self.initial)}")]
            if self.initial is not None and len(self.initial) != n else []
        )
