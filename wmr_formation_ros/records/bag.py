"""
rosbag2 (MCAP) recordings of a formation run, written and read with ``rosbags``.

No ROS installation is needed.  A bag written by ``wmr-formation run --record`` holds
the contract topics as serialized CDR with the receive time as the bag timestamp (a
topic that ``--remap`` moved under its real name), and in ``metadata.yaml``
``custom_data[TEAM_KEY]`` a JSON document describing the team (:func:`team_info`):
robots, formation vectors, mode, the parameter files' paths and, per robot, the
recorded name of each contract topic (``topics``, read by :func:`topic_names`);
the files' *contents* are in one ``/formation/config`` message (``std_msgs/String``,
JSON ``{"team": ..., "files": {path: text}}``, offered transient local) written at
the start of the bag.  :func:`read_series` turns a bag back into the series dict of
:func:`wmr_formation_ros.core.simulation.simulate`, so the offline and the ROS runs
share one metrics (:func:`core.metrics.compute_metrics`) and one plotting
(:func:`plotting.plot_run`) code path.

Time base: the header stamps of ``/<robot>/ground_truth`` (``/<robot>/pose`` without
simulator, or where a remap put it) of the first robot; ``t`` = stamp - first stamp.
Other robots, the leader reference (extrapolated to the stamp) and the controller
state are taken at the newest stamp not after each step.  ``wheel_voltages`` carry no stamp: in
lockstep the message answering step k is found with the follower's controller state
(:func:`lockstep_voltages`: a bag may have lost messages, so the k-th message is not
step k's in general); in real time the voltage held over step k is the newest
received before the ground truth of step k+1.  True errors are ``e = h(p, rho,
theta) - p_leader`` (eq. (9)) with the bag's formation vectors.  What the bag does not hold is NaN.
"""

import json
from pathlib import Path
import time

import numpy as np
import yaml

from ..core.geometry import quaternion_to_yaw
from ..core.reference import held_references, hold_index
from ..core.series import derive, unknown
from ..core.timing import stamp_ns
from ..interface import contract
from ..interface.diagnostics import INDEX, SERIES_FIELDS, SIZE, state_at
from ..interface.remaps import parse_remap, robot_topics

TEAM_KEY = 'wmr_formation_ros/team'


def team_info(config, variant, files, robots, rho, theta, mode, simulator, duration,
              topics=None, remaps=()):
    """
    JSON-able description of a team, stored in the bag's ``custom_data``.

    ``topics`` is ``{robot: {contract name: recorded topic}}``
    (:func:`wmr_formation_ros.interface.remaps.team_topics`): a remapped topic is recorded under
    its real name, and the readers find it here (:func:`topic_names`); ``remaps`` the
    ``ROBOT:FROM:=TO`` texts the run was given.
    """
    info = {'config': str(config), 'variant': variant, 'files': [str(f) for f in files],
            'robots': list(robots),
            'rho': [float(r) for r in rho], 'theta': [float(t) for t in theta],
            'mode': mode, 'simulator': bool(simulator), 'duration': duration}
    if topics is not None:
        info['topics'] = {r: dict(names) for r, names in topics.items()}
    if remaps:
        info['remaps'] = [str(r) for r in remaps]
    return info


class BagWriter:
    """Thin wrapper of ``rosbags.rosbag2.Writer`` (version 9 = Jazzy, MCAP storage)."""

    def __init__(self, path, info):
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import get_typestore, Stores
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.set_custom_data(TEAM_KEY, json.dumps(info))
        self.writer.open()
        self.connections = {}
        self.counts = {}
        # the parameter files themselves, as one latched message at the start
        contents = {}
        for name in info['files']:
            try:
                contents[name] = Path(name).read_text()
            except OSError:
                contents[name] = None
        String = self.typestore.types['std_msgs/msg/String']
        config = contract.CONFIG
        self.add(config.name, config.msgtype, config.qos.as_dict())
        self.write(config.name, time.time_ns(), self.typestore.serialize_cdr(
            String(data=json.dumps({'team': info, 'files': contents})), config.msgtype))

    def add(self, topic, msgtype, qos=None):
        """Add a topic; ``qos`` is a dict (see :func:`rosbags_qos`) of the offered QoS."""
        if topic not in self.connections:
            profiles = [rosbags_qos(**qos)] if qos else []
            self.connections[topic] = self.writer.add_connection(
                topic, msgtype, typestore=self.typestore, offered_qos_profiles=profiles)
            self.counts[topic] = 0
        return self.connections[topic]

    def write(self, topic, timestamp_ns, data):
        """Write serialized CDR ``data`` received at ``timestamp_ns``."""
        self.writer.write(self.connections[topic], int(timestamp_ns), data)
        self.counts[topic] += 1

    def close(self):
        """Finish the bag (writes ``metadata.yaml``)."""
        self.writer.close()


