"""
``wmr-formation identify`` on a lockstep bag of the package's own plant that lost messages.

A recorder that falls behind a lockstep run drops messages of every topic (seen in
real bags: about 4 % of the poses, voltages and controller states, in bursts and not
on the same steps), so the k-th ``wheel_voltages`` message is not the voltage of step
k.  The bag here is written offline (no DDS) in the layout of ``wmr-formation run
--record`` in lockstep: the package's plant (:class:`core.simulation.World`, the lab
robots' truth ``config/lab_example_plant.yaml``) driven by a multisine voltage, with
ground truth, measured poses, voltages and the follower's controller state, and with
messages removed.  On the noise-free ground truth identify must be exact (sub-mm
residual) and every estimated parameter within 5 % of the truth.
"""

import json

import numpy as np
import pytest
from wmr_formation_ros.cli import main
from wmr_formation_ros.core.config import scenario_files
from wmr_formation_ros.core.geometry import yaw_to_quaternion
from wmr_formation_ros.core.simulation import Scenario, World
from wmr_formation_ros.interface import contract
from wmr_formation_ros.interface.diagnostics import INDEX, SIZE
from wmr_formation_ros.records.bag import BagWriter, lockstep_voltages, team_info

# long offline fits (15-40 s each): not in `make test-fast` (issue #20)
pytestmark = pytest.mark.slow

PERIOD_NS = 20_000_000
DURATION = 20.0
ROBOT = 'robot_1'
LAB = 'config/lab_example.yaml'
TRUTH_FILE = 'config/lab_example_plant.yaml'


def _voltages(t):
    """Multisine wheel voltages (V): forward, backward and turning both ways."""
    common = 5.0 * np.sin(2 * np.pi * 0.23 * t) + 3.0 * np.sin(2 * np.pi * 0.71 * t + 1.0)
    diff = 3.0 * np.sin(2 * np.pi * 0.37 * t + 0.5) + 2.0 * np.sin(2 * np.pi * 1.1 * t)
    return np.stack([common + diff, common - diff], axis=-1)


def _truth():
    scenario = Scenario.load(LAB, extra=[TRUTH_FILE])
    return scenario, scenario.simulator_params()


def _run():
    """Lockstep steps of the package plant: stamps, true poses and twists, measured, u."""
    scenario, view = _truth()
    index = list(scenario.robots).index(ROBOT)
    world = World(view, scenario.initial_poses())
    n = len(scenario.robots)
    steps = int(round(DURATION * 1e9 / PERIOD_NS))
    rows = []
    for k in range(steps):
        t = k * PERIOD_NS * 1e-9
        measured = world.measure()
        p, v = world.plant.p[index].copy(), world.plant.v[index].copy()
        u = np.zeros((n, 2))
        u[index] = np.clip(_voltages(t), -view['voltage_limit'], view['voltage_limit'])
        world.advance(u, PERIOD_NS * 1e-9)
        rows.append((k * PERIOD_NS, p, v, measured[index], u[index]))
    return rows


def _header(types, ns):
    return types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=ns // 10 ** 9, nanosec=ns % 10 ** 9),
        frame_id='world')


def _pose(types, z):
    q = yaw_to_quaternion(float(z[2]))
    return types['geometry_msgs/msg/Pose'](
        position=types['geometry_msgs/msg/Point'](x=float(z[0]), y=float(z[1]), z=0.0),
        orientation=types['geometry_msgs/msg/Quaternion'](x=float(q[0]), y=float(q[1]),
                                                          z=float(q[2]), w=float(q[3])))


def _write_lockstep_bag(path, rows, lost):
    """Write the steps as the lockstep recorder does, without the ``lost`` steps per topic."""
    files = [str(f) for f in scenario_files(LAB, extra=[TRUTH_FILE])]
    info = team_info(LAB, 'default', files, [ROBOT], [1.0], [0.0], 'lockstep', True,
                     DURATION)
    writer = BagWriter(path, info)
    store, types = writer.typestore, writer.typestore.types
    topics = {'pose': contract.POSE, 'ground_truth': contract.GROUND_TRUTH,
              'wheel_voltages': contract.WHEEL_VOLTAGES,
              'controller_state': contract.CONTROLLER_STATE}
    for topic in topics.values():
        writer.add(topic.of(ROBOT), topic.msgtype, topic.qos.as_dict())
    vec = types['geometry_msgs/msg/Vector3']
    layout = types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    wall = 1_800_000_000_000_000_000
    for k, (stamp, p, v, measured, u) in enumerate(rows):
        recv = wall + k * 5_000_000   # 5 ms of wall time per step
        state = np.full(SIZE, np.nan)
        state[INDEX['t']] = stamp * 1e-9
        state[INDEX['u_r']], state[INDEX['u_l']] = u
        state[INDEX['failsafe']] = 0.0
        msgs = {
            'pose': types['geometry_msgs/msg/PoseStamped'](header=_header(types, stamp),
                                                           pose=_pose(types, measured)),
            'ground_truth': types['nav_msgs/msg/Odometry'](
                header=_header(types, stamp), child_frame_id=f'{ROBOT}/base_link',
                pose=types['geometry_msgs/msg/PoseWithCovariance'](
                    pose=_pose(types, p), covariance=np.zeros(36)),
                twist=types['geometry_msgs/msg/TwistWithCovariance'](
                    twist=types['geometry_msgs/msg/Twist'](
                        linear=vec(x=float(v[0]), y=0.0, z=0.0),
                        angular=vec(x=0.0, y=0.0, z=float(v[1]))),
                    covariance=np.zeros(36))),
            'wheel_voltages': types['std_msgs/msg/Float64MultiArray'](
                layout=layout, data=np.asarray(u, dtype=np.float64)),
            'controller_state': types['std_msgs/msg/Float64MultiArray'](
                layout=layout, data=state)}
        for offset, key in enumerate(('ground_truth', 'pose', 'controller_state',
                                      'wheel_voltages')):
            if k not in lost[key]:
                topic = topics[key]
                writer.write(topic.of(ROBOT), recv + offset * 100_000,
                             store.serialize_cdr(msgs[key], topic.msgtype))
    writer.close()


