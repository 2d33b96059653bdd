"""One follower_controller process against scripted inputs; parameters; start-up errors."""

import signal

from follower_driver import FollowerDriver
import numpy as np
import pytest
from rcl_interfaces.srv import GetParameters
from ros_test_utils import (assert_invalid_configurations, output_of, params_files, ProbeNode,
                            start_node, stop_nodes)

from wmr_formation_ros.core.controllers import build_controller
from wmr_formation_ros.core.geometry import quaternion_roundtrip_yaw
from wmr_formation_ros.core.leader import build_leader, Reference
from wmr_formation_ros.core.simulation import Scenario
from wmr_formation_ros.core.timing import step_seconds, to_s
from wmr_formation_ros.ros.conversions import pose_to_msg, reference_to_msg
from wmr_formation_ros.supervision.controller_state import transfer_state

ROBOT = 'follower_1'
NODE = f'/{ROBOT}/follower_controller'
T0_NS = 1_000_000_000
STEP_NS = 20_000_000
REF_LEAD_NS = 5_000_000   # references are 5 ms older than poses: the node extrapolates
# These tests compare every answer with the core; pauses of the scripted inputs (service
# calls) must not trip the watchdog (tested in test_safety_follower.py).
# the longest watchdog the follower accepts (issue #14 bounds): a slow step is no time-out
NO_WATCHDOG = ['-p', 'pose_timeout:=2.0', '-p', 'reference_timeout:=2.0']


class Harness(FollowerDriver):
    """
    Drives one follower step by step (stamps from ``T0_NS``) and computes its answer.

    The leader is Scenario 1's (moving, 5 ms older than each pose: the node
    extrapolates); the expected voltages come from the core controller.
    """

    tries = 5

    def __init__(self, probe):
        # near follower_1's start, drifting and turning; answered on wheel_voltages
        super().__init__(probe, ROBOT, 'wheel_voltages', states=False, diagnostics=False,
                         start=(-4.0, 2.0, 0.0), drift=(0.03, -0.01, 0.02))
        probe.spin_for(0.5)   # let the post-discovery burst settle
        scenario = Scenario.load(1)
        self.params = scenario.follower_params(ROBOT)
        self.expected = build_controller(self.params, [self.params['formation.rho']],
                                         [self.params['formation.theta']])
        self.leader = build_leader(scenario.leader_params())
        self.prev = None

    def leader_reference(self, stamp):
        """Publish the leader reference for a pose at ``stamp``; return it as received."""
        ref_stamp = stamp - REF_LEAD_NS
        ref = self.leader.reference(to_s(ref_stamp))
        self.ref_pub.publish(reference_to_msg(ref, ref_stamp, 'world'))
        self.probe.spin_for(0.05)   # the reference is delivered before the pose
        return Reference(to_s(ref_stamp), ref.p, ref.p_dot, ref.p_ddot)

    def good_step(self):
        """One valid control step; return (received, expected) voltages."""
        stamp = T0_NS + self.k * STEP_NS
        ref = self.leader_reference(stamp).extrapolate(to_s(stamp))
        pose = self.pose(self.k)
        got = self.send(pose_to_msg(pose, stamp, 'world'))
        measured = pose.copy()
        measured[2] = quaternion_roundtrip_yaw(pose[2])
        dt = 0.0 if self.prev is None else step_seconds(stamp, self.prev)
        want = self.expected.step(measured[None], ref.z, ref.z_dot, ref.z_ddot, dt).u[0]
        self.prev = stamp
        self.k += 1
        return got, want


def _start_follower(ros_env, tmp_path, *extra):
    """Start the follower under test (Scenario 1, default variant, no watchdog)."""
    return start_node('follower_controller',
                      ['-r', f'__ns:=/{ROBOT}', *params_files(1), *NO_WATCHDOG, *extra],
                      ros_env, tmp_path)


