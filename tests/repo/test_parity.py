"""Parity with a full ROS install: the launch file, executables and scenarios found where a
sourced workspace puts them (the real colcon build is tests/repo/test_colcon_build.py).

The launch wheel does not exist for this set-up, so the launch file is read as source: it
must parse, start exactly the node executables the packages install, with a params file
that exists, and shut the launch down when the plant exits.
"""

from __future__ import annotations

import ast
import re
import stat
import sys
from pathlib import Path

import pytest

from redres_cli import installed
from redres_cli.launcher import node_executable
from redres_core.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
SRC = REPO / "ros_ws" / "src"
LAUNCH_FILE = SRC / "redres_cli" / "launch" / "redres.launch.py"


def _console_scripts(pkg: str) -> set[str]:
    text = (SRC / pkg / "setup.py").read_text(encoding="utf-8")
    return set(re.findall(r"'([A-Za-z_]+) = [a-z_.]+:main'", text))


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, "id", getattr(n.func, "attr", None)) == name]


def test_launch_file_names_existing_executables_and_params():
    tree = ast.parse(LAUNCH_FILE.read_text(encoding="utf-8"))
    # the three nodes: Node(package=pkg, executable=pkg) over a literal tuple of packages
    loops = [n for n in ast.walk(tree) if isinstance(n, ast.comprehension)]
    pkgs = {elt.value for loop in loops for elt in getattr(loop.iter, "elts", [])}
    assert pkgs == {"redres_traj", "redres_controller", "redres_sim"}, pkgs
    for pkg in pkgs:
        assert pkg in _console_scripts(pkg), f"{pkg} installs no executable {pkg}"
    (node,) = _calls(tree, "Node")
    kw = {k.arg: k.value for k in node.keywords}
    assert {"package", "executable", "parameters"} <= set(kw), kw
    # the recorder, by its installed executable
    (proc,) = _calls(tree, "ExecuteProcess")
    cmd = next(k.value for k in proc.keywords if k.arg == "cmd")
    assert cmd.elts[0].value in _console_scripts("redres_recorder")
    # the default scenario is a file of config/ (installed to share/redres_cli/config)
    defaults = [c for c in _calls(tree, "DeclareLaunchArgument")
                if c.args and c.args[0].value == "scenario"]
    (decl,) = defaults
    join = next(k.value for k in decl.keywords if k.arg == "default_value")
    parts = [a.value for a in join.args if isinstance(a, ast.Constant)]
    assert parts[0] == "config" and (REPO / "config" / parts[1]).is_file(), parts
    # shutdown when the plant exits
    handler = _calls(tree, "OnProcessExit")
    assert handler and _calls(tree, "Shutdown"), "no shutdown on the plant's exit"
    assert 'launch/redres.launch.py' in (SRC / "redres_cli" / "setup.py").read_text()


def _fake_prefix(tmp_path: Path, pkg: str, exe: str) -> Path:
    prefix = tmp_path / "install" / pkg
    (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages" / pkg).write_text("")
    (prefix / "lib" / pkg).mkdir(parents=True)
    script = prefix / "lib" / pkg / exe
    script.write_text("#!/bin/sh\n")
    script.chmod(script.stat().st_mode | stat.S_IEXEC)
    return prefix


def test_executable_from_the_ament_index_first(tmp_path, monkeypatch):
    prefix = _fake_prefix(tmp_path, "redres_sim", "redres_sim")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    assert node_executable("redres_sim") == str(prefix / "lib" / "redres_sim" / "redres_sim")
    monkeypatch.delenv("AMENT_PREFIX_PATH")
    # no index: the venv's console script
    assert Path(node_executable("redres_sim")).parent == Path(sys.executable).parent


def test_scenarios_by_name_from_anywhere(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    found = installed.resolve_scenario("circular")
    assert found.read_text() == (REPO / "config" / "circular.yaml").read_text()
    assert installed.resolve_scenario("hold.yaml").name == "hold.yaml"
    # a share/ of an installed prefix wins over the source tree
    prefix = _fake_prefix(tmp_path, "redres_cli", "redres")
    (prefix / "share" / "redres_cli" / "config").mkdir(parents=True)
    (prefix / "share" / "redres_cli" / "config" / "mine.yaml").write_text("/**: {}\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    assert installed.resolve_scenario("mine") == \
        prefix / "share" / "redres_cli" / "config" / "mine.yaml"
    with pytest.raises(ConfigError, match="scenario 'nosuch' not found"):
        installed.resolve_scenario("nosuch")
    with pytest.raises(ConfigError, match="not found"):
        installed.resolve_scenario("sub/linear.yaml")
