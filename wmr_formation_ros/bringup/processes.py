"""
Node processes of a team: isolated ROS domain, environment, start, stop (no ROS import).

Shared by ``wmr-formation run`` (:mod:`wmr_formation_ros.bringup.run`), the ROS
benchmarks (``benchmarks/harness.py``) and the tests (``test/conftest.py``):

* :func:`free_domain_id` -- a random ``ROS_DOMAIN_ID`` in 1..101 that no local DDS
  participant uses; :func:`child_env` -- the environment of a team's processes
  (that domain, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, unbuffered output);
* :class:`NodeProcess` -- one started node process in its own process group, its
  output in a log file; :func:`stop_processes` -- SIGINT, then SIGTERM and SIGKILL
  after a timeout each, by process group.
"""

import os
from pathlib import Path
import random
import signal
import socket
import subprocess
import sys
import time

from ..interface.executors import EXECUTOR_ENV

PACKAGE = 'wmr_formation_ros'
DOMAIN_RANGE = (1, 101)
STOP_TIMEOUT = 8.0     # s between SIGINT and SIGTERM, and between SIGTERM and SIGKILL


def domain_is_free(domain_id):
    """Return whether no local DDS participant 0 holds the domain's unicast port."""
    port = 7400 + 250 * int(domain_id) + 10   # RTPS well-known port of participant 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.bind(('0.0.0.0', port))
        except OSError:
            return False
    return True


def free_domain_id(rng=None):
    """Random ROS domain id in 1..101 that no local participant uses."""
    ids = list(range(DOMAIN_RANGE[0], DOMAIN_RANGE[1] + 1))
    (rng or random.SystemRandom()).shuffle(ids)
    for domain_id in ids:
        if domain_is_free(domain_id):
            return domain_id
    raise RuntimeError('no free ROS domain id in 1..101')


def child_env(domain_id, log_dir, base=None, keep_log_dir=True, executor=None):
    """
    Environment of a team's processes: isolated domain, localhost discovery.

    Parameters
    ----------
    domain_id : int
        ``ROS_DOMAIN_ID``.
    log_dir : path
        ``ROS_LOG_DIR`` (only if the base environment has none when ``keep_log_dir``).
    base : dict, optional
        Environment to start from (default ``os.environ``).
    keep_log_dir : bool
        Keep a ``ROS_LOG_DIR`` of ``base``.
    executor : str, optional
        ``events`` | ``single``: the nodes' executor (``$WMR_FORMATION_EXECUTOR``).

    Returns
    -------
    dict

    """
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_LOCALHOST_ONLY', None)   # deprecated, conflicts with the range
    env.pop('ROS_STATIC_PEERS', None)
    if keep_log_dir:
        env.setdefault('ROS_LOG_DIR', str(log_dir))
    else:
        env['ROS_LOG_DIR'] = str(log_dir)
    if not env.get('AMENT_PREFIX_PATH'):
        env['AMENT_PREFIX_PATH'] = sys.prefix
    env['PYTHONUNBUFFERED'] = '1'
    if executor is not None:
        env[EXECUTOR_ENV] = executor
    return env


def node_command(executable, ros_args=(), arguments=(), python=None):
    """Command line that runs a node of the installed package as a module."""
    return [python or sys.executable, '-m', f'{PACKAGE}.nodes.{executable}', *arguments,
            '--ros-args', *ros_args]


class NodeProcess:
    """One started node process (own process group); output to ``log_path``."""

    def __init__(self, command, env, log_path, name=None, cwd=None):
        self.name = name or Path(log_path).stem
        self.log_path = Path(log_path)
        self.log = open(self.log_path, 'w')
        self.proc = subprocess.Popen(command, env=env, stdout=self.log,
                                     stderr=subprocess.STDOUT, start_new_session=True,
                                     cwd=cwd)

    @property
    def pid(self):
        """Process id."""
        return self.proc.pid

    @property
    def returncode(self):
        """Exit status (None while running)."""
        return self.proc.returncode

    def poll(self):
        """Exit status or None while running."""
        return self.proc.poll()

    def wait(self, timeout=None):
        """Wait for the exit; return the status."""
        return self.proc.wait(timeout)

    def signal(self, sig):
        """Send ``sig`` to the process group (if the process still runs)."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass

    def output(self):
        """Everything the process printed so far."""
        if not self.log.closed:
            self.log.flush()
        return self.log_path.read_text()

    def tail(self, lines=15):
        """Last lines of the output."""
        return '\n'.join(self.output().splitlines()[-lines:])


def stop_processes(processes, timeout=STOP_TIMEOUT, wait=None):
    """
    SIGINT every process, then SIGTERM and SIGKILL after ``timeout`` each.

    ``wait(seconds)`` is called while waiting (e.g. a recorder that keeps spinning),
    ``time.sleep`` by default.  Returns the exit codes (None if one could not be
    reaped) and closes the log files.  Each process's ``stopped_by`` is the last signal
    it needed (``signal.SIGKILL``: it did not end on SIGINT nor SIGTERM);
    :func:`forced` lists those that needed more than SIGINT.
    """
    wait = wait or time.sleep
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        for process in processes:
            if process.poll() is None:
                process.stopped_by = sig
            process.signal(sig)
        deadline = time.monotonic() + timeout
        while any(p.poll() is None for p in processes) and time.monotonic() < deadline:
            wait(0.05)
        if all(p.poll() is not None for p in processes):
            break
    codes = []
    for process in processes:
        try:
            codes.append(process.wait(5))
        except subprocess.TimeoutExpired:
            codes.append(None)
        process.log.close()
    return codes


def forced(processes):
    """``{signal name: [process names]}`` of the processes that did not end on SIGINT."""
    out = {}
    for process in processes:
        sig = getattr(process, 'stopped_by', None)
        if sig is not None and sig != signal.SIGINT:
            out.setdefault(signal.Signals(sig).name, []).append(process.name)
    return out