def rosbags_qos(reliable=True, transient_local=False, depth=10):
    """``rosbags`` QoS profile; infinite durations as rosbag2 writes them."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)
    infinite = QosTime(9223372036, 854775807)
    return Qos(QosHistory.KEEP_LAST, depth,
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               infinite, infinite, QosLiveliness.AUTOMATIC, infinite, False)


def read_info(path):
    """Team description stored in a bag (``custom_data``), or ``None``."""
    meta = yaml.safe_load((Path(path) / 'metadata.yaml').read_text())
    custom = meta['rosbag2_bagfile_information'].get('custom_data') or {}
    return json.loads(custom[TEAM_KEY]) if TEAM_KEY in custom else None


def read_messages(path, topics=None):
    """Return ``{topic: [(receive_ns, msg), ...]}`` of a bag, deserialized."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    out = {}
    with Reader(Path(path)) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        for conn, timestamp, raw in reader.messages(connections=conns):
            out.setdefault(conn.topic, []).append(
                (timestamp, store.deserialize_cdr(raw, conn.msgtype)))
    return out


def _ns(stamp):
    return stamp_ns(stamp.sec, stamp.nanosec)


def _yaw(q):
    return float(quaternion_to_yaw([q.x, q.y, q.z, q.w]))


def _pose(msg):
    """Return the ``Pose`` of a PoseStamped, an Odometry or a PoseWithCovarianceStamped."""
    pose = msg.pose
    return pose.pose if hasattr(pose, 'pose') else pose


def _held(src_ns, values, query_ns, width):
    idx = hold_index(src_ns, query_ns)
    out = np.full((len(query_ns), width), np.nan)
    ok = idx >= 0
    if len(values):
        out[ok] = np.asarray(values, dtype=float)[idx[ok]]
    return out


def _leader(references, stamps):
    """Leader pose, velocity, acceleration at each stamp (extrapolated newest reference)."""
    parsed = {}
    for _recv, msg in references:
        point = msg.points[0]
        tr, vel, acc = point.transforms[0], point.velocities[0], point.accelerations[0]
        parsed[_ns(msg.header.stamp)] = (
            [tr.translation.x, tr.translation.y, _yaw(tr.rotation)],
            [vel.linear.x, vel.linear.y, vel.angular.z],
            [acc.linear.x, acc.linear.y, acc.angular.z])
    ref_ns = sorted(parsed)
    rows = [parsed[k] for k in ref_ns]
    return held_references(ref_ns, *(np.array([r[j] for r in rows], dtype=float).reshape(-1, 3)
                                     for j in range(3)), stamps)


