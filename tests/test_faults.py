"""Faults: errors inside jobs keep their type, plugins that hang or exit at import are
isolated, refused checkpoints never advise ``weights_only=False``, a closed stdout pipe ends
a command quietly."""

from __future__ import annotations

import errno
import logging
import os
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import attrs
import pytest

from egoframe.errors import ArtifactError, ConfigError
from egoframe.interfaces import Job
from egoframe.testing.executor import attempts_made, check_executor, flaky_job
from egoframe_local.config import LocalConfig
from egoframe_local.executor import LocalExecutor
from tests.conftest import REPO, cli_env, run_cli

SMOKE = REPO / "scenarios" / "smoke.yaml"


# ---------------------------------------------------------------- job code (importable by workers)
@attrs.frozen
class ExplodingConfig:
    gravity: float = 9.81


class ExplodingSimulator:
    """A simulator whose constructor rejects its configuration, as a plugin's would."""

    def __init__(self, config: ExplodingConfig):
        if config.gravity > 0:
            raise ConfigError("simulator 'exploding' configuration: gravity: must be < 0, got 9.81")
        self.config = config


def build_in_worker(spec, marker_dir: str) -> str:
    """A shard-like job: records its attempt, then builds the component of ``spec``."""
    d = Path(marker_dir)
    (d / f"build.attempt{len(list(d.glob('build.attempt*')))}").write_text(str(os.getpid()))
    spec.build()
    return "built"


class CarriesALock(ValueError):
    """Cannot be pickled at all (a lock in its attributes)."""

    def __init__(self, message: str):
        super().__init__(message)
        self.lock = threading.Lock()


def raise_carries_a_lock(message: str) -> None:
    raise CarriesALock(message)


def disk_full_job(marker_dir: str) -> None:
    d = Path(marker_dir)
    (d / f"full.attempt{len(list(d.glob('full.attempt*')))}").write_text("")
    raise OSError(errno.ENOSPC, "No space left on device", str(d / "shard.npz"))


def _exploding_spec():
    from egoframe.world import BuiltSpec

    return BuiltSpec("simulator", "exploding", "exploding", f"{__name__}:ExplodingSimulator", ExplodingConfig())


# ---------------------------------------------------------------- 1. errors inside jobs
def test_executor_contract_local_inline_and_pool(tmp_path):
    """The contract (deterministic errors not retried and typed, infrastructure errors and
    dead workers retried and logged) holds for the local executor, inline and pooled."""
    check_executor(lambda: LocalExecutor(LocalConfig(workers=1, retries=2)), tmp_path / "inline", kill_workers=False)
    check_executor(lambda: LocalExecutor(LocalConfig(workers=2, retries=2)), tmp_path / "pool")


@pytest.mark.ray
def test_executor_contract_ray(tmp_path):
    pytest.importorskip("ray")
    from egoframe_ray.config import RayConfig
    from egoframe_ray.executor import RayExecutor

    check_executor(lambda: RayExecutor(RayConfig(num_cpus=1, retries=2)), tmp_path)


def test_config_error_in_a_worker_is_raised_once_as_config_error_naming_job_and_component(tmp_path):
    """A ConfigError raised while a pool worker builds a component (the component is only
    reachable through the job's arguments, ``Job.plugin`` is not set) comes back as a
    ConfigError, after one attempt, naming the job and the component; the worker's
    traceback is its cause."""
    ex = LocalExecutor(LocalConfig(workers=2, retries=2, inline=False))
    try:
        with pytest.raises(ConfigError) as info:
            ex.map([Job(build_in_worker, (_exploding_spec(), str(tmp_path)), key="collect-shard-3")])
    finally:
        ex.close()
    assert str(info.value).startswith("collect-shard-3 (simulator 'exploding'): simulator 'exploding' configuration: gravity")
    assert info.value.problems == ["simulator 'exploding' configuration: gravity: must be < 0, got 9.81"]
    assert attempts_made(tmp_path, "build") == 1, "a ConfigError must not be retried"
    assert 'raise ConfigError("simulator' in str(info.value.__cause__), "the worker's traceback is kept as the cause"


