"""``egoframe validate`` refuses what ``run`` refuses before any stage: the registered stages must
form a pipeline (no stage name claimed twice, every input a registered stage, no cycle).

The stages come from a real (metadata-only) distribution in tmp_path, found through its entry
point as an installed plugin is.
"""

from __future__ import annotations

import importlib
import sys

import pytest

from egoframe.errors import ConfigError
from egoframe.pipeline import stage_table
from egoframe.registry import Registry
from tests.conftest import REPO, cli_env, run_cli
from tests.plugin_dists import make_distribution

PLUGIN_PY = '''
    import egoframe
    from egoframe.stage_def import StageDef


    @egoframe.hookimpl
    def egoframe_stages():
        return {stages}
'''

STAGE_PY = '''
    def run(ctx):
        (ctx.out / "done.txt").write_text("done")
'''

GRAPHS = {
    "unknown_input": ('[StageDef("rows", "{pkg}.stage:run", inputs=("colect",), doc="rows")]',
                      "takes input 'colect', which no installed plugin registers as a stage"),
    "duplicate": ('[StageDef("train", "{pkg}.stage:run", inputs=("collect",), doc="a second train")]',
                  "stage 'train' is registered more than once"),
    "cycle": ('[StageDef("rowsa", "{pkg}.stage:run", inputs=("rowsb",), doc="a"), '
              'StageDef("rowsb", "{pkg}.stage:run", inputs=("rowsa",), doc="b")]',
              "the inputs of stages rowsa → rowsb → rowsa form a cycle"),
    "healthy": ('[StageDef("rows", "{pkg}.stage:run", inputs=("collect",), doc="rows")]', None),
}


@pytest.fixture
def stage_site(tmp_path, monkeypatch, request):
    graph = request.param
    pkg = f"egoframe_graph_{tmp_path.name.replace('-', '_')}"
    stages, wanted = GRAPHS[graph]
    site = make_distribution(tmp_path / "site", pkg, {"plugin.py": PLUGIN_PY.replace("{stages}", stages), "stage.py": STAGE_PY})
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()
    yield site, pkg, wanted
    for mod in [m for m in sys.modules if m == pkg or m.startswith(pkg + ".")]:
        del sys.modules[mod]


@pytest.mark.parametrize("stage_site", list(GRAPHS), indirect=True)
def test_validate_runs_the_stage_graph_checks_of_run(stage_site, tmp_path):
    site, pkg, wanted = stage_site
    smoke = str(REPO / "scenarios" / "smoke.yaml")
    res = run_cli("validate", smoke, env=cli_env(site))
    assert "Traceback" not in res.stderr
    if wanted is None:
        assert res.returncode == 0 and "smoke.yaml: ok" in res.stdout, res.stderr
        return
    with pytest.raises(ConfigError) as err:  # what the pipeline (run) refuses with
        stage_table(Registry.from_entry_points())
    assert wanted in str(err.value)
    assert res.returncode == 2 and "ok" not in res.stdout
    (line,) = res.stderr.splitlines()
    assert line == f"egoframe: error: {smoke}: the pipeline refuses to run it: {err.value}"
    # and run refuses with the same words, before any stage
    res = run_cli("run", smoke, "--out", str(tmp_path / "runs"), env=cli_env(site))
    assert res.returncode == 2 and str(err.value) in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "runs" / "smoke").exists()
