"""The CLI's own promises (issue 8, part 5), end to end with real processes and pipes.

- one exception root: every redres_cli error is a redres_core RedresError and `main`
  ends it with the error's own exit code (:class:`redres_core.errors.ExitCode`), the table
  documented in the README's "Exit codes" section;
- a reader that closes stdout early (`redres analyze BAG | head -n 1`, `redres sim ...
  --json | head -c 10`, `redres param list ... | head -n 1`): no traceback; the command
  finishes its work (bag, analysis folder) and exits with its own code. Deterministically
  with a pipe whose read end is closed before the command starts (its first write meets
  EPIPE), and through a real shell pipeline into `head`;
- `redres bag info` advises `redres bag repair` only for a bag that repair then fixes.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import pytest

from redres_cli import cli
from redres_cli.errors import RedresToolsError
from redres_core.errors import ConfigError, ExitCode, RedresError

REPO = Path(__file__).resolve().parents[2]
LINEAR = REPO / "config" / "linear.yaml"
REDRES = str(Path(sys.executable).parent / "redres")
#: generous bounds of a whole command on a loaded machine (deadlines, not speed targets)
CMD_TIMEOUT_S = 300
#: what a Python error escaping to the interpreter leaves on stderr
NOISE = ("Traceback", "BrokenPipeError", "Exception ignored", "Errno 32")


def _short_sim(out: Path) -> list[str]:
    return [REDRES, "sim", str(LINEAR), "-p", "duration:=0.3", "--out", str(out)]


def _closed_stdout(cmd: Sequence[str], env: dict[str, str] | None = None
                   ) -> subprocess.CompletedProcess[str]:
    """Run ``cmd`` with stdout a pipe whose reader is gone already (every write: EPIPE)."""
    r, w = os.pipe()
    os.close(r)
    try:
        return subprocess.run(list(cmd), stdout=w, stderr=subprocess.PIPE, text=True,
                              env=env, timeout=CMD_TIMEOUT_S, stdin=subprocess.DEVNULL)
    finally:
        os.close(w)


def _closed_stderr(cmd: Sequence[str]) -> subprocess.CompletedProcess[str]:
    r, w = os.pipe()
    os.close(r)
    try:
        return subprocess.run(list(cmd), stdout=subprocess.PIPE, stderr=w, text=True,
                              timeout=CMD_TIMEOUT_S, stdin=subprocess.DEVNULL)
    finally:
        os.close(w)


def _into_head(cmd: Sequence[str], head: str, env: dict[str, str] | None = None
               ) -> subprocess.CompletedProcess[str]:
    """``cmd | head <head>`` in bash with pipefail; stdout is head's."""
    line = " ".join(_quote(a) for a in cmd) + f" | head {head}"
    return subprocess.run(["bash", "-o", "pipefail", "-c", line], capture_output=True,
                          text=True, env=env, timeout=CMD_TIMEOUT_S,
                          stdin=subprocess.DEVNULL)


def _quote(arg: str) -> str:
    import shlex

    return shlex.quote(arg)


def _quiet(r: subprocess.CompletedProcess[str]) -> None:
    for word in NOISE:
        assert word not in r.stderr, r.stderr


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("promises") / "bag"
    r = subprocess.run(_short_sim(out) + ["--json"], capture_output=True, text=True,
                       timeout=CMD_TIMEOUT_S)
    assert r.returncode == 0, r.stderr
    return out


# --- one exception root, one exit-code table -----------------------------------------
def test_tools_errors_are_redres_errors() -> None:
    from redres_analysis.study import GridError
    from redres_bag import BagFormatError
    from redres_cli.cmd_paramcli import ParamCliError, ParamInputError
    from redres_cli.launcher import LaunchError

    for cls in (RedresToolsError, BagFormatError, LaunchError, GridError, ParamCliError,
                ParamInputError, cli.UsageError):
        assert issubclass(cls, RedresError), cls


def _main_raising(monkeypatch: pytest.MonkeyPatch, exc: BaseException) -> int:
    """``redres boom`` whose command raises ``exc``; the exit code of :func:`cli.main`."""
    def boom(args: argparse.Namespace) -> int:
        raise exc

    def parser() -> argparse.ArgumentParser:
        p = argparse.ArgumentParser(prog="redres")
        sub = p.add_subparsers(dest="command", required=True)
        sub.add_parser("boom").set_defaults(func=boom)
        return p

    monkeypatch.setattr(cli, "build_parser", parser)
    return cli.main(["boom"])


