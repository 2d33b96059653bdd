"""Build and install the package with colcon, then resolve it like ``ros2 run``."""

import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = 'wmr_formation_ros'
EXECUTABLES = ('virtual_leader', 'follower_controller', 'plant_simulator', 'wmr-formation')
BUILD_TIMEOUT = 300  # seconds


def _colcon():
    candidate = Path(sys.executable).parent / 'colcon'
    if candidate.is_file():
        return str(candidate)
    found = shutil.which('colcon')
    assert found, 'colcon not found next to %s nor on PATH' % sys.executable
    return found


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    """Run ``colcon build`` into a temporary build/install base."""
    work = tmp_path_factory.mktemp('colcon')
    build_base = work / 'build'
    install_base = work / 'install'
    # --paths (rather than --base-paths) selects exactly the package at ROOT
    # and never crawls into it, so a .venv or build dir inside the repo (which
    # holds package.xml files of its own) cannot be picked up.
    cmd = [
        _colcon(), '--log-base', str(work / 'log'),
        'build', '--paths', str(ROOT),
        '--build-base', str(build_base),
        '--install-base', str(install_base),
        '--event-handlers', 'console_cohesion+', 'status-', 'summary+',
    ]
    env = dict(os.environ)
    env.pop('COLCON_PREFIX_PATH', None)
    env.pop('COLCON_DEFAULTS_FILE', None)
    env['COLCON_HOME'] = str(work / 'colcon_home')
    proc = subprocess.run(
        cmd, cwd=str(work), env=env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True, timeout=BUILD_TIMEOUT)
    assert proc.returncode == 0, 'colcon build failed:\n' + proc.stdout
    assert (install_base / PACKAGE).is_dir(), proc.stdout
    return install_base


def _resolve_prefix(install_base):
    """Return the package prefix as ``ros2 run`` finds it (ament index)."""
    ament_prefix_path = os.pathsep.join([str(install_base / PACKAGE), sys.prefix])
    code = (
        'from ament_index_python.packages import get_package_prefix\n'
        'print(get_package_prefix(%r))\n' % PACKAGE)
    env = dict(os.environ, AMENT_PREFIX_PATH=ament_prefix_path)
    proc = subprocess.run(
        [sys.executable, '-c', code], env=env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, timeout=60, check=True)
    return Path(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.timeout(BUILD_TIMEOUT + 120)
def test_colcon_install_layout(colcon_install):
    prefix = _resolve_prefix(colcon_install)
    assert prefix == colcon_install / PACKAGE
    lib_dir = prefix / 'lib' / PACKAGE
    for exe in EXECUTABLES:
        path = lib_dir / exe
        assert path.is_file(), '%s missing (have: %s)' % (
            path, sorted(p.name for p in lib_dir.iterdir()) if lib_dir.is_dir() else None)
        assert os.access(str(path), os.X_OK), '%s is not executable' % path
    share = prefix / 'share' / PACKAGE
    assert (share / 'package.xml').is_file()
    assert (share / 'config').is_dir()
    marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE
    assert marker.is_file()
    for src in sorted((ROOT / 'config').glob('*.yaml')):
        assert (share / 'config' / src.name).is_file(), src.name


# PLACEHOLDER(run-installed-node): once the nodes exist, start one installed
# executable (e.g. lib/wmr_formation_ros/plant_simulator) with the
# ``ros_env`` fixture from conftest.py, wait for its first message and
# shut it down (this is what ``ros2 run wmr_formation_ros <exe>`` would do).
