"""
An independent differential-drive robot with DC motors, its driver and a recorder.

Not the package's plant: its own Newton-Euler equations (no import of core.model,
core.plant or core.kernel), written for a body of total mass ``m`` whose centre of mass
is ``d`` ahead of the axle midpoint (physical sign), inertia ``I_G`` about the centre of
mass, two driven wheels of radius ``r`` at ``+-b`` with spin inertia ``J_s`` (wheel
plus the rotor seen through the gear ``n``), DC motors without inductance
(``i = (u - n k_e omega) / R``, torque ``n k_t i``) and per-wheel friction at the wheel
(``c_v omega + c_c sgn(omega)``), no other disturbance::

    (m + 2 J_s/r^2) v'     = (tau_R + tau_L)/r + m d w^2
    (I_0 + 2 J_s b^2/r^2) w' = b (tau_R - tau_L)/r - m d v w,   I_0 = I_G + m d^2
    tau = n k_t (u - n k_e omega)/R - c_v omega - c_c sgn(omega),  omega = (v +- b w)/r

integrated by RK4 at 0.5 ms.  Real-time-like timing: a mocap captures the pose at
100 Hz (jittered capture times, 3 mm / 5 mrad noise, stamped with the capture time,
received 4-12 ms later); a 50 Hz control loop (jittered) reads the newest received
pose and publishes a voltage, which the driver receives 1-4 ms later and applies
``actuation_delay`` after that (zero-order hold from then on); the recorder receives
the command within 0.5 ms of the driver.  The bag is written as ``wmr-formation run
--record`` writes it (:class:`wmr_formation_ros.records.bag.BagWriter`: rosbag2 MCAP, the
contract topics and types, ``custom_data`` team info, ``/formation/config``).
"""

from dataclasses import dataclass
import math

import numpy as np


@dataclass(frozen=True)
class Robot:
    """Physical truth of the independent robot (SI)."""

    m: float = 6.5          # kg, total
    d: float = 0.02         # m, centre of mass ahead of the axle
    I_G: float = 0.12       # kg m^2, about the centre of mass
    b: float = 0.15         # m, half track
    r: float = 0.08         # m
    n: float = 30.0         # gear ratio
    k_t: float = 0.02       # N m/A, motor
    k_e: float = 0.02       # V s/rad, motor
    R: float = 2.0          # ohm
    J_s: float = 2.0e-5     # kg m^2, wheel spin + n^2 rotor
    c_v: float = 0.01       # N m s/rad, viscous at the wheel
    c_c: float = 0.08       # N m, Coulomb at the wheel
    voltage_limit: float = 12.0

    @property
    def m_eff(self):
        """Mass seen by the forward row, with the spinning wheels."""
        return self.m + 2.0 * self.J_s / self.r ** 2

    @property
    def I_eff(self):
        """Inertia seen by the turning row, about the axle, with the spinning wheels."""
        return self.I_G + self.m * self.d ** 2 + 2.0 * self.J_s * self.b ** 2 / self.r ** 2

    @property
    def K1(self):
        """Torque per volt at the wheel, N m/V."""
        return self.n * self.k_t / self.R

    def identifiable(self, m_weighed=None):
        """
        Return what a fit with the mass held at ``m_weighed`` (default ``m``) must find.

        Only ratios to the effective mass are seen: ``K1``, ``I`` and ``c_c`` scale by
        ``m_weighed / m_eff``; the effective back-EMF per motor is ``k_e + c_v/(n K1)``;
        the coupling is ``-m d`` in the sign of the paper's (7).
        """
        m = self.m if m_weighed is None else m_weighed
        s = m / self.m_eff
        return {'K1': self.K1 * s, 'I': self.I_eff * s, 'b': self.b,
                'K_b': self.k_e + self.c_v / (self.n * self.K1),
                'friction_coulomb': self.c_c * s, 'mcd': -self.m * self.d * s}


# The paper's robot (Table I with corrections.yaml's K_tau): total mass 11 kg, centre of mass
# m_c d / m ahead, inertia about the axle 3.272 kg m^2 (I of (7)); friction at the wheels.
PAPER = Robot(m=11.0, d=10.0 * 0.1 / 11.0, I_G=3.272 - 11.0 * (1.0 / 11.0) ** 2, b=0.4, r=0.25,
              n=62.55, k_t=0.2639, k_e=0.019, R=1.6, J_s=1e-3, c_v=0.5, c_c=0.8,
              voltage_limit=24.0)