def test_an_exception_that_cannot_be_pickled_keeps_its_type(tmp_path):
    ex = LocalExecutor(LocalConfig(workers=1, retries=2, inline=False))
    try:
        with pytest.raises(CarriesALock, match=r"^locked-job: no pickling this"):
            ex.map([Job(raise_carries_a_lock, ("no pickling this",), key="locked-job")])
        assert ex.last_attempts == [1]
        assert ex.map([Job(flaky_job, (str(tmp_path), "ok", 0, 5), key="next")]) == [5], "the pool still works"
    finally:
        ex.close()


def test_a_worker_config_error_ends_the_command_with_status_2_and_one_message(tmp_path, monkeypatch, capsys):
    """What the issue saw at the command line: no traceback, exit 2, the job and plugin named."""
    import egoframe.cli as cli

    def dispatch(args):
        with LocalExecutor(LocalConfig(workers=2, retries=2)) as ex:
            ex.map([Job(build_in_worker, (_exploding_spec(), str(tmp_path)), key="collect-shard-3")])
        return 0

    monkeypatch.setattr(cli, "_dispatch", dispatch)
    assert cli.main(["plugins"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("egoframe: error: collect-shard-3 (simulator 'exploding'): ") and "Traceback" not in err


def test_infrastructure_errors_are_retried_with_a_warning_then_reported(tmp_path, caplog):
    ex = LocalExecutor(LocalConfig(workers=1, retries=1))
    with caplog.at_level(logging.WARNING, logger="egoframe.executor"):
        with pytest.raises(RuntimeError, match=r"job io-job failed after 2 attempt\(s\): ConnectionError: flaky job x"):
            ex.map([Job(flaky_job, (str(tmp_path), "x", 5, 1), key="io-job")])
    warnings = [r for r in caplog.records if r.name == "egoframe.executor"]
    assert len(warnings) == 1 and "io-job: attempt 1 of 2 failed (ConnectionError" in warnings[0].getMessage()
    assert attempts_made(tmp_path, "x") == 2


def test_a_full_disk_is_not_retried_and_keeps_its_errno(tmp_path):
    """ENOSPC is an OSError that another attempt cannot cure: raised at once, errno intact
    (the pipeline's disk-full report looks for it), the job named."""
    ex = LocalExecutor(LocalConfig(workers=1, retries=2, inline=False))
    try:
        with pytest.raises(OSError) as info:
            ex.map([Job(disk_full_job, (str(tmp_path),), key="collect-shard-0")])
    finally:
        ex.close()
    assert info.value.errno == errno.ENOSPC and "collect-shard-0: No space left on device" in str(info.value)
    assert attempts_made(tmp_path, "full") == 1


# ---------------------------------------------------------------- 2. plugins that hang or exit at import
def _fault_env(plugin_site, *names, timeout="2", **extra):
    return cli_env(*(plugin_site / n for n in names), EGOFRAME_PLUGIN_TIMEOUT=timeout, **extra)


def test_plugins_listing_reports_hanging_and_exiting_plugins_as_broken(plugin_site):
    env = _fault_env(plugin_site, "good", "hang", "exit")
    res = run_cli("plugins", env=env, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "hang (egoframe-hang 0.0.1): broken: import timed out after 2 s" in res.stdout
    assert "exits (egoframe-exit 0.0.1): broken: the process exited (os._exit(3)) while importing" in res.stdout
    assert "stand_still" in res.stdout and "grass" in res.stdout  # the others are listed
    assert "about to os._exit" not in res.stdout + res.stderr  # a plugin's prints do not leak


def test_help_describe_and_validate_work_beside_hanging_and_exiting_plugins(plugin_site, tmp_path):
    env = _fault_env(plugin_site, "good", "hang", "exit")
    assert run_cli("--help", env=env, timeout=60).returncode == 0
    res = run_cli("describe", "texture", "stripes", env=env, timeout=120)
    assert res.returncode == 0 and "stripes: int = 32" in res.stdout, res.stderr
    scn = tmp_path / "stripes.yaml"
    scn.write_text(f"extends: {SMOKE}\nname: with_stripes\ntextures:\n  - {{plugin: stripes, stripes: 48}}\n")
    res = run_cli("validate", str(scn), env=env, timeout=120)
    assert res.returncode == 0 and "ok (scenario 'with_stripes'" in res.stdout, res.stderr
    # a component nobody could register: one message that says which plugins are broken and why
    res = run_cli("describe", "texture", "never", env=env, timeout=120)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "unknown texture 'never'" in res.stderr and "plugin 'hang' (egoframe-hang): import timed out after 2 s" in res.stderr
    # strict mode makes them fatal, still without stalling
    res = run_cli("plugins", env={**env, "EGOFRAME_STRICT_PLUGINS": "1"}, timeout=120)
    assert res.returncode == 2 and "exits (egoframe-exit): the process exited (os._exit(3))" in res.stderr


PROBE_SCRIPT = textwrap.dedent(
    """
    import sys
    from egoframe.registry import Registry

    reg = Registry.from_entry_points()
    assert "stripes" in reg.names("texture")
    print("imported at load:", "egoframe_stripes.plugin" in sys.modules)
    comp = reg.get("texture", "stripes")
    assert not comp.deferred and comp.factory_callable().__name__ == "StripesTexture"
    print("imported after get:", "egoframe_stripes.plugin" in sys.modules)
    """
)


def test_third_party_plugins_are_probed_in_a_subprocess_and_imported_only_when_used(plugin_site):
    env = _fault_env(plugin_site, "good", timeout="10")
    res = subprocess.run([sys.executable, "-c", PROBE_SCRIPT], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split("\n")[:2] == ["imported at load: False", "imported after get: True"]
    # EGOFRAME_PLUGIN_TIMEOUT=0: no probe, imported in this process at load (the old way)
    res = subprocess.run([sys.executable, "-c", PROBE_SCRIPT], env={**env, "EGOFRAME_PLUGIN_TIMEOUT": "0"}, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.startswith("imported at load: True"), res.stderr


def test_plugin_timeout_must_be_a_number(plugin_site):
    res = run_cli("plugins", env=_fault_env(plugin_site, "good", timeout="soon"), timeout=60)
    assert res.returncode == 2 and "EGOFRAME_PLUGIN_TIMEOUT='soon': expected a number of seconds" in res.stderr


# ---------------------------------------------------------------- 3. refused checkpoints
class RunsCode:
    """Pickles as a call of ``print``: what a checkpoint carrying code looks like."""

    def __reduce__(self):
        return (print, ("this ran while loading",))


def test_a_refused_checkpoint_says_why_and_never_suggests_weights_only_false(tmp_path):
    torch = pytest.importorskip("torch")
    from egoframe.learn.checkpoint import FORMAT, load_checkpoint, save_checkpoint

    evil = tmp_path / "model-with-code.pt"
    torch.save({"format": FORMAT, "format_version": 1, "meta": "{}", "tensors": {}, "x": RunsCode()}, evil)
    with pytest.raises(ArtifactError) as info:
        load_checkpoint(evil)
    msg = str(info.value)
    assert msg.startswith(f"{evil}: checkpoint refused: it contains code or unsupported objects")
    assert "print" in msg and msg.endswith("rerun with --force train")
    assert "weights_only" not in msg and "\x1b" not in msg and info.value.__cause__ is None

    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all" * 4)
    with pytest.raises(ArtifactError) as info:
        load_checkpoint(garbage)
    assert str(garbage) in str(info.value) and "weights_only" not in str(info.value)
    assert str(info.value).endswith("rerun with --force train")

    good = tmp_path / "good.pt"
    save_checkpoint(good, {"a": 1}, {"w": torch.zeros(2)})
    meta, tensors = load_checkpoint(good)
    assert meta == {"a": 1} and tensors["w"].shape == (2,)


# ---------------------------------------------------------------- 4. a closed pipe
@pytest.mark.parametrize("args", [("plugins",), ("describe", "texture", "grass"), ("--help",)])
def test_a_reader_that_closes_the_pipe_early_ends_the_command_quietly(args):
    proc = subprocess.Popen(
        [sys.executable, "-m", "egoframe.cli", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        env={**os.environ, "EGOFRAME_DISABLE_PLUGIN_AUTOLOAD": "1"},
    )
    proc.stdout.close()  # the reader went away before the first line (`| head` that already quit)
    err = proc.stderr.read().decode()
    proc.wait(timeout=120)
    assert err == "", err  # no BrokenPipeError traceback, no "Exception ignored" from the final flush
    assert proc.returncode in ((0, 141) if args == ("--help",) else (141,))
