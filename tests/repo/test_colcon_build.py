"""The ament_python packages of ros_ws/src build with colcon (from PyPI), ROS-style.

Copies ros_ws/src to a temporary workspace, runs `colcon build` from the venv (the
venv's python runs every setup.py), then checks, inside a bash that sourced
install/setup.bash, what `ros2 run <pkg> <exe>` relies on:

- every package of ros_ws/src (the five of docs/design.md at least) is in install/ and
  registered in the ament index,
- install/<pkg>/lib/<pkg>/<exe> exists for the four executables (setup.cfg
  [install] install_scripts) and runs with the venv's python,
- `import redres_core` works and comes from the install space, not the editable source,
- every console-script entry point loads (module imports, `main` exists) once its
  module has been written.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SRC = REPO / 'ros_ws' / 'src'
# The packages docs/design.md requires; the workspace may hold more (all are checked).
REQUIRED = {'redres_core', 'redres_bag', 'redres_analysis', 'redres_ros', 'redres_traj',
            'redres_controller', 'redres_sim', 'redres_recorder', 'redres_cli'}
PACKAGES = sorted(p.parent.name for p in SRC.glob('*/package.xml'))
EXECUTABLES = {
    'redres_traj': ('redres_traj', 'redres_traj.traj_node'),
    'redres_controller': ('redres_controller', 'redres_controller.controller_node'),
    'redres_sim': ('redres_sim', 'redres_sim.sim_node'),
    'redres_recorder': ('redres_recorder', 'redres_recorder.recorder'),
    'redres_cli': ('redres', 'redres_cli.cli'),
}
# Variables that would chain the build to another ROS/colcon workspace or Python.
_FOREIGN_ENV = ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'CMAKE_PREFIX_PATH', 'PYTHONPATH',
                'ROS_DISTRO', 'ROS_VERSION', 'ROS_PYTHON_VERSION', 'COLCON_DEFAULTS_FILE')


def _colcon() -> Path:
    exe = Path(sys.executable).parent / 'colcon'
    if not exe.exists():
        pytest.fail(f'colcon not found next to {sys.executable}; run the tests with ./test.sh')
    return exe


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp('colcon_ws')
    shutil.copytree(SRC, ws / 'src', ignore=shutil.ignore_patterns(
        '__pycache__', '*.pyc', '*.egg-info', 'build', 'install', 'log'))
    env = {k: v for k, v in os.environ.items() if k not in _FOREIGN_ENV}
    env['COLCON_HOME'] = str(ws / 'colcon_home')  # no user defaults.yaml / mixins
    env['PATH'] = os.pathsep.join([str(Path(sys.executable).parent), env.get('PATH', '')])
    env['PYTHONDONTWRITEBYTECODE'] = '1'
    cmd = [str(_colcon()), '--log-base', str(ws / 'log'), 'build',
           '--base-paths', str(ws / 'src'),
           '--build-base', str(ws / 'build'),
           '--install-base', str(ws / 'install'),
           '--event-handlers', 'console_direct+']
    proc = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, (
        f'colcon build failed ({proc.returncode})\n{proc.stdout}\n{proc.stderr}')
    return ws, env


def _in_sourced_bash(ws: Path, env: dict, script: str) -> str:
    """Run `script` in bash after sourcing install/setup.bash; return its stdout."""
    full = f'set -eo pipefail\nsource "{ws}/install/setup.bash"\nset -u\n{script}\n'
    proc = subprocess.run(['bash', '-c', full], cwd='/', env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, (
        f'bash failed ({proc.returncode}):\n{script}\n--- stdout\n{proc.stdout}'
        f'\n--- stderr\n{proc.stderr}')
    return proc.stdout


def test_workspace_has_the_design_packages():
    missing = REQUIRED - set(PACKAGES)
    assert not missing, f'ros_ws/src lacks {sorted(missing)}'
    for pkg in PACKAGES:
        for f in ('setup.py', f'resource/{pkg}', f'{pkg}/__init__.py'):
            assert (SRC / pkg / f).is_file(), f'{pkg}: {f} missing'
    for pkg in EXECUTABLES:
        assert (SRC / pkg / 'setup.cfg').is_file(), f'{pkg}: setup.cfg missing'


def test_packages_installed(workspace):
    ws, _ = workspace
    install = ws / 'install'
    assert (install / 'setup.bash').is_file()
    for pkg in PACKAGES:
        assert (install / pkg).is_dir(), f'{pkg} missing from install/'
        assert (install / pkg / 'share' / pkg / 'package.xml').is_file()
        marker = install / pkg / 'share' / 'ament_index' / 'resource_index' / 'packages' / pkg
        assert marker.is_file(), f'{pkg}: no ament index marker'
        site = install / pkg / 'lib' / f'python{sys.version_info[0]}.{sys.version_info[1]}'
        assert (site / 'site-packages' / pkg / '__init__.py').is_file(), \
            f'{pkg}: python package not installed'


def test_executables_where_ros2_run_looks(workspace):
    ws, _ = workspace
    venv_python = Path(sys.executable)
    for pkg, (exe, _) in EXECUTABLES.items():
        path = ws / 'install' / pkg / 'lib' / pkg / exe
        assert path.is_file(), f'{path} missing (setup.cfg [install] install_scripts?)'
        assert os.access(path, os.X_OK), f'{path} not executable'
        shebang = path.read_text().splitlines()[0]
        assert shebang.startswith('#!'), shebang
        # The script must run with the venv's interpreter (rclpy, pin live there).
        assert Path(shebang[2:].split()[0]).parent == venv_python.parent, shebang


def test_sourced_environment(workspace):
    ws, env = workspace
    install = ws / 'install'
    out = _in_sourced_bash(ws, env, f'''
"{sys.executable}" - <<'EOF'
import json, os
import redres_core
from ament_index_python.packages import get_package_prefix, get_packages_with_prefixes
pkgs = get_packages_with_prefixes()
print(json.dumps({{
    'core': redres_core.__file__,
    'packages': sorted(p for p in pkgs if p.startswith('redres_')),
    'prefixes': {{p: get_package_prefix(p) for p in pkgs if p.startswith('redres_')}},
}}))
EOF
''')
    info = json.loads(out.strip().splitlines()[-1])
    assert Path(info['core']).resolve().is_relative_to(install.resolve()), \
        f'redres_core imported from {info["core"]}, not from the install space'
    assert info['packages'] == PACKAGES
    # What `ros2 run pkg exe` does: the ament index gives the prefix, lib/<pkg>/<exe>.
    for pkg, (exe, _) in EXECUTABLES.items():
        prefix = Path(info['prefixes'][pkg])
        assert prefix.resolve() == (install / pkg).resolve()
        assert (prefix / 'lib' / pkg / exe).is_file()


@pytest.mark.parametrize('pkg', sorted(EXECUTABLES))
def test_entry_point_loads(workspace, pkg):
    ws, env = workspace
    exe, module = EXECUTABLES[pkg]
    source = SRC / pkg / (module.replace('.', '/') + '.py')
    if not source.exists():
        pytest.skip(f'{source.relative_to(REPO)} not written yet')
    out = _in_sourced_bash(ws, env, f'''
"{sys.executable}" - <<'EOF'
from importlib.metadata import distribution
dist = distribution({pkg!r})
(ep,) = [e for e in dist.entry_points if e.group == 'console_scripts' and e.name == {exe!r}]
main = ep.load()
assert callable(main), main
import {module} as m
print(m.__file__)
EOF
''')
    assert Path(out.strip().splitlines()[-1]).resolve().is_relative_to((ws / 'install').resolve())


def test_sourced_install_finds_executables_scenarios_and_launch_file(workspace):
    """After `source install/setup.bash`, the launcher finds the node executables through
    the ament index (not next to the venv's Python) and the scenario files in share/."""
    ws, env = workspace
    install = ws / 'install'
    script = (
        'cd /\n'
        f'"{sys.executable}" - <<\'PY\'\n'
        'import json\n'
        'from redres_cli.installed import executable, resolve_scenario\n'
        'from redres_cli.launcher import node_executable\n'
        "print(json.dumps({'sim': node_executable('redres_sim'),\n"
        "                  'recorder': executable('redres_recorder', 'redres_recorder'),\n"
        "                  'circular': str(resolve_scenario('circular')),\n"
        "                  'linear': str(resolve_scenario('linear.yaml'))}))\n"
        'PY\n')
    info = json.loads(_in_sourced_bash(ws, env, script).strip().splitlines()[-1])
    assert info['sim'] == str(install / 'redres_sim' / 'lib' / 'redres_sim' / 'redres_sim')
    assert info['recorder'] == str(install / 'redres_recorder' / 'lib' / 'redres_recorder'
                                   / 'redres_recorder')
    share = install / 'redres_cli' / 'share' / 'redres_cli'
    assert info['circular'] == str(share / 'config' / 'circular.yaml'), info
    assert info['linear'] == str(share / 'config' / 'linear.yaml'), info
    assert (share / 'config' / 'circular.yaml').read_text() == \
        (REPO / 'config' / 'circular.yaml').read_text()
    assert (share / 'launch' / 'redres.launch.py').is_file()
