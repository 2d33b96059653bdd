"""Build and install the package with colcon, then resolve it like ``ros2 run``."""

import os
from pathlib import Path
import shutil
import subprocess
import sys
import time

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = 'wmr_formation_ros'
EXECUTABLES = ('virtual_leader', 'follower_controller', 'plant_simulator', 'follower_team',
               'formation_visualizer', 'wmr-formation')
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


@pytest.mark.slow
@pytest.mark.timeout(BUILD_TIMEOUT + 120)
def test_installed_node_runs_like_ros2_run(colcon_install):
    """
    Start ``lib/wmr_formation_ros/plant_simulator`` from the colcon install.

    The executable is resolved through the ament index exactly as
    ``ros2 run wmr_formation_ros plant_simulator`` does, started with the
    installed parameter files, and must publish poses on DDS and exit cleanly
    after its ``duration``.
    """
    from geometry_msgs.msg import PoseStamped
    import rclpy
    from rclpy.qos import qos_profile_sensor_data

    prefix = _resolve_prefix(colcon_install)
    exe = prefix / 'lib' / PACKAGE / 'plant_simulator'
    share = prefix / 'share' / PACKAGE / 'config'
    site = next((prefix / 'lib').glob('python3*/site-packages'))
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([str(prefix), sys.prefix])
    env['PYTHONPATH'] = os.pathsep.join([str(site), env.get('PYTHONPATH', '')])
    cmd = [str(exe), '--ros-args']
    for name in ('paper', 'corrections', 'scenario_1'):
        cmd += ['--params-file', str(share / f'{name}.yaml')]
    cmd += ['-p', 'duration:=8.0']  # leaves time for discovery on a loaded machine
    rclpy.init()
    node = rclpy.create_node('installed_node_probe')
    received = []
    node.create_subscription(PoseStamped, '/follower_1/pose', received.append,
                             qos_profile_sensor_data)
    # cwd outside the source tree, so that the installed copy is what Python imports
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            cwd=str(colcon_install), text=True)
    try:
        deadline = time.monotonic() + 60.0
        while proc.poll() is None and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        output = proc.communicate(timeout=30)[0] if proc.poll() is not None else ''
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        node.destroy_node()
        rclpy.shutdown()
    assert proc.returncode == 0, output
    assert 'reached' in output, output
    code = 'import wmr_formation_ros as m; print(m.__file__)'
    where = subprocess.run([sys.executable, '-c', code], env=env, stdout=subprocess.PIPE,
                           cwd=str(colcon_install), text=True, timeout=60, check=True)
    assert where.stdout.strip().startswith(str(site)), where.stdout  # the installed copy ran
    assert received, 'no pose received from the installed plant_simulator'
    assert received[-1].header.frame_id == 'world'
