"""
``wmr-formation run``: bring a formation team up as ROS 2 processes, watch, record, report.

The team (:func:`wmr_formation_ros.team.team_specs`) runs as one process per node on an
isolated ROS domain (a free random ``ROS_DOMAIN_ID`` in 1..101 unless given, with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).  The bringup process itself runs one
rclpy node that

* shows the progress (simulated time and the worst formation error ``||e_i||``, from
  ``/<robot>/ground_truth`` -- or ``pose`` without simulator -- and the leader
  reference);
* with ``--record DIR`` writes every contract topic as received (serialized CDR,
  receive time as timestamp) into a rosbag2 MCAP bag (:class:`bag.BagWriter`).
  Without recording it subscribes only to what the progress display needs
  (nothing with ``--no-progress``; it then waits for the team through the ROS
  graph), and passively: depth 1, never dispatched by the executor, the newest
  sample is taken when the progress is shown (four times a second), so the
  monitor costs the team almost no CPU.

At the end (the simulator reached ``duration``, the wall-clock ``duration`` passed
without simulator, or Ctrl-C) every child gets SIGINT (followers publish zero
voltages, the simulator writes its record), then SIGTERM and SIGKILL after a timeout.
``metrics.json`` + ``series.npz`` (:func:`results.save_run`), ``fig5.png``,
``overview.png`` and the Table II-style summary follow.  The series come from the
simulator's record (its ground truth), completed by the bag's controller state if any;
without simulator from the bag (one is recorded into ``OUTPUT/bag`` if not asked for).
"""

import importlib
import os
from pathlib import Path
import random
import signal
import socket
import subprocess
import sys
import time

import numpy as np

from . import contract
from .bag import BagWriter, read_series, SERIES_UNKNOWN, team_info
from .core.formation import output
from .core.metrics import compute_metrics
from .results import format_summary, save_run
from .team import load, replicated_file, team_specs, VISUALIZER

REFERENCE, CLOCK = contract.REFERENCE.name, contract.CLOCK.name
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


def child_env(domain_id, log_dir, base=None):
    """Environment of the team's processes: isolated domain, localhost discovery."""
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_LOCALHOST_ONLY', None)
    env.pop('ROS_STATIC_PEERS', None)
    env.setdefault('ROS_LOG_DIR', str(log_dir))
    if not env.get('AMENT_PREFIX_PATH'):
        env['AMENT_PREFIX_PATH'] = sys.prefix
    env['PYTHONUNBUFFERED'] = '1'
    return env


class Child:
    """One started node process; output to ``<log_dir>/<tag>.log``."""

    def __init__(self, spec, env, log_dir):
        self.spec = spec
        tag = spec.fqn.strip('/').replace('/', '.')
        self.log_path = Path(log_dir) / f'{tag}.log'
        self.log = open(self.log_path, 'w')
        self.proc = subprocess.Popen(spec.command(), env=env, stdout=self.log,
                                     stderr=subprocess.STDOUT, start_new_session=True)

    def signal(self, sig):
        """Send ``sig`` to the child's process group (if it still runs)."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass

    def tail(self, lines=15):
        """Last lines of the child's output."""
        self.log.flush()
        return '\n'.join(self.log_path.read_text().splitlines()[-lines:])


def message_class(msgtype):
    """Message class of ``pkg/msg/Type`` (without rosidl_runtime_py)."""
    package, _msg, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


