"""
The topic contract of a formation team: names, message types and QoS (no ROS import).

One home for what docs/hardware.md documents, imported by the nodes (through
:mod:`wmr_formation_ros.ros.qos`, which turns :class:`QoS` into rclpy profiles),
the bringup's recorder, the bag tools (which need no ROS installation) and the tests.

Per-robot topics live in the robot's namespace (``/<robot>/pose``); the leader
reference, ``/clock`` and ``/diagnostics`` are global.  QoS:

* poses are sensor data (best effort, keep last 5, volatile): the newest matters;
* voltages, ground truth and the controller state are reliable, keep last 10;
* the leader reference and ``/clock`` are reliable and *transient local* (latched):
  a subscriber that matches late still receives the newest samples, which removes
  the start-up race of a lockstep run.  Their publishers keep 10 samples so that a
  briefly lagging reliable reader (a recorder) loses none (with depth 1 the writer
  overwrites unacknowledged samples).

That is what the nodes *offer*.  What they *request* (:func:`requested`) is as little
as each mode allows, best effort + volatile where possible, so that a lab's own
publishers match (docs/hardware.md, "QoS: offered / requested").
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class QoS:
    """A quality-of-service profile, ROS-free (history is always keep last ``depth``)."""

    depth: int
    reliable: bool = True
    transient_local: bool = False

    def as_dict(self):
        """``{'reliable', 'transient_local', 'depth'}`` (the form the bag writer takes)."""
        return {'reliable': self.reliable, 'transient_local': self.transient_local,
                'depth': int(self.depth)}


SENSOR_DATA = QoS(depth=5, reliable=False)   # rclpy's qos_profile_sensor_data
RELIABLE = QoS(depth=10)                       # also rclpy's default profile
LATCHED = QoS(depth=10, transient_local=True)


@dataclass(frozen=True)
class Topic:
    """One topic of the contract: name (relative ones are per robot), type, offered QoS."""

    name: str
    msgtype: str
    qos: QoS

    @property
    def per_robot(self):
        """Whether the topic lives in a robot's namespace (relative name)."""
        return not self.name.startswith('/')

    def of(self, robot):
        """Fully qualified name for ``robot`` (``/<robot>/<name>``) of a per-robot topic."""
        if not self.per_robot:
            raise ValueError(f'{self.name} is not a per-robot topic')
        return f'/{robot}/{self.name}'


# per robot (relative names: the node's namespace is the robot)
POSE = Topic('pose', 'geometry_msgs/msg/PoseStamped', SENSOR_DATA)
GROUND_TRUTH = Topic('ground_truth', 'nav_msgs/msg/Odometry', RELIABLE)
WHEEL_VOLTAGES = Topic('wheel_voltages', 'std_msgs/msg/Float64MultiArray', RELIABLE)
CONTROLLER_STATE = Topic('controller_state', 'std_msgs/msg/Float64MultiArray', RELIABLE)
# the same command with the stamp of the pose it answers (issue #19): sensor_msgs/JointState,
# name = (right wheel joint, left wheel joint), effort = (u_right, u_left) in volts; the robot's
# command_guard rejects a stale one by its stamp (Float64MultiArray cannot carry one)
WHEEL_VOLTAGES_STAMPED = Topic('wheel_voltages_stamped', 'sensor_msgs/msg/JointState', RELIABLE)
# global
REFERENCE = Topic('/leader/reference', 'trajectory_msgs/msg/MultiDOFJointTrajectory', LATCHED)
CLOCK = Topic('/clock', 'rosgraph_msgs/msg/Clock', LATCHED)
DIAGNOSTICS = Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', RELIABLE)
MARKERS = Topic('/formation/markers', 'visualization_msgs/msg/MarkerArray', RELIABLE)
# team safety (issue #19): the team stop latch (true = stopped: every follower disarms, the
# leader pauses; false = released, nobody moves until armed again) and the operator heartbeat
TEAM_ESTOP = Topic('/team/estop', 'std_msgs/msg/Bool', QoS(depth=1, transient_local=True))
TEAM_HEARTBEAT = Topic('/team/heartbeat', 'std_msgs/msg/Empty', RELIABLE)
# the team transport of a simulation (issue #21, opt-in: ``follower_team`` with
# ``team_transport: true``): one message per step for the whole team instead of one per robot.
# /team/poses: the poses the simulator measured, joint_names = robots, transforms[i] = robot
# i's pose (z = 0, yaw quaternion), header = the step's stamp and world frame; published only
# while read, as each robot's own ``pose`` is.  /team/wheel_voltages: the commands of the
# followers of one process, name = '<robot>/<right wheel joint>', '<robot>/<left wheel joint>'
# per robot (right first), effort = volts, header.stamp = the pose step answered.
TEAM_POSES = Topic('/team/poses', 'sensor_msgs/msg/MultiDOFJointState', SENSOR_DATA)
TEAM_WHEEL_VOLTAGES = Topic('/team/wheel_voltages', 'sensor_msgs/msg/JointState', RELIABLE)
# written by the bag writer only (the parameter files' contents)
CONFIG = Topic('/formation/config', 'std_msgs/msg/String', QoS(depth=1, transient_local=True))