def _run_steps(harness, n):
    for _ in range(n):
        got, want = harness.good_step()
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    return got


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_follower_matches_core_and_rejects_bad_input(ros_env, tmp_path):
    proc = _start_follower(ros_env, tmp_path)
    try:
        with ProbeNode(ros_env) as probe:
            h = Harness(probe)
            last = _run_steps(h, 12)
            assert np.abs(last).max() > 0.1   # a non-trivial command
            stale = pose_to_msg(h.pose(h.k), h.prev, 'world')   # repeated stamp
            count = len(h.voltages)
            h.pose_pub.publish(stale)
            probe.spin_for(0.3)
            assert len(h.voltages) == count   # dropped: no answer, no zero volts (issue #13)
            _run_steps(h, 3)   # state untouched by the dropped pose
            stamp = T0_NS + h.k * STEP_NS
            nan_pose = pose_to_msg(np.array([np.nan, 0.0, 0.0]), stamp, 'world')
            np.testing.assert_array_equal(h.bad(nan_pose), [0.0, 0.0])
            wrong_frame = pose_to_msg(h.pose(h.k), T0_NS + h.k * STEP_NS, 'odom')
            np.testing.assert_array_equal(h.bad(wrong_frame), [0.0, 0.0])
            # a short fail-safe resumes by itself, with the voltage ramp and the
            # re-approach (issue #19, unit-tested in test_follower_resume.py): controlled
            # again, no longer the plain core law at once
            for _ in range(3):
                got, _want = h.good_step()
                assert np.all(np.isfinite(got)) and np.abs(got).max() <= 24.0
            assert np.abs(got).max() > 0.0
            count = len(h.voltages)
            proc.send_signal(signal.SIGINT)
            assert proc.wait(10) == 0, output_of(proc)
            probe.spin_until(lambda: len(h.voltages) > count, 5, 'the stop command')
            np.testing.assert_array_equal(h.voltages[-1], [0.0, 0.0])
    finally:
        stop_nodes([proc])


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_runtime_parameters(ros_env, tmp_path):
    # gains change while armed only with allow_live_gain_changes (issue #19)
    proc = _start_follower(ros_env, tmp_path, '-p', 'allow_live_gain_changes:=true')
    try:
        with ProbeNode(ros_env) as probe:
            h = Harness(probe)
            _run_steps(h, 8)
            results = h.set_parameters([('voltage_limit', 2.0),
                                        ('proposed.k_p', [20.0, 20.0])], timeout=10.0)
            assert all(r.successful for r in results), [r.reason for r in results]
            # expected: the core controller rebuilt with the change, its state carried over
            changed = dict(h.params, voltage_limit=2.0, **{'proposed.k_p': [20.0, 20.0]})
            rebuilt = build_controller(changed, [changed['formation.rho']],
                                       [changed['formation.theta']])
            assert transfer_state(h.expected, rebuilt, ['voltage_limit', 'proposed.k_p'])
            h.expected = rebuilt
            last = _run_steps(h, 6)
            assert np.abs(last).max() == pytest.approx(2.0)   # saturated at the new limit
            for name, value, reason in (('proposed.k_p', [-1.0, 10.0], "'proposed.k_p'"),
                                        ('controller', 'pid', "'controller'"),
                                        ('formation.theta', 1.0e-3 + np.pi / 2, 'theta'),
                                        ('world_frame', 'map', 'read-only')):
                result = h.set_parameter(name, value, timeout=10.0)
                assert not result.successful, name
                assert reason in result.reason, (name, result.reason)
            getter = probe.node.create_client(GetParameters, f'{NODE}/get_parameters')
            values = probe.call(getter, GetParameters.Request(
                names=['proposed.k_p', 'controller'])).values
            assert list(values[0].double_array_value) == [20.0, 20.0]
            assert values[1].string_value == 'proposed'
            _run_steps(h, 2)   # rejected changes did not touch the controller
    finally:
        assert stop_nodes([proc], sig=signal.SIGTERM) == [0], output_of(proc)


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_invalid_startup_parameters_stop_the_node(ros_env):
    files = params_files(1)
    cases = [
        # gamma_1: set by paper.yaml only (measured: rcl lets a later file's value win over
        # -p, and corrections.yaml / tuned.yaml set k_p, omega, delta ...)
        ('follower_controller', ['-r', '__ns:=/follower_1', *files,
                                 '-p', 'proposed.gamma_1:=-1.0'], 'proposed.gamma_1'),
        ('follower_controller', ['-r', '__ns:=/follower_1', *params_files(None)],
         'formation.rho'),
        ('plant_simulator', [*files, '-p', 'mode:=warp'], "'mode'"),
        # -p acts like /**: a node section of a file (scenario_1) would win over it
        ('virtual_leader', [*params_files(None), '-p', 'leader.type:=spiral'],
         "'leader.type'"),
    ]
    assert_invalid_configurations(cases, ros_env, timeout=30)