class Monitor:
    """The bringup's rclpy node: progress from the topics, optional bag recording."""

    def __init__(self, domain_id, robots, rho, theta, simulator, lockstep, bag=None,
                 progress=True):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.serialization import deserialize_message
        from rclpy.signals import SignalHandlerOptions
        self.rclpy, self.deserialize = rclpy, deserialize_message
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(domain_id),
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('formation_bringup', context=self.context)
        try:  # the recorder must keep up with a lockstep team: the faster executor
            from rclpy.experimental import EventsExecutor
            self.executor = EventsExecutor(context=self.context)
        except ImportError:  # pragma: no cover - older rclpy
            self.executor = SingleThreadedExecutor(context=self.context)
        self.last_receipt = time.monotonic()
        self.executor.add_node(self.node)
        # without a bag, subscriptions live on a node no executor spins (taken on demand)
        self.passive = None if bag is not None else rclpy.create_node(
            'formation_bringup_progress', context=self.context,
            enable_rosout=False, start_parameter_services=False)
        self.robots, self.rho, self.theta = list(robots), np.asarray(rho), np.asarray(theta)
        self.bag = bag
        self.source = contract.pose_source(simulator).name
        self.latest = {}
        self.first_stamp = None
        topics = {}
        # wheel voltages first: within one wait the executor takes them before the
        # ground truth of the next step (bag.read_series aligns by receive order)
        for robot in self.robots:
            for name, topic in sorted(contract.robot_topics(robot, simulator).items(),
                                      key=lambda kv: kv[1] is not contract.WHEEL_VOLTAGES):
                topics[name] = (topic, topic is contract.CONTROLLER_STATE)
        for topic in (contract.REFERENCE, contract.CLOCK):
            topics[topic.name] = (topic, False)
        topics[contract.DIAGNOSTICS.name] = (contract.DIAGNOSTICS, True)
        self.topics = topics
        self.subscriptions = {}
        if self.passive is not None:   # only what status() reads, if anything
            self.wanted = {REFERENCE} | {f'/{r}/{self.source}' for r in self.robots} \
                if progress else set()
        else:
            self.wanted = set(topics)
        for topic in topics:
            if topic != CLOCK:
                self.subscribe(topic)

    def subscribe(self, topic):
        """Subscribe (raw: serialized CDR) to one of the recorded topics."""
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from .ros.qos import profile as rclpy_profile
        if topic not in self.wanted:
            return
        spec, lazy = self.topics[topic]
        profile = rclpy_profile(spec.qos)
        latched = profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        # deep reader history: a busy recorder must not overwrite unread samples
        sub_qos = QoSProfile(depth=1000, reliability=profile.reliability,
                             durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                         else DurabilityPolicy.VOLATILE))
        if self.passive is not None:
            self.subscriptions[topic] = self.passive.create_subscription(
                message_class(spec.msgtype), topic, lambda _data: None, QoSProfile(
                    depth=1, reliability=profile.reliability, durability=sub_qos.durability),
                raw=True)
            return
        if self.bag is not None and not lazy:
            self.bag.add(topic, spec.msgtype, spec.qos.as_dict())
        self.subscriptions[topic] = self.node.create_subscription(
            message_class(spec.msgtype), topic,
            lambda data: self._on_raw(topic, spec, lazy, data), sub_qos, raw=True)

    def start_simulator(self, stop, timeout=30.0):
        """Call the lockstep simulator's ``~/start`` and wait for the answer."""
        from std_srvs.srv import Trigger
        client = self.node.create_client(Trigger, contract.START_SERVICE)
        deadline = time.monotonic() + timeout
        while not client.service_is_ready():
            if stop['count'] or time.monotonic() > deadline:
                raise RuntimeError('/plant_simulator/start is not available')
            self.spin(0.05)
        future = client.call_async(Trigger.Request())
        while not future.done():
            if stop['count'] or time.monotonic() > deadline:
                raise RuntimeError('/plant_simulator/start did not answer')
            self.spin(0.05)
        self.node.destroy_client(client)

    def matched(self, topics):
        """Return whether every topic of ``topics`` has a (matched) publisher."""
        return all(self.subscriptions[t].get_publisher_count() > 0 if t in self.subscriptions
                   else self.node.count_publishers(t) > 0 for t in topics)

    def drain(self, quiet=0.5, timeout=15.0):
        """Spin until no message arrived for ``quiet`` s (the recorder catches up)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and time.monotonic() - self.last_receipt < quiet:
            self.spin(0.05)

    def _on_raw(self, topic, spec, lazy, data):
        self.last_receipt = time.monotonic()
        if self.bag is not None:
            if lazy:
                self.bag.add(topic, spec.msgtype, spec.qos.as_dict())
            self.bag.write(topic, time.time_ns(), data)
        self.latest[topic] = data

    def spin(self, seconds):
        """Process callbacks for about ``seconds``."""
        deadline = time.monotonic() + seconds
        while True:
            left = deadline - time.monotonic()
            self.executor.spin_once(timeout_sec=max(0.0, min(0.05, left)))
            if time.monotonic() >= deadline:
                return

    def _take_newest(self):
        """Passive subscriptions: take the newest sample of each into ``latest``."""
        if self.passive is None:
            return
        for topic, sub in self.subscriptions.items():
            with sub.handle:
                while True:
                    taken = sub.handle.take_message(sub.msg_type, True)
                    if taken is None:
                        break
                    self.latest[topic] = taken[0]

    def status(self):
        """Return ``(simulated seconds, max ||e_i||)`` from the newest messages, or None."""
        self._take_newest()
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry
        from trajectory_msgs.msg import MultiDOFJointTrajectory
        from .ros.conversions import msg_to_reference, time_to_ns
        raw = [self.latest.get(f'/{r}/{self.source}') for r in self.robots]
        if raw[0] is None:
            return None
        cls = Odometry if self.source == 'ground_truth' else PoseStamped
        msgs = [self.deserialize(d, cls) if d is not None else None for d in raw]
        stamp = time_to_ns(msgs[0].header.stamp)
        if self.first_stamp is None:
            self.first_stamp = stamp
        t = (stamp - self.first_stamp) * 1e-9
        if REFERENCE not in self.latest:
            return t, float('nan')
        _s, _f, ref = msg_to_reference(self.deserialize(self.latest[REFERENCE],
                                                        MultiDOFJointTrajectory))
        poses = np.full((len(self.robots), 3), np.nan)
        for i, msg in enumerate(msgs):
            if msg is None:
                continue
            pose = msg.pose.pose if cls is Odometry else msg.pose
            q = pose.orientation
            yaw = np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
            poses[i] = pose.position.x, pose.position.y, yaw
        e = output(poses, self.rho, self.theta) - ref.p[:2]
        return t, float(np.nanmax(np.linalg.norm(e, axis=1)))

    def close(self):
        """Destroy the node and shut its context down."""
        self.executor.shutdown()
        if self.passive is not None:
            self.passive.destroy_node()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def _wait_for(monitor, children, topics, stop, timeout=60.0):
    """Spin until ``topics`` have publishers; RuntimeError if a child dies or timeout."""
    deadline = time.monotonic() + timeout
    while not monitor.matched(topics) and not stop['count']:
        dead = [c for c in children if c.proc.poll() is not None]
        if dead:
            raise RuntimeError(f'{dead[0].spec.fqn} exited with {dead[0].proc.returncode}:\n'
                               f'{dead[0].tail()}')
        if time.monotonic() > deadline:
            missing = [t for t in topics if not monitor.matched([t])]
            raise RuntimeError(f'no publisher on {missing} after {timeout} s')
        monitor.spin(0.05)


def stop_children(children, monitor=None, timeout=STOP_TIMEOUT):
    """SIGINT every child, then SIGTERM and SIGKILL after ``timeout``; return exit codes."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        for child in children:
            child.signal(sig)
        deadline = time.monotonic() + timeout
        while any(c.proc.poll() is None for c in children) and time.monotonic() < deadline:
            if monitor is not None:
                monitor.spin(0.05)
            else:
                time.sleep(0.05)
        if all(c.proc.poll() is not None for c in children):
            break
    codes = []
    for child in children:
        try:
            codes.append(child.proc.wait(5))
        except subprocess.TimeoutExpired:
            codes.append(None)
        child.log.close()
    return codes