def derivative(robot, state, u):
    """``(x, y, phi, v, w)'`` of the independent robot under voltages ``u`` (right, left)."""
    x, y, phi, v, w = state
    rb = robot
    omega = np.array([(v + rb.b * w) / rb.r, (v - rb.b * w) / rb.r])
    tau = (rb.n * rb.k_t * (np.asarray(u) - rb.n * rb.k_e * omega) / rb.R
           - rb.c_v * omega - rb.c_c * np.sign(omega))
    vdot = ((tau[0] + tau[1]) / rb.r + rb.m * rb.d * w * w) / rb.m_eff
    wdot = (rb.b * (tau[0] - tau[1]) / rb.r - rb.m * rb.d * v * w) / rb.I_eff
    return np.array([v * math.cos(phi), v * math.sin(phi), w, vdot, wdot])


def excitation(t, mean=3.0, common=3.0, differential=3.0, band=(0.1, 1.5), period=15.0):
    """Open-loop wheel voltages: forward and turning chirps swept in opposite directions."""
    tau = t % period
    f0, f1 = band
    sweep = (f1 - f0) * tau ** 2 / (2.0 * period)
    up = math.sin(2 * math.pi * (f0 * tau + sweep))
    down = math.sin(2 * math.pi * (f1 * tau - sweep))
    slow = math.sin(2 * math.pi * t / (2.3 * period))   # forward and backward
    c = mean * slow + common * up
    return np.array([c + differential * down, c - differential * down])


def run(robot, duration, command, seed=0, pose_rate=100.0, control_rate=50.0,
        actuation_delay=0.005, noise=(0.003, 0.005), dt=0.0005, start=(0.0, 0.0, 0.0)):
    """
    Drive the robot in simulated real time, from rest at pose ``start`` (x, y, phi).

    ``command(t, pose)`` gives the voltages from the newest received pose (or ``None``).
    Returns ``poses`` [(stamp_s, recv_s, pose)], ``commands`` [(recorder_recv_s, u)]
    and the truth ``trace`` (t, state).
    """
    rng = np.random.default_rng(seed)
    state = np.zeros(5)
    state[:3] = start
    t = 0.0
    next_pose = 0.0
    next_control = 0.003
    pending_pose, pending_cmd = [], []    # (deliver_time, payload)
    applied = np.zeros(2)
    newest = None
    poses, commands, trace = [], [], []
    while t < duration:
        # events due now
        if t >= next_pose:
            z = state[:3] + rng.normal(0.0, [noise[0], noise[0], noise[1]])
            z[2] = (z[2] + math.pi) % (2 * math.pi) - math.pi
            recv = t + rng.uniform(0.004, 0.012)
            pending_pose.append((recv, (t, z)))
            next_pose += 1.0 / pose_rate + rng.normal(0.0, 2e-4)
        for item in [p for p in pending_pose if p[0] <= t]:
            pending_pose.remove(item)
            stamp, z = item[1]
            poses.append((stamp, item[0], z))
            if newest is None or stamp > newest[0]:
                newest = (stamp, z)
        if t >= next_control:
            u = np.clip(command(t, None if newest is None else newest[1]),
                        -robot.voltage_limit, robot.voltage_limit)
            recv = t + rng.uniform(0.001, 0.004)
            commands.append((recv + rng.uniform(-5e-4, 5e-4), u.copy()))
            pending_cmd.append((recv + actuation_delay, u))
            next_control += 1.0 / control_rate + rng.uniform(-0.003, 0.003)
        for item in [c for c in pending_cmd if c[0] <= t]:
            pending_cmd.remove(item)
            applied = item[1]
        trace.append((t, state.copy()))
        k1 = derivative(robot, state, applied)
        k2 = derivative(robot, state + 0.5 * dt * k1, applied)
        k3 = derivative(robot, state + 0.5 * dt * k2, applied)
        k4 = derivative(robot, state + dt * k3, applied)
        state = state + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
    return poses, commands, trace


