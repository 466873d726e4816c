"""The ``local`` and ``ray`` executors through the Executor contract suite."""

from __future__ import annotations

import pytest

from egoframe.testing.executor import check_executor
from egoframe_local.config import LocalConfig
from egoframe_local.executor import LocalExecutor


def test_local_inline_one_worker(tmp_path):
    # workers=1 runs inline: a dying job would end this process, so that check is skipped
    check_executor(lambda: LocalExecutor(LocalConfig(workers=1, retries=2)), tmp_path, kill_workers=False)


def test_local_pool_one_worker(tmp_path):
    check_executor(lambda: LocalExecutor(LocalConfig(workers=1, retries=2, inline=False)), tmp_path)


def test_local_pool_two_workers(tmp_path):
    check_executor(lambda: LocalExecutor(LocalConfig(workers=2, retries=2)), tmp_path)


def test_local_defaults_to_cpu_count():
    import os

    assert LocalExecutor(LocalConfig()).workers == os.cpu_count()


def test_local_retries_zero_fails_fast(tmp_path):
    from egoframe.interfaces import Job
    from egoframe.testing.executor import flaky_job

    ex = LocalExecutor(LocalConfig(workers=1, retries=0))
    with pytest.raises(RuntimeError, match="flaky-x failed after 1 attempt"):
        ex.map([Job(flaky_job, (str(tmp_path), "x", 1, 5), key="flaky-x")])


@pytest.mark.ray
def test_ray_local_cluster(tmp_path):
    pytest.importorskip("ray")
    from egoframe_ray.config import RayConfig
    from egoframe_ray.executor import RayExecutor

    check_executor(lambda: RayExecutor(RayConfig(num_cpus=2, retries=2)), tmp_path)
