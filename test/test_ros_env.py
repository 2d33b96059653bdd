"""Checks of the ROS 2 test isolation set up in conftest.py."""

import os
import subprocess
import sys

import pytest


def test_process_env_is_isolated():
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 1 <= int(os.environ['ROS_DOMAIN_ID']) <= 101
    assert os.path.isdir(os.environ['ROS_LOG_DIR'])
    assert os.environ['AMENT_PREFIX_PATH']


def test_ros_env_domains_are_unique(tmp_path):
    """Domains handed out are distinct, reserved machine-wide, and can be released."""
    import fcntl

    from conftest import _LOCK_DIR, make_ros_env, release_domain
    domains = [int(make_ros_env(tmp_path / str(i))['ROS_DOMAIN_ID']) for i in range(20)]
    try:
        assert len(set(domains)) == 20
        assert int(os.environ['ROS_DOMAIN_ID']) not in domains
        assert all(1 <= d <= 101 for d in domains)
        with open(_LOCK_DIR / f'{domains[0]}.lock', 'w') as other:  # another session's view
            with pytest.raises(OSError):
                fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
    finally:
        for domain in domains:
            release_domain(domain)


@pytest.mark.ros
def test_rclpy_in_process_uses_session_domain():
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        assert context.get_domain_id() == int(os.environ['ROS_DOMAIN_ID'])
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_rclpy_subprocess_uses_ros_env(ros_env):
    code = (
        'import rclpy\n'
        'from rclpy.utilities import get_rmw_implementation_identifier\n'
        'rclpy.init()\n'
        'print(rclpy.get_default_context().get_domain_id(),'
        ' get_rmw_implementation_identifier())\n'
        'rclpy.shutdown()\n')
    proc = subprocess.run(
        [sys.executable, '-c', code], env=ros_env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, timeout=50)
    assert proc.returncode == 0, proc.stderr
    domain, rmw = proc.stdout.split()
    assert int(domain) == int(ros_env['ROS_DOMAIN_ID'])
    assert rmw == 'rmw_fastrtps_cpp'
