"""The bringup's service calls (~/arm, ~/start) survive a lost response: they send again."""

import time

from conftest import make_ros_env, release_domain
import pytest
from ros_test_utils import ProbeNode
from std_srvs.srv import Trigger

from wmr_formation_ros.ros.team_arming import arm_service, arm_team, call_trigger, RESEND_S

# the real-time tier (issue #20): wall-clock DDS timing, `make test-realtime`
pytestmark = pytest.mark.realtime


class LossyServer:
    """A ``Trigger`` server (real DDS) that never answers its first ``lost`` requests."""

    def __init__(self, node, name, lost=1):
        # no executor spins this node: requests are taken here, by hand
        self.service = node.create_service(Trigger, name, lambda _req, res: res)
        self.lost, self.requests = lost, 0

    def serve(self):
        with self.service.handle:
            taken = self.service.handle.service_take_request(Trigger.Request)
        if taken is None or taken[0] is None:
            return
        self.requests += 1
        if self.requests > self.lost:
            self.service.send_response(Trigger.Response(success=True, message='ok'), taken[1])


@pytest.mark.ros
@pytest.mark.timeout(60)
@pytest.mark.parametrize('call', ['arm_team', 'call_trigger'])
def test_a_lost_response_is_answered_by_a_repeated_request(tmp_path, call):
    env = make_ros_env(tmp_path / 'ros_log')
    try:
        with ProbeNode(env, 'caller') as caller, ProbeNode(env, 'server') as host:
            name = arm_service('robot_1') if call == 'arm_team' else '/virtual_leader/start'
            server = LossyServer(host.node, name)

            def spin(seconds):
                deadline = time.monotonic() + seconds
                while time.monotonic() < deadline:
                    caller.executor.spin_once(timeout_sec=0.01)
                    server.serve()

            start = time.monotonic()
            if call == 'arm_team':
                assert arm_team(caller.node, ['robot_1'], spin, 20.0) == {'robot_1': 'ok'}
            else:
                assert call_trigger(caller.node, name, spin, 20.0) == 'ok'
            assert server.requests == 2   # the first answer was never sent
            assert time.monotonic() - start >= RESEND_S
    finally:
        release_domain(env['ROS_DOMAIN_ID'])