@pytest.mark.parametrize(("make", "code"), [
    (lambda: ConfigError("k: not a number", name="k"), ExitCode.USAGE),
    (lambda: RedresToolsError("bad --out"), ExitCode.USAGE),
    (lambda: cli.UsageError("bad --set-at"), ExitCode.USAGE),
    (lambda: __import__("redres_bag", fromlist=["x"]).BagFormatError("b", "x"),
     ExitCode.USAGE),
    (lambda: __import__("redres_cli.launcher", fromlist=["x"]).LaunchError(
        "redres_sim died", int(ExitCode.FAILURE)), ExitCode.FAILURE),
    (lambda: __import__("redres_cli.cmd_paramcli", fromlist=["x"]).ParamCliError(
        "no answer from /n/get_parameters"), ExitCode.FAILURE),
    (lambda: __import__("redres_cli.launcher", fromlist=["x"]).LaunchError(
        "interrupted", int(ExitCode.INTERRUPTED)), ExitCode.INTERRUPTED),
    (lambda: KeyboardInterrupt(), ExitCode.INTERRUPTED),
])
def test_main_ends_each_error_with_its_own_code(monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str],
                                                make: object, code: ExitCode) -> None:
    exc = make()  # type: ignore[operator]
    assert _main_raising(monkeypatch, exc) == int(code)
    err = capsys.readouterr().err
    assert err.startswith("redres boom: ") and err.count("\n") == 1, err


def test_an_error_carrying_another_table_code_keeps_it(monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    class Untrue(RedresToolsError):
        exit_code = ExitCode.UNTRUE

    assert _main_raising(monkeypatch, Untrue("foreign data")) == ExitCode.UNTRUE == 4
    assert "foreign data" in capsys.readouterr().err


def test_my_modules_define_no_exit_code_of_their_own() -> None:
    """Every EXIT_* name left in these modules is a member of the one table."""
    import importlib

    for name in ("cli", "cmd_paramcli", "cmd_repair", "cmd_play", "cmd_animate",
                 "cmd_study", "errors", "stdio"):
        module = importlib.import_module(f"redres_cli.{name}")
        for attr, value in vars(module).items():
            if attr.startswith("EXIT_"):
                assert isinstance(value, ExitCode), (name, attr, value)


def test_readme_documents_the_table() -> None:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    match = re.search(r"^## Exit codes\n(.*?)(?=^## |\Z)", text, re.M | re.S)
    assert match, "README has no 'Exit codes' section"
    section = match.group(1)
    for member in ExitCode:
        assert re.search(rf"^\| `{int(member)}` \|", section, re.M), (member, section)
    assert "head" in section  # what a closed stdout does


# --- a reader that goes away -----------------------------------------------------------
def test_sim_json_into_a_closed_pipe(tmp_path: Path) -> None:
    out = tmp_path / "bag"
    r = _closed_stdout(_short_sim(out) + ["--json"])
    _quiet(r)
    assert r.returncode == ExitCode.OK, r.stderr     # its own code: the run is ok
    info = subprocess.run([REDRES, "bag", "info", str(out)], capture_output=True,
                          text=True, timeout=CMD_TIMEOUT_S)
    assert info.returncode == 0 and "complete: yes" in info.stdout, info.stderr


def test_sim_json_into_head_c_10(tmp_path: Path) -> None:
    full = subprocess.run(_short_sim(tmp_path / "a") + ["--json"], capture_output=True,
                          text=True, timeout=CMD_TIMEOUT_S)
    assert full.returncode == 0, full.stderr
    r = _into_head(_short_sim(tmp_path / "b") + ["--json"], "-c 10")
    _quiet(r)
    assert r.returncode == 0, r.stderr
    assert r.stdout == full.stdout[:10]


def test_a_diverging_run_keeps_its_code_into_a_closed_pipe(tmp_path: Path) -> None:
    """The verdict's exit code survives a reader that left (not masked by the pipe)."""
    cmd = [REDRES, "sim", str(LINEAR), "-p", "duration:=0.3", "-p", "k:=20", "-p",
           "pinv:=literal", "--no-bag", "--json"]   # the literal J# at k = 20: diverges
    ref = subprocess.run(cmd, capture_output=True, text=True, timeout=CMD_TIMEOUT_S)
    assert ref.returncode == ExitCode.DIVERGED, ref.stderr
    r = _closed_stdout(cmd)
    _quiet(r)
    assert r.returncode == ref.returncode, (ref.returncode, r.returncode, r.stderr)


def test_analyze_into_a_closed_pipe_and_into_head(bag: Path, tmp_path: Path) -> None:
    r = _closed_stdout([REDRES, "analyze", str(bag), "--no-plots", "--out",
                        str(tmp_path / "a")])
    _quiet(r)
    assert r.returncode == ExitCode.OK, r.stderr
    assert (tmp_path / "a" / "metrics.json").is_file()  # the work is done all the same
    h = _into_head([REDRES, "analyze", str(bag), "--no-plots", "--out",
                    str(tmp_path / "b")], "-n 1")
    _quiet(h)
    assert h.returncode == 0, h.stderr
    assert h.stdout.startswith("## redres analyze: ") and h.stdout.count("\n") == 1


@pytest.mark.parametrize("argv", [["bag", "info", "{bag}"], ["--help"], ["sim", "--help"]])
def test_other_commands_into_a_closed_pipe(bag: Path, argv: list[str]) -> None:
    r = _closed_stdout([REDRES, *(a.format(bag=bag) for a in argv)])
    _quiet(r)
    assert r.returncode == 0, r.stderr


def test_error_line_into_a_closed_stderr(tmp_path: Path) -> None:
    """Bad input with stderr closed: still exit 2 (a traceback would end with 1)."""
    r = _closed_stderr([REDRES, "sim", str(tmp_path / "nope.yaml")])
    assert r.returncode == ExitCode.USAGE


def test_param_list_into_a_closed_pipe_and_into_head(tmp_path: Path) -> None:
    from rosutil import Procs, domain, python_child, ros_env, wait_until
    from test_paramcli import STUB

    with domain() as dom, Procs(tmp_path / "logs") as procs:
        env = ros_env(dom)
        child = procs.start("stub", python_child(STUB), env)
        wait_until(lambda: "up" in child.stdout() or child.poll() is not None, 60, "stub")
        assert child.poll() is None, child.logs()
        cmd = [REDRES, "param", "list", "/redres_stub", "--timeout", "60"]
        r = _closed_stdout(cmd, env)
        _quiet(r)
        assert r.returncode == ExitCode.OK, r.stderr
        h = _into_head(cmd, "-n 1", env)
        _quiet(h)
        assert h.returncode == 0, h.stderr
        assert h.stdout == "  dt\n", h.stdout
        assert child.poll() is None, child.logs()


# --- redres bag info advises only a repair that works -------------------------------------
def _bag_dir(root: Path, storage: str, file_name: str, content: bytes) -> Path:
    bag = root / f"{storage}_bag"
    bag.mkdir()
    (bag / file_name).write_bytes(content)
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 9\n"
        f"  storage_identifier: {storage}\n  relative_file_paths: [{file_name}]\n"
        "  message_count: 3\n", encoding="utf-8")
    return bag


