"""The behaviour repertoire (MAP-Elites) and its search on a damaged robot (intelligent trial and
error), on synthetic fitness landscapes: a tiny scale, no simulator."""

from __future__ import annotations

import numpy as np
import pytest

from egoframe.stages.adapt.repertoire import Axis, Elite, build_repertoire, guarded_fitness, search_repertoire

AXES = (Axis("a", 0.0, 1.0, 8), Axis("b", 0.0, 1.0, 8))


def intact(p):
    """Fitness on the intact robot: best near (0.7, 0.5); the descriptor is the parameters."""
    p = np.asarray(p, np.float64)
    return 10.0 - 10.0 * float(np.sum((p - [0.7, 0.5]) ** 2))


def evaluate(batch):
    return [(intact(p), np.clip(p, 0, 1)) for p in batch]


def vary(p, rng):
    return np.clip(p + rng.normal(0, 0.15, 2), 0, 1)


def repertoire(batches=40, min_fitness=-np.inf):
    rng = np.random.default_rng(0)
    return build_repertoire(evaluate, [np.array([0.5, 0.5])], vary, AXES, batches=batches, batch_size=16, rng=rng, min_fitness=min_fitness)


def test_map_elites_fills_the_grid_and_keeps_the_fittest_per_cell():
    elites, info = repertoire()
    cells = [e.cell for e in elites]
    assert len(set(cells)) == len(cells) and len(cells) > 40  # of 64 cells
    assert info["evaluations"] == 1 + 40 * 16 and info["cells"] == 64
    assert [h[0] for h in info["history"]] == sorted(h[0] for h in info["history"])  # cells are never lost
    for e in elites:
        assert e.cell == tuple(ax.bin(v) for ax, v in zip(AXES, e.descriptor, strict=True))
        assert e.fitness == pytest.approx(intact(e.params))
    # the elite of a cell is at least as fit as any evaluated gait that fell in it: re-run with the
    # same generator and record every evaluation
    seen = []

    def recording(batch):
        out = evaluate(batch)
        seen.extend((tuple(ax.bin(v) for ax, v in zip(AXES, d, strict=True)), f) for f, d in out)
        return out

    again, _ = build_repertoire(recording, [np.array([0.5, 0.5])], vary, AXES, batches=40, batch_size=16, rng=np.random.default_rng(0))
    best = {}
    for cell, f in seen:
        best[cell] = max(best.get(cell, -np.inf), f)
    assert {e.cell: e.fitness for e in again} == pytest.approx(best)


def test_min_fitness_keeps_gaits_that_do_not_walk_out():
    elites, _ = repertoire(batches=10, min_fitness=8.0)
    assert elites and all(e.fitness > 8.0 for e in elites)
    with pytest.raises(RuntimeError, match="minimum fitness"):
        build_repertoire(evaluate, [np.array([0.0, 0.0])], vary, AXES, batches=1, batch_size=2, rng=np.random.default_rng(0), min_fitness=9.0)


def damaged(p):
    """The damage: every gait with a > 0.45 loses most of its fitness (the region the intact optimum is in)."""
    return intact(p) - (12.0 if p[0] > 0.45 else 0.0)


def test_the_search_recovers_within_a_few_trials():
    elites, _ = repertoire()
    calls = []

    def trial(i, params):
        calls.append(i)
        return damaged(params)

    # a damage with a sharp edge (at a = 0.45): a kernel length of a fifth of the range resolves it
    res = search_repertoire(elites, AXES, trial, budget=20, alpha=0.9, length=0.2)
    best_possible = max(damaged(e.params) for e in elites)
    assert res.trials and len(res.trials) == len(calls) <= 20 and len(set(calls)) == len(calls)  # never the same elite twice
    assert res.chosen == max(res.trials, key=lambda t: t[1])[0]
    assert damaged(elites[res.chosen].params) >= 0.85 * best_possible, (res, best_possible)
    assert len(calls) < len(elites) / 3  # far fewer trials than elites: the prior and the model do the work
    first = calls[0]
    assert elites[first].fitness == max(e.fitness for e in elites)  # before any trial: the intact best (the prior)
    # without the damage the first trial is already good enough
    undamaged = search_repertoire(elites, AXES, lambda i, p: intact(p), budget=20, alpha=0.9)
    assert len(undamaged.trials) == 1 and undamaged.stopped_by == "alpha"