def read_series(path):
    """Return ``(series, info)`` of a bag: the series of ``simulate()`` and the team."""
    info = read_info(path)
    if info is None:
        raise ValueError(f'{path}: no {TEAM_KEY!r} in custom_data (not recorded by '
                         'wmr-formation run)')
    msgs = read_messages(path)
    robots = info['robots']
    rho, theta = np.array(info['rho']), np.array(info['theta'])
    source = contract.pose_source(info['simulator']).name
    names = {robot: topic_names(info, robot) for robot in robots}   # remapped: real names

    def samples(robot):
        rows = []
        for recv, msg in msgs.get(names[robot][source], []):
            pose = _pose(msg)
            v = ([msg.twist.twist.linear.x, msg.twist.twist.angular.z]
                 if source == 'ground_truth' else [np.nan, np.nan])
            rows.append((_ns(msg.header.stamp), recv,
                         [pose.position.x, pose.position.y, _yaw(pose.orientation)], v))
        rows.sort(key=lambda r: r[0])
        return rows

    base = samples(robots[0])
    if not base:
        raise ValueError(f'{path}: no {names[robots[0]][source]} messages')
    stamps = np.array([r[0] for r in base], dtype=np.int64)
    n, steps = len(robots), len(stamps)
    pose = np.full((steps, n, 3), np.nan)
    v = np.full((steps, n, 2), np.nan)
    u = np.full((steps, n, 2), np.nan)
    series = unknown(steps, n, keys=tuple(SERIES_FIELDS))   # what controller_state carries
    measured = np.full((steps, n, 3), np.nan)
    for i, robot in enumerate(robots):
        rows = base if i == 0 else samples(robot)
        src = [r[0] for r in rows]
        pose[:, i] = _held(src, [r[2] for r in rows], stamps, 3)
        v[:, i] = _held(src, [r[3] for r in rows], stamps, 2)
        measured_rows = [(_ns(m.header.stamp), [_pose(m).position.x, _pose(m).position.y,
                                                _yaw(_pose(m).orientation)])
                         for _r, m in msgs.get(names[robot]['pose'], [])]
        measured_rows.sort(key=lambda r: r[0])
        measured[:, i] = _held([r[0] for r in measured_rows], [r[1] for r in measured_rows],
                               stamps, 3)
        volts = msgs.get(names[robot]['wheel_voltages'], [])
        values = [list(m.data)[:2] for _r, m in volts]
        state = [list(m.data) for _r, m in msgs.get(names[robot]['controller_state'], [])
                 if len(m.data) == SIZE]
        if info['mode'] == 'lockstep':
            # the voltage answering each stamp (lost messages: not the k-th message)
            timed = [r for r in state if np.isfinite(r[INDEX['t']])]
            step_ns, step_u, _period = lockstep_voltages(
                np.array(src, dtype=np.int64), values,
                [int(round(r[INDEX['t']] * 1e9)) for r in timed],
                [[r[INDEX['u_r']], r[INDEX['u_l']]] for r in timed])
            if len(step_ns):
                k = np.searchsorted(step_ns, stamps).clip(0, len(step_ns) - 1)
                hit = step_ns[k] == stamps
                u[hit, i] = step_u[k[hit]]
        else:
            # voltage held over step k: newest received before step k+1 was received
            recv_next = np.array([r[1] for r in rows[1:]] + [np.iinfo(np.int64).max],
                                 dtype=np.int64)
            recv_next = recv_next[hold_index(src, stamps).clip(0)]
            u[:, i] = _held([r for r, _m in volts], values, recv_next - 1, 2)
        if state:
            for key, values in state_at(state, stamps).items():
                series[key][:, i] = values
    leader, leader_dot, leader_ddot = _leader(msgs.get(contract.REFERENCE.name, []), stamps)
    series.update(t=(stamps - stamps[0]) * 1e-9, stamp_ns=stamps, pose=pose,
                  pose_measured=measured, v=v, u=u, leader=leader, leader_dot=leader_dot,
                  leader_ddot=leader_ddot)
    series.update(derive(pose, v, leader, rho, theta))
    return series, info


def load_any(path):
    """Series, robots and a title of a bag directory or an offline result directory."""
    path = Path(path)
    if (path / 'metadata.yaml').exists():
        series, info = read_series(path)
        title = f"{info['config']} ({info['variant']}), {info['mode']}, bag {path.name}"
        return series, info['robots'], title
    if (path / 'series.npz').exists():
        from .results import load_series
        series = load_series(path)
        robots = [str(r) for r in series.pop('robots', [])]
        if not robots:
            meta = json.loads((path / 'metrics.json').read_text())
            robots = [f['name'] for f in meta['followers']]
        return series, robots, f'result {path.name}'
    raise FileNotFoundError(f'{path}: neither a rosbag2 directory (metadata.yaml) nor a '
                            'result directory (series.npz)')


def parse_topic_flag(text):
    """Parse ``ROBOT:=TOPIC`` (``--pose-topic follower_1:=/mocap/rb1/pose``); ValueError."""
    robot, sep, topic = str(text).partition(':=')
    if not (sep and robot.strip('/') and topic.startswith('/')):
        raise ValueError(f'a topic is ROBOT:=/TOPIC (e.g. follower_1:=/vrpn_mocap/robot1/pose), '
                         f'not {text!r}')
    return robot.strip('/'), topic