def write_bag(path, robot_name, poses, commands, files, pose_topic=None, voltage_topic=None,
              t0_ns=1_700_000_000_000_000_000, with_info=True):
    """
    Write a bag as ``wmr-formation run --no-simulator --realtime --record`` does.

    Poses go to ``pose_topic`` (default ``/<robot>/pose``), voltages to
    ``voltage_topic`` (default ``/<robot>/wheel_voltages``); ``None`` lists skip them.
    """
    from wmr_formation_ros.core.geometry import yaw_to_quaternion
    from wmr_formation_ros.interface import contract
    from wmr_formation_ros.records.bag import BagWriter, team_info
    info = team_info('lab', 'default', files, [robot_name], [1.5], [0.0], 'realtime', False,
                     None)
    writer = BagWriter(path, info)
    store = writer.typestore
    types = store.types
    pose_topic = pose_topic or contract.POSE.of(robot_name)
    voltage_topic = voltage_topic or contract.WHEEL_VOLTAGES.of(robot_name)
    events = []
    if poses is not None:
        writer.add(pose_topic, contract.POSE.msgtype, contract.POSE.qos.as_dict())
        for stamp, recv, z in poses:
            ns = t0_ns + int(round(stamp * 1e9))
            q = yaw_to_quaternion(float(z[2]))
            msg = types['geometry_msgs/msg/PoseStamped'](
                header=types['std_msgs/msg/Header'](
                    stamp=types['builtin_interfaces/msg/Time'](sec=ns // 10 ** 9,
                                                               nanosec=ns % 10 ** 9),
                    frame_id='world'),
                pose=types['geometry_msgs/msg/Pose'](
                    position=types['geometry_msgs/msg/Point'](x=float(z[0]), y=float(z[1]),
                                                              z=0.0),
                    orientation=types['geometry_msgs/msg/Quaternion'](
                        x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))))
            events.append((t0_ns + int(round(recv * 1e9)), pose_topic,
                           store.serialize_cdr(msg, contract.POSE.msgtype)))
    if commands is not None:
        writer.add(voltage_topic, contract.WHEEL_VOLTAGES.msgtype,
                   contract.WHEEL_VOLTAGES.qos.as_dict())
        layout = types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
        for recv, u in commands:
            msg = types['std_msgs/msg/Float64MultiArray'](
                layout=layout, data=np.asarray(u, dtype=np.float64))
            events.append((t0_ns + int(round(recv * 1e9)), voltage_topic,
                           store.serialize_cdr(msg, contract.WHEEL_VOLTAGES.msgtype)))
    for ns, topic, raw in sorted(events, key=lambda e: e[0]):
        writer.write(topic, ns, raw)
    writer.close()
    if not with_info:   # a bag of another recorder: no team metadata
        import yaml
        meta_path = path / 'metadata.yaml'
        meta = yaml.safe_load(meta_path.read_text())
        meta['rosbag2_bagfile_information']['custom_data'] = {}
        meta_path.write_text(yaml.safe_dump(meta))


def lab_file(path, robot, robot_name='follower_1', guess=None):
    """
    Write a lab file: the measured mass, wheel geometry, the datasheet motor and guesses.

    ``guess`` scales the parameters a lab does not know well (default: inertia x1.3,
    ``K_tau`` x0.8, ``K_b`` x1.25, friction x2): the nominal model to start from.
    """
    import yaml
    g = {'I': 1.3, 'K_tau': 0.8, 'K_b': 1.25, 'friction': 2.0, **(guess or {})}
    m_w = 0.05 * robot.m
    m_c = robot.m - 2 * m_w
    I_m = 1e-4 * robot.m
    inertia = robot.I_G + robot.m * robot.d ** 2
    I_c = g['I'] * inertia - 2 * I_m - m_c * 0.0 ** 2 - 2 * m_w * robot.b ** 2
    doc = {'/**': {'ros__parameters': {
        'robots': [robot_name], 'control_period': 0.02,
        'voltage_limit': float(robot.voltage_limit),
        'robot': {'b': robot.b, 'd': 0.0, 'm_c': m_c, 'm_w': m_w, 'I_c': float(I_c),
                  'I_m': I_m, 'r': robot.r, 'n': robot.n, 'R_a': robot.R, 'L_a': 0.001,
                  'K_b': robot.k_e * g['K_b'], 'K_tau': robot.k_t * g['K_tau']},
        'plant': {'integrator': 'rk4', 'dt': 0.001, 'force_map': 'derived',
                  'friction_viscous': 0.0, 'friction_coulomb': robot.c_c * g['friction'],
                  'disturbance_amplitude': 0.0, 'disturbance_frequency': 0.0},
        'sensor': {'position_noise_std': 0.003, 'heading_noise_std': 0.005, 'seed': 0}}}}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path