def _lost(steps):
    """Lost steps per topic: a burst on every topic and single losses on different steps."""
    burst = set(range(300, 304)) | set(range(611, 619))
    return {'ground_truth': burst | {150, 701},
            'pose': burst | {151, 420, 702},
            'controller_state': burst | {200, 480, 800},
            'wheel_voltages': burst | {120, 201, 555, 900}}


def test_lockstep_voltages_anchors_on_the_controller_state():
    """The voltage of each step, not the k-th message, from the state rows' stamps."""
    period = PERIOD_NS
    pose_ns = np.array([0, 1, 2, 4, 5, 6, 7]) * period          # step 3 lost
    u_all = np.arange(8.0)[:, None] * [1.0, -1.0] + 0.5
    volts = u_all[[0, 1, 3, 4, 5, 6]]                             # step 2 lost
    state_ns = np.array([0, 2, 3, 5, 6, 7]) * period            # steps 1, 4 lost
    steps, u, got = lockstep_voltages(pose_ns, volts, state_ns, u_all[[0, 2, 3, 5, 6, 7]])
    assert got == period and list(steps) == list(np.arange(8) * period)
    assert np.array_equal(u[[0, 2, 3, 5, 6]], u_all[[0, 2, 3, 5, 6]])   # from the states
    assert np.array_equal(u[4], u_all[4])    # message between anchors 3 and 5: step 4
    assert np.array_equal(u[1], u_all[1])    # between anchors 0 and 3, no state: step 1
    # two unanchored messages for one step without a state row: not known
    _s, u, _p = lockstep_voltages(pose_ns, u_all[[0, 1, 1, 3]], state_ns[:3], u_all[[0, 2, 3]])
    assert np.isnan(u[1]).all() and np.array_equal(u[3], u_all[3])
    # no state rows: in order only if nothing is missing
    _s, u, _p = lockstep_voltages(pose_ns, volts)
    assert np.isnan(u).all()
    _s, u, _p = lockstep_voltages(np.arange(6) * period, u_all[:6])
    assert np.array_equal(u, u_all[:6])


@pytest.mark.timeout(120)
def test_identify_a_lockstep_bag_that_lost_messages(tmp_path):
    """Ground truth of the package plant: exact fit, estimates within 5 % of the truth."""
    rows = _run()
    bag = tmp_path / 'bag'
    _write_lockstep_bag(bag, rows, _lost(len(rows)))
    out = tmp_path / 'id'
    assert main(['identify', str(bag), '--source', 'ground_truth', '--params-file', LAB,
                 '--output', str(out), '--no-figures']) == 0
    fit = json.loads((out / 'identification.json').read_text())['robots'][ROBOT]
    _scenario, view = _truth()
    from wmr_formation_ros.core.model import RobotParameters
    robot = RobotParameters.from_params(view)
    nominal_m = fit['parameters']['m']['estimate']
    scale = nominal_m / robot.m   # mass held at the lab value: everything scales with it
    truth = {'K1': robot.K1 * scale, 'I': robot.inertia * scale, 'K_b': robot.K_b,
             'b': robot.b, 'd': robot.d,
             'friction_viscous': view['plant.friction_viscous'] * scale,
             'friction_coulomb': view['plant.friction_coulomb'] * scale}
    rows_ = fit['parameters']
    for name in ('K1', 'I', 'K_b', 'b', 'friction_viscous', 'friction_coulomb'):
        assert rows_[name]['estimated'], (name, rows_[name]['status'])
    for name, value in truth.items():
        if rows_[name]['estimated']:
            assert abs(rows_[name]['estimate'] / value - 1.0) < 0.05, (name, rows_[name],
                                                                       value)
    assert fit['rms_position_m'] < 2e-4   # noise-free: the fit model is the plant