def topic_names(info, robot, pose_topics=None, voltage_topics=None):
    """
    Pose and voltage topics of ``robot``: a flag, else the bag's team info, else the contract.

    The team info may name them as ``info['topics'][robot] = {'pose': ..,
    'wheel_voltages': ..}`` (what ``wmr-formation run`` records: the real names) or as
    remaps ``info['remaps'] = ['ROBOT:pose:=/TOPIC', ...]`` (the form of
    ``wmr-formation run --remap``, resolved as rcl does:
    :func:`wmr_formation_ros.interface.remaps.resolve`); ``topics`` wins.
    """
    info = info or {}
    remaps = [parse_remap(text) for text in info.get('remaps', []) or []]
    names = robot_topics(robot, remaps, simulator=True)
    names.update((info.get('topics') or {}).get(robot, {}))
    if pose_topics and robot in pose_topics:
        names['pose'] = pose_topics[robot]
    if voltage_topics and robot in voltage_topics:
        names['wheel_voltages'] = voltage_topics[robot]
    return names


def read_tracks(paths, robots=None, pose_topics=None, voltage_topics=None, source='pose'):
    """
    Raw per-robot poses and voltages of one run, possibly split over several bags.

    Parameters
    ----------
    paths : sequence of path
        Bag directories of one run (one robot's topics may be in one bag and another's
        in a second; messages of all bags are merged).
    robots : sequence of str, optional
        Robots to read (default: the team info's, else the robots the flags name).
    pose_topics, voltage_topics : dict, optional
        ``{robot: topic}`` overriding the team info and the contract names.
    source : {'pose', 'ground_truth'}
        Poses to read.

    Returns
    -------
    dict
        ``info`` (the first team info found, or ``None``), ``files`` (parameter file
        texts from ``/formation/config``), ``robots``, and per robot in ``tracks``:
        ``stamp_ns`` (K,) header stamps, ``recv_ns`` (K,), ``pose`` (K, 3),
        ``u_recv_ns`` (M,), ``u`` (M, 2), the package follower's
        ``controller_state`` rows as ``state_t_ns`` (L,) (the stamp of the pose each
        answered) and ``state_u`` (L, 2) (the voltages it published; empty without
        that topic), and the topic names used.

    """
    infos = [read_info(p) for p in paths]
    info = next((i for i in infos if i), None)
    if robots is None:
        robots = []
        for i in infos:
            robots += [r for r in (i or {}).get('robots', []) if r not in robots]
        robots += [r for r in list(pose_topics or {}) + list(voltage_topics or {})
                   if r not in robots]
    files = {}
    for p in paths:
        msgs = read_messages(p, [contract.CONFIG.name]).get(contract.CONFIG.name)
        if msgs and not files:
            files = json.loads(msgs[0][1].data).get('files', {})
    wanted = {r: topic_names(info, r, pose_topics, voltage_topics) for r in robots}
    topics = {t for names in wanted.values() for t in names.values()}
    msgs = {}
    for p in paths:
        for topic, rows in read_messages(p, topics).items():
            msgs.setdefault(topic, []).extend(rows)
    tracks = {}
    for robot, names in wanted.items():
        rows = []
        for recv, msg in msgs.get(names[source], []):
            pose = _pose(msg)
            rows.append((_ns(msg.header.stamp), recv,
                         [pose.position.x, pose.position.y, _yaw(pose.orientation)]))
        rows.sort(key=lambda r: (r[0], r[1]))
        volts = sorted(((recv, list(m.data)[:2]) for recv, m in
                        msgs.get(names['wheel_voltages'], []) if len(m.data) >= 2),
                       key=lambda r: r[0])
        states = sorted((int(round(m.data[INDEX['t']] * 1e9)),
                         [m.data[INDEX['u_r']], m.data[INDEX['u_l']]])
                        for _recv, m in msgs.get(names['controller_state'], [])
                        if len(m.data) == SIZE and np.isfinite(m.data[INDEX['t']]))
        tracks[robot] = {
            'state_t_ns': np.array([r[0] for r in states], dtype=np.int64),
            'state_u': np.array([r[1] for r in states], dtype=float).reshape(-1, 2),
            'stamp_ns': np.array([r[0] for r in rows], dtype=np.int64),
            'recv_ns': np.array([r[1] for r in rows], dtype=np.int64),
            'pose': np.array([r[2] for r in rows], dtype=float).reshape(-1, 3),
            'u_recv_ns': np.array([r[0] for r in volts], dtype=np.int64),
            'u': np.array([r[1] for r in volts], dtype=float).reshape(-1, 2),
            'topics': {'pose': names[source], 'wheel_voltages': names['wheel_voltages']}}
    return {'info': info, 'files': files, 'robots': list(robots), 'tracks': tracks}


