"""A node warns once about parameters of its files that no node of the package declares."""

import time

import pytest
from ros_test_utils import output_of, params_files, start_node, stop_nodes


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_follower_warns_once_about_a_misspelt_key(ros_env, tmp_path):
    typo = tmp_path / 'typo.yaml'
    typo.write_text('/**:\n  ros__parameters:\n    proposd:\n      k_p: [10.0, 10.0]\n'
                    '    pose_timout: 0.3\n')
    proc = start_node('follower_controller', ['-r', '__ns:=/follower_1', *params_files(1),
                                              '--params-file', str(typo)], ros_env, tmp_path)
    try:
        deadline = time.monotonic() + 30
        while 'controller, rho=' not in output_of(proc):
            assert proc.poll() is None and time.monotonic() < deadline, output_of(proc)
            time.sleep(0.1)
        time.sleep(0.3)
        out = output_of(proc)
    finally:
        assert stop_nodes([proc]) == [0]
    lines = [line for line in out.splitlines() if 'declared by no node' in line]
    assert len(lines) == 1, out
    assert 'proposd.k_p (did you mean proposed.k_p?)' in lines[0]
    assert 'pose_timout (did you mean pose_timeout?)' in lines[0]
    assert 'proposed.k_p,' not in lines[0] and 'robots' not in lines[0]   # known keys: quiet
