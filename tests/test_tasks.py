"""Built-in tasks through the Task contract suite, plus the exact equations (4)-(11)."""

from __future__ import annotations

import numpy as np
import pytest

from egoframe.errors import ConfigError
from egoframe.interfaces import TaskState
from egoframe.registry import Registry
from egoframe.testing.task import check_task
from egoframe_tasks.tasks import Forward

NAMES = ("forward", "backward", "turn_left", "turn_right")


@pytest.fixture(scope="module")
def registry():
    import egoframe_tasks.plugin

    reg = Registry()
    reg.register_module(egoframe_tasks.plugin, "tasks", "egoframe")
    return reg


@pytest.mark.parametrize("name", NAMES)
def test_contract(registry, name):
    check_task(lambda: registry.build("task", name), expect=name)


def test_rewards_are_equations_4_to_7(registry):
    m = np.array([[0.03, 0.05, 0.0, 0.0, 0.0, 0.2], [-0.02, -0.04, 0.0, 0.0, 0.0, -0.1]])
    st = TaskState(0.0, 0.0, 1.0)
    dx, dy, dyaw = m[:, 0], m[:, 1], m[:, 5]
    np.testing.assert_allclose(registry.build("task", "forward").reward(m, st), 2 * dy - np.abs(dx))
    np.testing.assert_allclose(registry.build("task", "backward").reward(m, st), -2 * dy - np.abs(dx))
    np.testing.assert_allclose(registry.build("task", "turn_left").reward(m, st), dyaw)
    np.testing.assert_allclose(registry.build("task", "turn_right").reward(m, st), -dyaw)


def test_scores_are_equations_8_to_11(registry):
    x, y, yaw = 0.3, 1.2, -0.4
    assert registry.build("task", "forward").score(x, y, yaw) == pytest.approx(10 * y - 10 * abs(yaw))
    assert registry.build("task", "turn_left").score(x, y, yaw) == pytest.approx(10 + 10 * yaw)
    assert registry.build("task", "turn_right").score(x, y, yaw) == pytest.approx(10 - 10 * yaw)
    assert registry.build("task", "backward").score(x, y, yaw) == pytest.approx(-10 * y - 10 * abs(yaw))
    t = registry.build("task", "forward", {"a": 2.0, "b": 0.5})
    assert t.score(x, y, yaw) == pytest.approx(2 * y - 0.5 * abs(yaw))


def test_heading_weight_uses_the_integrated_state(registry):
    t = registry.build("task", "forward", {"heading_weight": 1.0})
    m = np.zeros((2, 6))
    m[:, 5] = [-0.1, 0.1]
    r = t.reward(m, TaskState(yaw=0.1))  # the step that brings the predicted heading back to 0 wins
    assert r[0] > r[1]
    assert registry.build("task", "forward").reward(m, TaskState(yaw=0.1))[0] == 0.0


def test_bad_shape_and_bad_config(registry):
    with pytest.raises(ValueError, match=r"\(N, 6\)"):
        registry.build("task", "forward").reward(np.zeros(6), TaskState())
    with pytest.raises(ConfigError):
        registry.build("task", "forward", {"progress_weigth": 1.0})


class _Wrong(Forward):  # rewards walking backwards
    def reward(self, motion, state):
        return -super().reward(motion, state)


def test_contract_catches_a_wrong_task():
    with pytest.raises(AssertionError, match="increase"):
        check_task(_Wrong, expect="forward")