def lockstep_voltages(pose_ns, u, state_t_ns=(), state_u=()):
    """
    Return the voltage held over each step of a lockstep record, NaN where unknown.

    In lockstep the simulator holds the voltage that answers the poses of step ``k``
    over step ``k``.  The bag may have lost messages of any topic (a recorder that
    falls behind drops them), so the ``j``-th ``wheel_voltages`` message is *not* the
    voltage of step ``j`` in general.  The steps are taken from the pose stamps
    (``pose_ns``, the period their most common difference); the package follower's
    ``controller_state`` rows give the voltage answering each stamp directly (field
    ``t`` and ``u_r``, ``u_l``: the published voltages, bit-identical to the
    message); a ``wheel_voltages`` message equal to such a row is anchored to its
    step, and the unanchored messages between two anchors fill the steps between
    them that have no state row, in order, only if their number equals the number
    of those steps.  Without any state
    row the messages are paired with the steps in order only if none is missing
    (as many messages as steps).

    Returns
    -------
    (ndarray, ndarray, int)
        Step stamps ``(K,)`` ns (every step from the first pose stamp to the last),
        voltages ``(K, 2)`` (NaN: not known) and the period, ns.

    """
    pose_ns = np.unique(np.asarray(pose_ns, dtype=np.int64))
    u = np.asarray(u, dtype=float).reshape(-1, 2)
    if len(pose_ns) < 2:
        return pose_ns, np.full((len(pose_ns), 2), np.nan), 0
    diffs = np.diff(pose_ns)
    values, counts = np.unique(diffs // 1000, return_counts=True)
    period = int(values[counts.argmax()]) * 1000
    close = np.abs(diffs - period) <= 1000
    period = int(round(np.mean(diffs[close]))) if close.any() else period
    first = pose_ns[0]
    count = int(round((pose_ns[-1] - first) / period)) + 1
    steps = first + period * np.arange(count, dtype=np.int64)
    out = np.full((count, 2), np.nan)

    def step_of(ns):
        k = np.round((np.asarray(ns, dtype=np.int64) - first) / period).astype(int)
        ok = (k >= 0) & (k < count) & (np.abs(first + k * period - ns) <= period // 4)
        return k, ok

    state_t_ns = np.asarray(state_t_ns, dtype=np.int64)
    state_u = np.asarray(state_u, dtype=float).reshape(-1, 2)
    if len(state_t_ns):
        k, ok = step_of(state_t_ns)
        out[k[ok]] = state_u[ok]
        lookup = {}
        for kk, row in zip(k[ok], state_u[ok]):
            lookup.setdefault((float(row[0]), float(row[1])), []).append(int(kk))
        anchor = np.full(len(u), -1)
        last = -1
        for j, row in enumerate(u):
            cands = [kk for kk in lookup.get((float(row[0]), float(row[1])), []) if kk > last]
            if cands:
                anchor[j] = last = cands[0]
        known = np.flatnonzero(anchor >= 0)
        for a, b in zip(known[:-1], known[1:]):
            # an unanchored message between two anchors answers a step without a state row
            gap = [kk for kk in range(anchor[a] + 1, anchor[b]) if np.isnan(out[kk, 0])]
            if b - a > 1 and len(gap) == b - a - 1:
                out[gap] = u[a + 1:b]
    elif len(u) == count and np.all(np.diff(pose_ns) == period):
        out[:] = u
    return steps, out, period