def test_the_search_respects_its_budget_and_survives_failed_trials():
    elites, _ = repertoire(batches=10)
    res = search_repertoire(elites, AXES, lambda i, p: float("nan"), budget=5)
    assert len(res.trials) == 5 and res.stopped_by == "budget" and all(f == -np.inf for _, f in res.trials)
    with pytest.raises(ValueError, match="empty"):
        search_repertoire([], AXES, lambda i, p: 0.0)
    one = [Elite(np.zeros(2), (0.5, 0.5), 1.0, (4, 4))]
    assert search_repertoire(one, AXES, lambda i, p: 0.5, budget=20).trials == [(0, 0.5)]


def test_the_gaming_guard_scores_a_robot_that_does_not_move_as_not_walking():
    assert guarded_fitness(308.0, frames_progress=0.02, standing_progress=0.05) == 0.0  # stamping in place, odometry fooled
    assert guarded_fitness(120.0, frames_progress=0.9, standing_progress=0.05) == 120.0
    assert guarded_fitness(-5.0, frames_progress=0.9, standing_progress=0.05) == -5.0
    assert guarded_fitness(-1000.0, frames_progress=0.0, standing_progress=0.05) == -1000.0  # a fall stays a fall


def test_axes_bin_and_refuse_nonsense():
    ax = Axis("v", -0.1, 0.3, 4)
    assert [ax.bin(v) for v in (-1.0, -0.1, 0.0, 0.2999, 0.3, 5.0)] == [0, 0, 1, 3, 3, 3]
    with pytest.raises(ValueError, match="high > low"):
        Axis("v", 1.0, 1.0, 3)


def test_the_search_starts_from_the_prior_measured_as_a_trial_measures():
    """An elite's prior (its fitness as the robot's own odometry reads it) leads the search, not the
    archive's true fitness: prior and trials must compare like with like."""
    elites = [Elite(np.zeros(2), (0.1, 0.1), 10.0, (0, 0), prior=2.0), Elite(np.ones(2), (0.9, 0.9), 5.0, (7, 7), prior=6.0)]
    res = search_repertoire(elites, AXES, lambda i, p: [2.0, 6.0][i], budget=5)
    assert res.trials[0] == (1, 6.0) and res.stopped_by == "alpha" and res.chosen == 1
    assert elites[0].expected == 2.0 and Elite(np.zeros(2), (0, 0), 3.0, (0, 0)).expected == 3.0


def test_an_elite_replaces_the_incumbent_gait_only_if_its_trial_beats_it():
    elites, _ = repertoire(batches=10)
    res = search_repertoire(elites, AXES, lambda i, p: damaged(p), budget=6, incumbent=100.0)
    assert res.chosen is None and len(res.trials) >= 1
    res = search_repertoire(elites, AXES, lambda i, p: damaged(p), budget=6, incumbent=-100.0)
    assert res.chosen == max(res.trials, key=lambda t: t[1])[0]


def test_the_stop_rule_does_not_depend_on_where_zero_is():
    """Falls give negative fitness: a landscape shifted below zero must stop as early as the original."""
    elites, _ = repertoire()
    base = search_repertoire(elites, AXES, lambda i, p: intact(p), budget=20)
    shifted_elites = [Elite(e.params, e.descriptor, e.fitness - 20.0, e.cell) for e in elites]
    shifted = search_repertoire(shifted_elites, AXES, lambda i, p: intact(p) - 20.0, budget=20)
    assert len(base.trials) == len(shifted.trials) == 1 and shifted.stopped_by == "alpha"


def test_no_walking_trial_means_no_switch_and_bad_settings_are_refused():
    elites, _ = repertoire(batches=5)
    assert search_repertoire(elites, AXES, lambda i, p: float("-inf"), budget=3).chosen is None
    with pytest.raises(ValueError, match="budget"):
        search_repertoire(elites, AXES, lambda i, p: 0.0, budget=0)
    with pytest.raises(ValueError, match="scale"):
        search_repertoire(elites, AXES, lambda i, p: 0.0, scale=-1.0)
    # a rollout whose descriptor is not finite (a diverged simulation) does not enter the archive
    got, _ = build_repertoire(lambda b: [(5.0, (float("nan"), 0.5)) for _ in b] if len(b) > 1 else [(5.0, (0.5, 0.5))],
                              [np.zeros(2)], vary, AXES, batches=2, batch_size=3, rng=np.random.default_rng(0))
    assert len(got) == 1
