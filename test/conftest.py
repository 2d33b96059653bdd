"""
Shared pytest configuration: isolate every ROS 2 participant.

At import time the pytest process itself gets a session-unique
``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a private
``ROS_LOG_DIR`` so that in-process rclpy tests cannot talk to anything else
on the machine.  Tests that start subprocesses should use the ``ros_env``
fixture (or :func:`make_ros_env`), which hands out a different domain per
test.
"""

import atexit
import fcntl
import itertools
import os
from pathlib import Path
import shutil
import sys
import tempfile

import pytest
from wmr_formation_ros.bringup.processes import child_env

REPO_ROOT = Path(__file__).resolve().parents[1]

# Valid ROS 2 domain IDs that are safe on Linux for any number of
# participants are 0..101; 0 (the default domain) is avoided.
_DOMAIN_MIN = 1
_DOMAIN_MAX = 101
_DOMAIN_COUNT = _DOMAIN_MAX - _DOMAIN_MIN + 1

# Domains are reserved machine-wide with a lock file each (flock, released when
# the process exits), so concurrent pytest sessions (a developer's and CI's, or
# two helpers') never share a domain.  The search starts at a pid-derived offset.
_LOCK_DIR = Path(tempfile.gettempdir()) / 'wmr_formation_ros_domains'
_OFFSET = os.getpid() % _DOMAIN_COUNT
_counter = itertools.count(0)
_held = {}


def _try_reserve(domain):
    _LOCK_DIR.mkdir(exist_ok=True)
    handle = open(_LOCK_DIR / f'{domain}.lock', 'w')
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return False
    _held[domain] = handle
    return True


def next_domain_id():
    """Return a domain ID reserved for this session and used by nobody else."""
    for _ in range(2 * _DOMAIN_COUNT):
        domain = _DOMAIN_MIN + (_OFFSET + next(_counter)) % _DOMAIN_COUNT
        if domain not in _held and _try_reserve(domain):
            return domain
    raise RuntimeError('no free ROS domain id left in 1..101')


def release_domain(domain):
    """Give a domain reserved by :func:`next_domain_id` back (other sessions may take it)."""
    handle = _held.pop(int(domain), None)
    if handle is not None:
        handle.close()


SESSION_DOMAIN_ID = next_domain_id()


def pytest_unconfigure(config):
    """Release every domain still held (closes the lock files: no ResourceWarning at exit)."""
    for domain in list(_held):
        release_domain(domain)


def _isolate_process_env():
    os.environ['ROS_DOMAIN_ID'] = str(SESSION_DOMAIN_ID)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_LOCALHOST_ONLY', None)  # deprecated, conflicts
    os.environ.pop('ROS_STATIC_PEERS', None)
    log_dir = tempfile.mkdtemp(prefix='wmr_formation_ros_ros_log_')
    atexit.register(shutil.rmtree, log_dir, True)
    os.environ['ROS_LOG_DIR'] = log_dir
    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)


_isolate_process_env()


LOG_FORMAT = '[{severity}] [{time}] [{name}]: {message}'


def make_ros_env(log_dir, domain_id=None, base=None):
    """
    Build an environment for a ROS 2 subprocess (:func:`.bringup.processes.child_env`).

    :param log_dir: directory used as ``ROS_LOG_DIR`` (created if needed)
    :param domain_id: ``ROS_DOMAIN_ID``; a fresh one when ``None``
    :param base: environment to start from (default ``os.environ``)
    :returns: a new ``dict``
    """
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    env = child_env(next_domain_id() if domain_id is None else domain_id, log_dir, base,
                    keep_log_dir=False)
    # tests read the nodes' log lines (their own deadlines): rcutils' default format,
    # whatever the caller's environment sets
    env['RCUTILS_CONSOLE_OUTPUT_FORMAT'] = LOG_FORMAT
    return env


@pytest.fixture
def ros_env(tmp_path):
    """Environment dict for ROS 2 subprocesses, with a test-unique domain."""
    env = make_ros_env(tmp_path / 'ros_log')
    yield env
    release_domain(env['ROS_DOMAIN_ID'])


@pytest.fixture
def repo_root():
    """Absolute path of the source tree."""
    return REPO_ROOT


def pytest_sessionstart(session):
    """
    Compile the numba kernels into the on-disk cache before any node process starts.

    Node processes started by the tests then load the compiled code instead of each
    compiling it at once (seconds per process on this machine).
    """
    from wmr_formation_ros.core.warmup import ensure_extension, warm_up
    warm_up()
    state = ensure_extension()   # node processes load the extension (rebuilt if stale)
    if state != 'current':
        print(f'kernel extension: {state}')