def _bag_cmd(verb: str, bag: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([REDRES, "bag", verb, str(bag)], capture_output=True, text=True,
                          timeout=CMD_TIMEOUT_S)


@pytest.mark.parametrize(("storage", "file_name", "content", "why"), [
    ("sqlite3", "sqlite3_bag_0.db3", b"SQLite format 3\x00" + bytes(100), "sqlite3"),
    ("mcap", "mcap_bag_0.mcap", b"hello, not an MCAP file\n" * 4, "not an MCAP file"),
    ("mcap", "mcap_bag_0.mcap", b"hi", "not an MCAP file"),
])
def test_bag_info_does_not_advise_a_repair_that_fails(tmp_path: Path, storage: str,
                                                      file_name: str, content: bytes,
                                                      why: str) -> None:
    bag = _bag_dir(tmp_path, storage, file_name, content)
    info = _bag_cmd("info", bag)
    assert info.returncode == ExitCode.USAGE, info.stderr
    assert why in info.stderr and info.stderr.count("\n") == 1, info.stderr
    assert "run 'redres bag repair" not in info.stderr, info.stderr
    repair = _bag_cmd("repair", bag)  # and indeed repair cannot help
    assert repair.returncode == ExitCode.USAGE, repair.stdout


@pytest.mark.parametrize("damage", ["truncated", "no metadata.yaml"])
def test_bag_info_advises_the_repair_that_fixes_it(bag: Path, tmp_path: Path,
                                                   damage: str) -> None:
    import shutil

    cut = tmp_path / "cut"
    shutil.copytree(bag, cut)
    if damage == "truncated":
        (mcap,) = cut.glob("*.mcap")
        data = mcap.read_bytes()
        mcap.write_bytes(data[:len(data) * 2 // 3])
    else:
        (cut / "metadata.yaml").unlink()
    info = _bag_cmd("info", cut)
    assert info.returncode == ExitCode.USAGE, info.stderr
    assert f"run 'redres bag repair {cut}'" in info.stderr, info.stderr
    repair = _bag_cmd("repair", cut)
    assert repair.returncode == 0, repair.stderr
    again = _bag_cmd("info", cut)
    assert again.returncode == 0, again.stderr