ROBOT_TOPICS = (POSE, WHEEL_VOLTAGES, CONTROLLER_STATE, GROUND_TRUTH)
BY_NAME = {t.name: t for t in (POSE, GROUND_TRUTH, WHEEL_VOLTAGES, WHEEL_VOLTAGES_STAMPED,
                               CONTROLLER_STATE, REFERENCE, CLOCK, DIAGNOSTICS, MARKERS,
                               CONFIG, TEAM_ESTOP, TEAM_HEARTBEAT, TEAM_POSES,
                               TEAM_WHEEL_VOLTAGES)}

START_SERVICE = '/plant_simulator/start'   # std_srvs/srv/Trigger of a lockstep simulator
# std_srvs/srv/Trigger services of the team_guard node (issue #19)
TEAM_STOP_SERVICE = '/team/stop'         # latch the team stop (publishes true on /team/estop)
TEAM_RELEASE_SERVICE = '/team/release'   # release it (refused while a violation persists)


def pose_source(simulator):
    """Topic whose poses describe the robots: ground truth in simulation, else the pose."""
    return GROUND_TRUTH if simulator else POSE


def robot_topics(robot, simulator=True):
    """
    Per-robot contract topics of ``robot``: ``{full name: Topic}``.

    ``ground_truth`` exists only with the plant simulator.
    """
    return {t.of(robot): t for t in ROBOT_TOPICS if simulator or t is not GROUND_TRUTH}


def topic_of(name):
    """:class:`Topic` of a full name (``/follower_1/pose``, ``/clock``); KeyError if none."""
    if name in BY_NAME:
        return BY_NAME[name]
    leaf = name.rsplit('/', 1)[-1]
    topic = BY_NAME.get(leaf)
    if topic is None or not topic.per_robot:
        raise KeyError(f'{name} is not a topic of the contract')
    return topic


# -- what the nodes request ---------------------------------------------------
# A subscription matches a publisher that offers at least what it requests
# (reliable >= best effort, transient local >= volatile).  Requesting best effort +
# volatile therefore matches every publisher a lab may have: a planner's default
# (reliable, volatile), a latched leader, a sensor-data mocap.  A mode that needs more
# requests it, says so at start-up and reports every publisher it refuses
# (:class:`wmr_formation_ros.ros.graph_report.IncompatibleQoS`).
ANY_PUBLISHER = QoS(depth=10, reliable=False)


@dataclass(frozen=True)
class Request:
    """What a node's subscription requests on a topic (:attr:`qos`) and :attr:`why`."""

    topic: Topic
    qos: QoS
    why: str

    @property
    def accepts_any(self):
        """Whether every publisher matches (best effort, volatile)."""
        return not self.qos.reliable and not self.qos.transient_local


_REQUESTS = {
    # (topic name, lockstep) -> (QoS, why)
    (POSE.name, False): (SENSOR_DATA, 'the newest pose matters'),
    (POSE.name, True): (SENSOR_DATA, 'the simulator re-sends a lost pose'),
    (REFERENCE.name, False): (ANY_PUBLISHER, 'the reference streams at the leader rate and '
                              'the next sample replaces a lost one (extrapolation)'),
    (REFERENCE.name, True): (LATCHED, 'lockstep waits for the reference of every step, and '
                             'the first one is published before every follower matched the '
                             'leader (it must be latched and none may be lost)'),
    (CLOCK.name, False): (ANY_PUBLISHER, "rclpy's own time source requests best effort too"),
    (CLOCK.name, True): (LATCHED, 'lockstep: a lost /clock tick stalls the step, and the '
                         'first one is sent before the leader may have matched the simulator'),
    (WHEEL_VOLTAGES.name, False): (ANY_PUBLISHER, 'the newest command is held (zero-order '
                                   'hold) and a command time-out brakes'),
    (WHEEL_VOLTAGES.name, True): (RELIABLE, 'lockstep waits for one command per robot '
                                  'and step'),
    (GROUND_TRUTH.name, False): (ANY_PUBLISHER, 'only displayed'),
    (DIAGNOSTICS.name, False): (QoS(depth=100, reliable=False),
                                'the leader reads the states of a whole team'),
    (TEAM_ESTOP.name, False): (QoS(depth=1, transient_local=True),
                               'a node that starts after a team stop must still see it: '
                               'the stop latch needs a reliable, transient-local publisher'),
    (TEAM_HEARTBEAT.name, False): (ANY_PUBLISHER, 'only its arrival time counts'),
    (TEAM_POSES.name, False): (SENSOR_DATA, 'the newest poses matter'),
    (TEAM_POSES.name, True): (SENSOR_DATA, 'the simulator re-sends lost poses'),
    (TEAM_WHEEL_VOLTAGES.name, False): (ANY_PUBLISHER, 'as wheel_voltages'),
    (TEAM_WHEEL_VOLTAGES.name, True): (RELIABLE, 'lockstep waits for one command per robot '
                                       'and step'),
    (WHEEL_VOLTAGES_STAMPED.name, False): (ANY_PUBLISHER, 'a stale command is rejected by '
                                           'its stamp; the newest one is held'),
}


def requested(topic, lockstep=False):
    """
    Return the :class:`Request` of a node's subscription to ``topic`` (a :class:`Topic`).

    ``lockstep`` selects the lockstep simulation's request where it differs; a topic
    without a lockstep entry requests what it requests in real time.
    """
    key = (topic.name, bool(lockstep))
    qos, why = _REQUESTS.get(key) or _REQUESTS[(topic.name, False)]
    return Request(topic, qos, why)
