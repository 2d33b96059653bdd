"""Helpers of the ROS node tests: start node processes, a test-side rclpy node."""

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'


def initial_formation_errors(scenario, poses):
    """
    ``||e_i||`` (N,) of ``poses`` (N, 3) against the scenario's leader at t = 0.

    The leader holds that reference until it starts, and a plant record's first row
    holds the initial poses (no command can act before the first pose is published):
    whether a run had to converge, independent of when a recorder got its first reference.
    """
    import numpy as np
    from wmr_formation_ros.core.formation import output
    from wmr_formation_ros.core.leader import build_leader
    leader = build_leader(scenario.leader_params()).reference(0.0)
    rho, theta = scenario.formation()
    return np.linalg.norm(output(np.asarray(poses), rho, theta) - leader.p[:2], axis=1)


def params_files(scenario=1, variant='default', armed=True):
    """
    ``--params-file`` arguments of a shipped scenario (:func:`core.config.scenario_files`).

    ``armed``: followers start armed (``-p arm_on_start:=true``, as in simulation);
    ``False`` leaves them disarmed until ``~/arm`` (issue #14).
    """
    from wmr_formation_ros.core.config import scenario_files, variant_files
    files = scenario_files(scenario, variant) if scenario else variant_files(variant)
    args = []
    for path in files:
        args += ['--params-file', str(path)]
    return args + (['-p', 'arm_on_start:=true'] if armed else [])


def start_node(exe, ros_args, env, log_dir, tag=None, nice=0):
    """
    Start ``python -m wmr_formation_ros.nodes.<exe> --ros-args ...``; output to a file.

    ``nice`` > 0 lowers its CPU priority (set at once, before it starts its threads):
    a node started next to a running team on a 2-core machine then does not starve it.
    """
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    out = open(log_dir / f'{tag or exe}.log', 'w')
    proc = subprocess.Popen([sys.executable, '-m', f'wmr_formation_ros.nodes.{exe}',
                             '--ros-args', *ros_args], env=env, stdout=out,
                            stderr=subprocess.STDOUT, cwd=str(ROOT), start_new_session=True)
    if nice:
        os.setpriority(os.PRIO_PROCESS, proc.pid, nice)
    proc.log_path = log_dir / f'{tag or exe}.log'
    proc.log_file = out
    return proc


def output_of(proc):
    """Return what a started node printed so far."""
    proc.log_file.flush()
    return proc.log_path.read_text()


# a node's log line in the tests' format (conftest.LOG_FORMAT): severity, wall time, name
LOG_LINE = re.compile(r'^\[\w+\] \[(\d+\.\d+)\] \[[^]]*\]: (.*)$')


def log_lines(log, prefixes, start=0.0, end=float('inf')):
    """
    ``(wall time s, text)`` of a node's log lines that begin with one of ``prefixes``.

    The time is the node's own clock when it wrote the line (its deadlines, its
    decisions), whatever this process was doing; only lines in ``[start, end)``.
    """
    lines = []
    for line in log.splitlines():
        match = LOG_LINE.match(line)
        if match and match.group(2).startswith(prefixes) \
                and start <= float(match.group(1)) < end:
            lines.append((float(match.group(1)), match.group(2)))
    return lines


def stop_nodes(procs, sig=signal.SIGINT, timeout=10.0):
    """Signal every process, wait up to ``timeout``, kill the rest; return exit codes."""
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(sig)
    deadline = time.monotonic() + timeout
    codes = []
    for proc in procs:
        try:
            codes.append(proc.wait(max(0.1, deadline - time.monotonic())))
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            codes.append(proc.wait(5))
        proc.log_file.close()
    return codes


class ProbeNode:
    """An rclpy node of the test in the domain of ``env`` (context manager)."""

    def __init__(self, env, name='test_probe'):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(env['ROS_DOMAIN_ID']))
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def spin_until(self, predicate, timeout, what='condition'):
        """Spin until ``predicate()`` is true; AssertionError after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.02)

    def spin_for(self, seconds):
        """Spin for ``seconds``."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def call(self, client, request, timeout=10.0, resend=None):
        """
        Call a service and return its response.

        ``resend`` (s): send an idempotent request again when it was not answered for
        that long (a response is lost while the server still discovers our reader).
        """
        self.spin_until(lambda: client.service_is_ready(), timeout, client.srv_name)
        deadline = time.monotonic() + timeout
        while True:
            future = client.call_async(request)
            wait = timeout if resend is None else min(resend, deadline - time.monotonic())
            try:
                self.spin_until(future.done, max(wait, 0.0), f'response of {client.srv_name}')
                return future.result()
            except AssertionError:
                if resend is None or time.monotonic() >= deadline:
                    raise


def connect_follower(probe, robot, answer_topic):
    """
    Create the test's leader-reference and pose publishers for one follower.

    Spins until the follower subscribed to both and publishes ``answer_topic``
    (relative to ``/<robot>/``); returns ``(reference_publisher, pose_publisher)``.
    """
    from geometry_msgs.msg import PoseStamped
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from wmr_formation_ros.ros import qos
    node = probe.node
    ref_pub = node.create_publisher(MultiDOFJointTrajectory, '/leader/reference',
                                    qos.REFERENCE_PUB)
    pose_pub = node.create_publisher(PoseStamped, f'/{robot}/pose', qos.POSE)
    probe.spin_until(lambda: pose_pub.get_subscription_count() > 0
                     and ref_pub.get_subscription_count() > 0
                     and node.count_publishers(f'/{robot}/{answer_topic}') > 0,
                     30, 'the follower to connect')
    return ref_pub, pose_pub


def assert_invalid_configurations(cases, env, timeout=60):
    """
    Start one node per ``(executable, ros_args, name)``, all at once.

    Each must exit with status 2 and ``invalid configuration`` naming ``name``.
    """
    procs = [subprocess.Popen([sys.executable, '-m', f'wmr_formation_ros.nodes.{exe}',
                               '--ros-args', *args], env=env, cwd=str(ROOT),
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for exe, args, _name in cases]
    try:
        for proc, (exe, _args, name) in zip(procs, cases):
            out, _ = proc.communicate(timeout=timeout)
            assert proc.returncode == 2, (exe, name, out)
            assert 'invalid configuration' in out and name in out, (exe, name, out)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