def _merge_controller_state(series, extra):
    """Fill the record's unknown internal signals from a bag's series (same steps)."""
    if extra is None or len(extra['t']) < len(series['t']):
        return series
    k = len(series['t'])
    if not np.allclose(extra['t'][:k], series['t'], atol=1e-6):
        return series
    for key in SERIES_UNKNOWN:
        if np.isfinite(extra[key][:k]).any():
            series[key] = extra[key][:k]
    return series


def run(config, variant='default', duration=None, lockstep=True, simulator=True,
        record=None, output_dir='results/run', domain_id=None, extra=(), visualize=False,
        progress=True, stream=sys.stdout, followers=None, followers_per_process=1,
        executor=None):
    """
    Bring the team up, run, stop, write the results; return the exit status.

    ``followers`` grows the team (:func:`team.replicated_file`, written into
    ``output_dir``); ``followers_per_process`` hosts that many followers per
    ``follower_team`` process; ``executor`` (``events`` | ``single``) sets the
    nodes' ``WMR_FORMATION_EXECUTOR``.
    """
    from .ros.record import load_series as load_record
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    log_dir = output_dir / 'logs'
    log_dir.mkdir(exist_ok=True)
    extra = list(extra)
    if followers:
        extra.append(str(replicated_file(config, followers, output_dir /
                                         f'team_{int(followers)}.yaml', variant, extra)))
    files, scenario = load(config, variant, extra)
    robots = scenario.robots
    rho, theta = scenario.formation()
    duration = scenario.duration if duration is None else float(duration)
    record_npz = output_dir / 'record.npz' if simulator else None
    specs = team_specs(config, variant, simulator, lockstep, duration, record_npz, extra,
                       visualize, wait_for_start=lockstep,
                       followers_per_process=followers_per_process)
    if not simulator and record is None:
        record = output_dir / 'bag'
    domain_id = free_domain_id() if domain_id is None else int(domain_id)
    env = child_env(domain_id, log_dir / 'ros')
    if executor is not None:
        env['WMR_FORMATION_EXECUTOR'] = executor   # ros.runtime.EXECUTOR_ENV
    os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE',
                                           'ROS_LOG_DIR', 'AMENT_PREFIX_PATH')})
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    mode = 'lockstep' if lockstep else 'realtime'
    info = team_info(config, variant, files, robots, rho, theta, mode, simulator, duration)
    info['domain_id'] = domain_id
    bag = None
    if record is not None:
        record = Path(record)
        if record.exists():
            raise FileExistsError(f'{record} exists; rosbag2 needs a new directory')
        bag = BagWriter(record, info)
    print(f'team {robots} ({mode}, {"simulator" if simulator else "hardware"}) on '
          f'ROS_DOMAIN_ID={domain_id}; logs in {log_dir}', file=stream, flush=True)
    stop = {'count': 0}

    def on_signal(_signum, _frame):
        stop['count'] += 1

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    monitor = children = bar = None
    failed = []
    start = time.perf_counter()
    try:
        monitor = Monitor(domain_id, robots, rho, theta, simulator, lockstep, bag, progress)
        # Start order closes the recorder's start-up races.  The lockstep simulator
        # steps only once a /clock listener exists, and the only one is the leader
        # (the followers do not use sim time): the simulator and the followers start
        # first, the leader (whose first reference is latched) once this node matched
        # all their publishers; /clock is subscribed here after that.
        last = [s for s in specs if s.executable in ('virtual_leader', VISUALIZER)]
        first = [s for s in specs if s not in last]
        children = [Child(spec, env, log_dir) for spec in first]
        _wait_for(monitor, children, [t for t in monitor.topics if t.endswith(
            ('/wheel_voltages', '/ground_truth') if simulator else ('/wheel_voltages',))],
            stop)
        children += [Child(spec, env, log_dir) for spec in last]
        _wait_for(monitor, children, [REFERENCE], stop)
        if lockstep:
            monitor.subscribe(CLOCK)
            # our readers see every writer; give the writers time to see our readers too
            # (discovery is not symmetric), so that step 0 is recorded: then start
            monitor.spin(1.0)
            monitor.start_simulator(stop)
        sim = next((c for c in children if c.spec.executable == 'plant_simulator'), None)
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=round(duration, 2), unit='s', desc=mode, mininterval=0.5,
                       bar_format='{desc}: {n:.2f}/{total} s sim |{bar}| {elapsed} '
                                  '{postfix}', file=sys.stderr)
        wall_start = time.monotonic()
        while not stop['count']:
            monitor.spin(0.25)
            dead = [c for c in children if c.proc.poll() is not None]
            if sim is not None and sim in dead and sim.proc.returncode == 0:
                if bag is not None:
                    monitor.drain()   # messages still queued for the recorder
                break
            if dead:
                failed = dead
                break
            if not simulator and time.monotonic() - wall_start >= duration:
                break
            status = monitor.status()
            if bar is not None and status is not None:
                bar.n = round(min(status[0], duration), 2)
                bar.set_postfix_str(f'max |e| {status[1]:.3f} m', refresh=True)
        if bar is not None:
            bar.close()
        if stop['count']:
            print('interrupted, stopping the team', file=stream, flush=True)
        codes = stop_children(children, monitor)
        monitor.spin(0.3)   # the followers' last (zero) voltages
    finally:
        if children is not None and any(c.proc.poll() is None for c in children):
            stop_children([c for c in children if c.proc.poll() is None], None, 2.0)
        if monitor is not None:
            monitor.close()
        if bag is not None:
            bag.close()
        for sig, old in previous.items():
            signal.signal(sig, old)
    wall = time.perf_counter() - start
    for child in failed:
        if child.proc.returncode not in (0, None):
            print(f'{child.spec.fqn} exited with {child.proc.returncode}:\n{child.tail()}',
                  file=stream, flush=True)
    bad = [(c.spec.fqn, code) for c, code in zip(children, codes) if code not in (0, None)
           and code != -signal.SIGINT]
    bag_series = read_series(record)[0] if record is not None else None
    if simulator:
        if not record_npz.exists():
            print('the simulator wrote no record; no results', file=stream)
            return 1
        series = load_record(record_npz, rho, theta)
        series.pop('robots', None)
        series = _merge_controller_state(series, bag_series)
    else:
        series = bag_series
    if len(series['t']) < 2:
        print('fewer than two control steps recorded; no results', file=stream)
        return 1
    metrics = compute_metrics(series, robots)
    run_info = {'scenario': str(config), 'controller': scenario.follower_params(
        robots[0]).get('controller'), 'variant': variant, 'files': files, 'robots': robots,
        'mode': mode, 'simulator': simulator, 'domain_id': domain_id, 'wall_time_s': wall,
        'bag': str(record) if record is not None else None,
        'interrupted': bool(stop['count'])}
    save_run(output_dir, series, metrics, run_info)
    from .plotting import plot_overview, plot_run
    title = f'{config} ({variant}) over ROS 2, {mode}'
    plot_run(series, robots, output_dir / 'fig5.png', title)
    plot_overview(series, robots, output_dir / 'overview.png', title)
    print(format_summary(metrics, f'{title}: {metrics["duration_s"]:.2f} s simulated in '
                                  f'{wall:.1f} s wall'), file=stream)
    print(f'results in {output_dir}' + (f', bag in {record}' if record else ''), file=stream,
          flush=True)
    if bad or failed:
        print(f'processes that failed: {bad or [c.spec.fqn for c in failed]}', file=stream)
        return 1
    return 0
