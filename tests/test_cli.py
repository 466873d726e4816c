"""The command line: help, version, plugins, describe; start-up stays light."""

from __future__ import annotations

import subprocess
from pathlib import Path
import sys

import egoframe
from egoframe.cli import main
from tests.conftest import run_cli


def test_version_and_help(capsys):
    res = run_cli("--version")
    assert res.returncode == 0 and res.stdout.strip() == f"egoframe {egoframe.__version__}"
    res = run_cli("--help")
    assert res.returncode == 0
    for word in ("run", "validate", "plugins", "describe", "render", "EGOFRAME_STRICT_PLUGINS"):
        assert word in res.stdout


def test_help_and_plugins_import_neither_torch_nor_dartpy():
    code = (
        "import sys\nfrom egoframe.cli import main\n"
        "for args in (['--help'], ['plugins'], ['describe', 'task', 'forward']):\n"
        "    try:\n        main(args)\n    except SystemExit:\n        pass\n"
        "print('HEAVY', sorted(m for m in ('torch', 'dartpy', 'ray') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "HEAVY []" in out


def test_plugins_kind_filter_and_unknown_kind(capsys):
    assert main(["plugins", "--kind", "task"]) == 0
    out = capsys.readouterr().out
    assert "forward" in out and "grass" not in out
    assert main(["plugins", "--kind", "textur"]) == 2
    assert "did you mean 'texture'?" in capsys.readouterr().err


def test_describe_generated_from_the_config_class(capsys):
    assert main(["describe", "task", "forward"]) == 0
    out = capsys.readouterr().out
    assert "configuration (" in out and "=" in out
    assert main(["describe", "texture", "gras"]) == 2
    assert "did you mean 'grass'?" in capsys.readouterr().err


def test_validate_every_shipped_scenario(capsys):
    from pathlib import Path

    scenarios = sorted(str(p) for p in (Path(__file__).parent.parent / "scenarios").glob("*.yaml"))
    assert main(["validate", *scenarios]) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert out.count(": ok") == len(scenarios)


def test_render_writes_a_video_and_a_strip_per_texture(tmp_path):
    from pathlib import Path

    smoke = Path(__file__).parent.parent / "scenarios" / "smoke.yaml"
    res = run_cli("render", str(smoke), "--steps", "3", "--out", str(tmp_path), "--set", "textures=[{plugin: grids, size: 256}]")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "grids_strip.png").stat().st_size > 0
    assert any(tmp_path.glob("grids_view.*"))
    res = run_cli("render", str(smoke), "--steps", "3", "--out", str(tmp_path), "--gait", str(tmp_path / "nope.json"))
    assert res.returncode == 2 and "file not found" in res.stderr


def test_a_file_where_a_folder_belongs_is_one_line_not_a_traceback(tmp_path, capsys):

    blocker = tmp_path / "afile"
    blocker.write_text("x")
    smoke = str(Path(__file__).resolve().parent.parent / "scenarios" / "smoke.yaml")
    assert main(["run", smoke, "--out", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("egoframe: error:") and "afile" in err and "Not a directory" in err and "Traceback" not in err
    assert blocker.read_text() == "x"


def test_runs_given_a_file_and_report_given_an_unparsable_scenario_say_what_is_wrong(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["runs", str(afile)]) == 2
    assert "a file, not a runs folder" in capsys.readouterr().err
    run = tmp_path / "smoke" / "r1"
    run.mkdir(parents=True)
    (run / "scenario.yaml").write_text("name: [unclosed\n")
    assert main(["report", str(run)]) == 2
    err = capsys.readouterr().err
    assert "scenario.yaml:2: YAML syntax error" in err and "Traceback" not in err


def test_only_path_errors_inside_the_folders_given_are_the_users():
    import argparse

    from egoframe.cli import _user_path

    args = argparse.Namespace(out="/tmp/somewhere/runs")
    assert _user_path(IsADirectoryError(21, "Is a directory", "/"), args) is None  # a parent of --out: not the user's
    assert _user_path(IsADirectoryError(21, "Is a directory", "/elsewhere/x"), args) is None
    err = IsADirectoryError(21, "Is a directory", "/tmp/somewhere/runs/a/report.md.x.tmp-1", None, "/tmp/somewhere/runs/a/report.md")
    assert _user_path(err, args) == "/tmp/somewhere/runs/a/report.md"  # a rename: its target
    assert _user_path(FileExistsError(17, "File exists", "/tmp/x"), argparse.Namespace()) is None  # a command without folders
