"""
``wmr-formation run``: bring a formation team up as ROS 2 processes, watch, record, report.

:class:`RunOptions` says what to run; :func:`run` does it in three steps:

1. :func:`prepare` -- the team (:func:`wmr_formation_ros.bringup.team.team_specs`), grown to
   ``followers`` if asked (a parameter file written into the output directory);
2. :func:`run_team` -- one process per node (:mod:`wmr_formation_ros.bringup.processes`): with
   the simulator on an isolated ROS domain (a free random ``ROS_DOMAIN_ID`` in 1..101
   unless given, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), without it on the
   caller's network (:mod:`wmr_formation_ros.bringup.network`; printed either way); with
   ``only`` a part of the team (:func:`wmr_formation_ros.bringup.team.select_parts`, the rest
   runs elsewhere in the same domain); without simulator the followers are armed
   once every one is ready (:func:`wmr_formation_ros.ros.team_arming.arm_team`);
   watched by the bringup's own node (the ``recorder`` part)
   (:class:`wmr_formation_ros.bringup.monitor.Monitor`: progress, controller states,
   optional rosbag2 recording; topics that ``--remap`` moved are watched and recorded
   under their real names, :mod:`wmr_formation_ros.interface.remaps`, and the bag's team info
   maps every contract name to the recorded one).  At the end (the simulator reached
   ``duration``, the wall-clock ``duration`` passed without simulator, or Ctrl-C) every child gets
   SIGINT (followers publish zero voltages, the simulator writes its record), then
   SIGTERM and SIGKILL after a timeout;
3. :func:`report` -- ``metrics.json`` + ``series.npz`` (:func:`results.save_run`),
   ``fig5.png``, ``overview.png`` and the Table II-style summary.  The series come
   from the simulator's record (its ground truth) with the controllers' own signals
   from their ``controller_state`` (collected with or without a bag); without
   simulator from the bag (one is recorded into ``OUTPUT/bag`` if not asked for).
   Metrics cover the window in which the leader reference is known
   (:func:`wmr_formation_ros.core.metrics.compute_metrics`).
"""

from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import signal
import sys
import time

from .network import network_env
from .processes import forced, node_command, NodeProcess, stop_processes
from .team import (check_participants, default_followers_per_process, default_team_transport,
                   GUARD, load, RECORDER, replicated_file, select_parts, team_specs,
                   VISUALIZER)
from ..core.metrics import compute_metrics
from ..interface import contract
from ..interface.diagnostics import read_state_records, state_at
from ..interface.executors import EXECUTORS
from ..interface.remaps import team_topics
from ..records.bag import BagWriter, read_series, team_info
from ..records.results import format_summary, save_run
from ..supervision.lockstep import EXIT_STALLED, STALLED

VARIANTS = ('paper', 'corrected', 'default')   # core.config.VARIANTS


@dataclass
class RunOptions:
    """
    What ``wmr-formation run`` runs; validated on construction (``ValueError``).

    Parameters
    ----------
    config : str
        ``1``, ``2``, ``3``, a scenario name or a scenario parameter file.
    variant : str
        ``paper`` (printed values) or ``default`` (with ``config/corrections.yaml``).
    duration : float, optional
        s, simulated (wall clock without simulator); default the scenario's ``T_f``.
    lockstep : bool, optional
        The simulator steps the team through ``/clock``; default: with a simulator.
    simulator : bool
        Start the plant simulator (else hardware: leader and followers only).
    record : path, optional
        Write a rosbag2 (MCAP) bag into this new directory.
    output_dir : path
        Result directory.
    domain_id : int, optional
        ``ROS_DOMAIN_ID`` (default: a free one in 1..101).
    extra : tuple of path
        Parameter files applied after the scenario's.
    visualize : bool
        Also start ``formation_visualizer``.
    progress : bool
        Show a progress bar.
    followers : int, optional
        Grow the team to this many followers (:func:`team.replicated_file`).
    followers_per_process : int, optional
        Followers per ``follower_team`` process (1: one ``follower_controller`` each);
        default :func:`wmr_formation_ros.bringup.team.default_followers_per_process`
        (a simulated team: one ``follower_team`` process per core).
    executor : str, optional
        ``events`` | ``single``: the nodes' rclpy executor.
    only : tuple of str
        Parts of the team to start here (``simulator``, ``leader``, ``recorder``,
        ``visualizer``, robot names); empty: all.  Needs real time.
    remaps : tuple of str
        Per-robot remaps ``ROBOT:FROM:=TO`` (:func:`wmr_formation_ros.bringup.team.parse_remap`).
    team_transport : bool, optional
        Simulation: the followers read ``/team/poses`` and answer on ``/team/wheel_voltages``
        (:mod:`wmr_formation_ros.nodes.follower_team`; issue #21).  Not with ``record`` (the
        bag holds the per-robot topics) or remaps.  None:
        :func:`wmr_formation_ros.bringup.team.default_team_transport` (teams of 16 or more).
    arm : bool
        Without simulator, arm every follower once all are ready (needs the recorder).
    arm_timeout : float
        s to wait for every follower to accept ``~/arm``.
    start_leader : bool
        Without simulator, start the (paused) leader once the team is armed.

    """

    config: str
    variant: str = 'default'
    duration: float = None
    lockstep: bool = None
    simulator: bool = True
    record: Path = None
    output_dir: Path = Path('results/run')
    domain_id: int = None
    extra: tuple = field(default_factory=tuple)
    visualize: bool = False
    progress: bool = True
    followers: int = None
    followers_per_process: int = None
    executor: str = None
    only: tuple = ()
    remaps: tuple = ()
    team_transport: bool = None
    arm: bool = True
    arm_timeout: float = 60.0
    start_leader: bool = False

    def __post_init__(self):
        if self.lockstep is None:
            self.lockstep = bool(self.simulator)
        self.output_dir = Path(self.output_dir)
        self.record = None if self.record is None else Path(self.record)
        self.extra = tuple(str(f) for f in self.extra)
        if self.variant not in VARIANTS:
            raise ValueError(f'variant must be one of {VARIANTS}, not {self.variant!r}')
        if self.lockstep and not self.simulator:
            raise ValueError('lockstep needs the plant simulator (it publishes /clock)')
        if self.duration is not None and not (math.isfinite(self.duration)
                                              and self.duration > 0.0):
            raise ValueError(f'duration must be a positive number of seconds, '
                             f'not {self.duration}')
        if self.followers is not None and self.followers < 1:
            raise ValueError(f'followers must be at least 1, not {self.followers}')
        if self.followers_per_process is not None and self.followers_per_process < 1:
            raise ValueError(f'followers per process must be at least 1, '
                             f'not {self.followers_per_process}')
        if self.executor is not None and self.executor not in EXECUTORS:
            raise ValueError(f'executor must be one of {EXECUTORS}, not {self.executor!r}')
        if self.domain_id is not None and not 0 <= self.domain_id <= 232:
            raise ValueError(f'domain id must be in 0..232, not {self.domain_id}')
        self.only = tuple(p.strip() for p in self.only if p.strip())
        self.remaps = tuple(self.remaps)
        if self.only and self.lockstep:
            raise ValueError('--only needs --realtime or --no-simulator (a lockstep team '
                             'runs in one bringup)')
        if self.record is not None and not self.recorder:
            raise ValueError('--record needs the recorder part (--only ...,recorder)')
        if self.team_transport and (not self.simulator or self.record is not None
                                    or self.remaps):
            raise ValueError('--transport team needs the simulator and works without --record '
                             '(the bag holds the per-robot topics) and without --remap')
        if self.record is not None and self.record.exists():
            raise ValueError(f'{self.record} exists; rosbag2 needs a new directory')

    @property
    def recorder(self):
        """Return whether this bringup runs its own node, the recorder."""
        return not self.only or RECORDER in self.only

    @property
    def mode(self):
        """``lockstep`` or ``realtime``."""
        return 'lockstep' if self.lockstep else 'realtime'


@dataclass
class Team:
    """A prepared team: its files, scenario, process specs and where the record goes."""

    files: list
    scenario: object
    duration: float
    specs: list
    record_npz: Path = None
    states_dir: Path = None   # the followers' controller-state records (no bag, local team)
    topics: dict = None   # {robot: {contract name: real topic}} after the remaps
    team_transport: bool = False   # the followers use /team/poses and /team/wheel_voltages

    @property
    def robots(self):
        """Follower names."""
        return self.scenario.robots

    def pose_types(self):
        """``{robot: pose_type}`` of the followers whose parameter files set one."""
        return {r: self.scenario.follower_params(r)['pose_type'] for r in self.robots
                if 'pose_type' in self.scenario.follower_params(r)}

    def formation(self):
        """``(rho, theta)`` (N,) of the followers."""
        return self.scenario.formation()

    def formation_at(self, times):
        """
        Return ``(rho, theta)`` (K, N) of the followers at ``times`` (K,) s of leader time.

        Their scheduled changes (``formation.changes.*``) applied as the followers apply
        them (:func:`~..core.formation_schedule.sample_formation`); constant without.
        """
        import numpy as np
        from ..core.formation_schedule import sample_formation, ScheduledChanges
        rows = [sample_formation(float(view['formation.rho']), float(view['formation.theta']),
                                 ScheduledChanges.from_params(view), times)
                for view in (self.scenario.follower_params(r) for r in self.robots)]
        form = np.stack(rows, axis=1)
        return form[..., 0], form[..., 1]


@dataclass
class Outcome:
    """What :func:`run_team` saw: exit codes, failures, the controller states."""

    domain_id: int
    codes: list
    failed: list
    bad: list
    interrupted: bool
    wall_s: float
    states: dict


def prepare(options):
    """Load the configuration and build the process specs of :class:`RunOptions`."""
    options.output_dir.mkdir(parents=True, exist_ok=True)
    extra = list(options.extra)
    if options.followers:
        extra.append(str(replicated_file(
            options.config, options.followers,
            options.output_dir / f'team_{int(options.followers)}.yaml', options.variant, extra)))
    files, scenario = load(options.config, options.variant, extra)
    duration = scenario.duration if options.duration is None else float(options.duration)
    record_npz = options.output_dir / 'record.npz' if options.simulator else None
    # a simulated team started here without a bag: each follower writes its controller
    # states at exit, so no controller_state message crosses to the bringup every step
    states_dir = options.output_dir / 'states' if (
        options.simulator and options.record is None and not options.only) else None
    per = options.followers_per_process or default_followers_per_process(
        len(scenario.robots), options.simulator)
    team_transport = options.team_transport
    if team_transport is None:
        team_transport = default_team_transport(len(scenario.robots), options.simulator,
                                                options.record is not None, options.remaps)
    specs = team_specs(options.config, options.variant, options.simulator, options.lockstep,
                       duration, record_npz, extra, options.visualize,
                       wait_for_start=options.lockstep,
                       followers_per_process=per,
                       remaps=options.remaps, state_record_dir=states_dir,
                       team_transport=team_transport)
    if options.only:
        specs = select_parts(specs, options.only, scenario.robots)
        if not any(s.executable == 'plant_simulator' for s in specs):
            record_npz = None   # the simulator (if any) runs elsewhere
    elif options.simulator:   # isolated: localhost discovery (bringup.network)
        check_participants(specs, others=1 if options.recorder else 0)
    topics = team_topics(scenario.robots, options.remaps, options.simulator)
    return Team(files, scenario, duration, specs, record_npz, states_dir, topics,
                team_transport)


def _start(spec, env, log_dir):
    tag = spec.fqn.strip('/').replace('/', '.')
    process = NodeProcess(node_command(spec.executable, spec.ros_args(), spec.arguments),
                          env, Path(log_dir) / f'{tag}.log', spec.fqn)
    process.spec = spec
    return process


def _wait_for(monitor, children, topics, stop, timeout=60.0):
    """Spin until ``topics`` have publishers; RuntimeError if a child dies or timeout."""
    deadline = time.monotonic() + timeout
    while not monitor.matched(topics) and not stop['count']:
        dead = [c for c in children if c.poll() is not None]
        if dead:
            raise RuntimeError(f'{dead[0].name} exited with {dead[0].returncode}:\n'
                               f'{dead[0].tail()}')
        if time.monotonic() > deadline:
            missing = [t for t in topics if not monitor.matched([t])]
            raise RuntimeError(f'no publisher on {missing} after {timeout} s')
        monitor.spin(0.05)


def run_team(options, team, env, network, bag=None, stream=sys.stdout):
    """Start the team's processes, watch until the end, stop them; return an :class:`Outcome`."""
    log_dir = options.output_dir / 'logs'
    log_dir.mkdir(exist_ok=True)
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS',
                'ROS_LOG_DIR', 'AMENT_PREFIX_PATH', 'ROS_LOCALHOST_ONLY'):
        if key in env:   # the bringup's own node joins the same network
            os.environ[key] = env[key]
        else:
            os.environ.pop(key, None)
    domain_id = network.domain_id
    robots = team.robots
    part = '' if not options.only else f', part {",".join(options.only)}'
    transport = ', team transport' if team.team_transport else ''
    print(f'team {robots} ({options.mode}, '
          f'{"simulator" if options.simulator else "hardware"}{part}{transport}) on '
          f'{network.describe()}; logs in {log_dir}', file=stream, flush=True)
    if not options.recorder:
        return _run_part(options, team, env, log_dir, domain_id, stream)
    from .monitor import Monitor
    stop = {'count': 0}

    def on_signal(_signum, _frame):
        stop['count'] += 1

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    monitor = children = bar = None
    failed, codes, states = [], [], {}
    start = time.perf_counter()
    try:
        monitor = Monitor(domain_id, robots, options.simulator, bag,
                          options.progress, states=team.states_dir is None,
                          topics=team.topics, pose_types=team.pose_types())
        # Start order closes the recorder's start-up races.  The lockstep simulator
        # steps only once a /clock listener exists, and the only one is the leader
        # (the followers do not use sim time): the simulator and the followers start
        # first, the leader (whose first reference is latched) once this node matched
        # all their publishers; /clock is subscribed here after that.
        # A lockstep simulator waits for ~/start (below), so there the leader starts with
        # the others: its import overlaps theirs (issue #21: ~3 s of start-up)
        late = (VISUALIZER,) if options.lockstep else ('virtual_leader', VISUALIZER)
        last = [s for s in team.specs if s.executable in late]
        first = [s for s in team.specs if s not in last]
        children = [_start(spec, env, log_dir) for spec in first]
        # every follower's publishers (and the simulator's), where the remaps put them
        _wait_for(monitor, children, monitor.followers_publishing(team.team_transport),
                  stop)
        children += [_start(spec, env, log_dir) for spec in last]
        _wait_for(monitor, children, [contract.REFERENCE.name], stop)
        if not options.simulator and options.arm:
            from ..ros.team_arming import arm_team, release_team
            if any(s.executable == GUARD for s in team.specs):
                # the guard starts with the team stop latched (issue #19)
                answer = release_team(monitor.node, monitor.spin, options.arm_timeout,
                                      lambda: bool(stop['count']))
                print(f'team_guard: {answer}', file=stream, flush=True)
            print(f'arming {robots} once every follower is ready (~/arm)', file=stream,
                  flush=True)
            arm_team(monitor.node, robots, monitor.spin, options.arm_timeout,
                     lambda: bool(stop['count']))
            if options.start_leader:
                from ..ros.team_arming import call_trigger
                call_trigger(monitor.node, '/virtual_leader/start', monitor.spin, 30.0)
                print('every follower armed; leader started', file=stream, flush=True)
            else:
                print('every follower armed; the leader is paused: call '
                      '/virtual_leader/start', file=stream, flush=True)
        if options.lockstep:
            monitor.subscribe(contract.CLOCK.name)
            # our readers see every writer; give the writers time to see our readers too
            # (discovery is not symmetric), so that step 0 is recorded: then start
            monitor.spin(1.0)
            monitor.start_simulator(stop)
        sim = next((c for c in children if c.spec.executable == 'plant_simulator'), None)
        if options.progress:
            from tqdm import tqdm
            bar = tqdm(total=round(team.duration, 2), unit='s', desc=options.mode,
                       mininterval=0.5, bar_format='{desc}: {n:.2f}/{total} s sim |{bar}| '
                       '{elapsed} {postfix}', file=sys.stderr)
        wall_start = time.monotonic()
        while not stop['count']:
            monitor.spin(0.25)
            dead = [c for c in children if c.poll() is not None]
            if sim is not None and sim in dead and sim.returncode == 0:
                monitor.drain()   # messages still queued for the recorder
                break
            if dead:
                failed = dead
                break
            if not options.simulator and time.monotonic() - wall_start >= team.duration:
                break
            status = monitor.status()
            if bar is not None and status is not None:
                bar.n = round(min(status[0], team.duration), 2)
                bar.set_postfix_str(f'max |e| {status[1]:.3f} m', refresh=True)
        if bar is not None:
            if sim is not None and sim.poll() == 0:   # the run's end (the leader reports ~1 Hz)
                bar.n = bar.total
                bar.refresh()
            bar.close()
        if stop['count']:
            print('interrupted, stopping the team', file=stream, flush=True)
        codes = stop_processes(children, wait=monitor.spin)
        for name, names in forced(children).items():   # the stop must not need these
            print(f'stopping the team needed {name} for {len(names)} process(es): {names}',
                  file=stream, flush=True)
        monitor.spin(0.3)   # the followers' last (zero) voltages
        states = monitor.controller_states() if team.states_dir is None \
            else read_state_records(team.states_dir, robots)
    finally:
        if children is not None and any(c.poll() is None for c in children):
            stop_processes([c for c in children if c.poll() is None], 2.0)
        if monitor is not None:
            monitor.close()
        for sig, old in previous.items():
            signal.signal(sig, old)
    for child in failed:
        if child.returncode == EXIT_STALLED and child.spec.executable == 'plant_simulator':
            # the lockstep run gave up: its one line says who is silent and why
            line = next((x for x in reversed(child.output().splitlines()) if STALLED in x),
                        f'{child.name} exited with {child.returncode}')
            print(line[line.find(STALLED):], file=stream, flush=True)
        elif child.returncode not in (0, None):
            print(f'{child.name} exited with {child.returncode}:\n{child.tail()}',
                  file=stream, flush=True)
    bad = [(c.name, code) for c, code in zip(children, codes) if code not in (0, None)
           and code != -signal.SIGINT]
    return Outcome(domain_id, codes, [c.name for c in failed], bad, bool(stop['count']),
                   time.perf_counter() - start, states)


def _run_part(options, team, env, log_dir, domain_id, stream):
    """Run a part without the recorder: start, wait (duration, Ctrl-C), stop."""
    stop = {'count': 0}

    def on_signal(_signum, _frame):
        stop['count'] += 1

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    children, failed, codes = [], [], []
    start = time.perf_counter()
    try:
        children = [_start(spec, env, log_dir) for spec in team.specs]
        sim = next((c for c in children if c.spec.executable == 'plant_simulator'), None)
        while not stop['count'] and time.perf_counter() - start < team.duration:
            time.sleep(0.25)
            dead = [c for c in children if c.poll() is not None]
            if sim is not None and sim in dead and sim.returncode == 0:
                break
            if dead:
                failed = dead
                break
        codes = stop_processes(children)
    finally:
        if any(c.poll() is None for c in children):
            stop_processes([c for c in children if c.poll() is None], 2.0)
        for sig, old in previous.items():
            signal.signal(sig, old)
    bad = [(c.name, code) for c, code in zip(children, codes) if code not in (0, None)
           and code != -signal.SIGINT]
    return Outcome(domain_id, codes, [c.name for c in failed], bad, bool(stop['count']),
                   time.perf_counter() - start, {})


def team_series(team, states):
    """
    Return the run's series: the simulator's record with the controllers' signals.

    ``states`` is ``{robot: (M, SIZE) controller-state rows}``; each robot's rows are
    matched to the record's steps by stamp.
    """
    import numpy as np
    from ..interface.record import leader_times, read_record
    with np.load(team.record_npz) as data:   # the formation of every step (issue #22)
        record = {k: data[k] for k in data.files}
    times = leader_times(record, record['stamp_ns'])   # scheduled changes run on it
    times = record['t'] if times is None else np.nan_to_num(times, nan=0.0)
    series = read_record(team.record_npz, *team.formation_at(times))
    series.pop('robots', None)
    for i, robot in enumerate(team.robots):
        rows = states.get(robot)
        if rows is not None and len(rows):
            for key, values in state_at(rows, series['stamp_ns']).items():
                series[key][:, i] = values
    return series


def report(options, team, outcome, series, stream=sys.stdout):
    """Write metrics, series, figures and print the summary; return the exit status."""
    robots = team.robots
    if len(series['t']) < 2:
        print('fewer than two control steps recorded; no results', file=stream)
        return 1
    metrics = compute_metrics(series, robots)
    run_info = {
        'scenario': str(options.config),
        'controller': team.scenario.follower_params(robots[0]).get('controller'),
        'variant': options.variant, 'files': team.files, 'robots': robots,
        'mode': options.mode, 'simulator': options.simulator, 'domain_id': outcome.domain_id,
        'wall_time_s': outcome.wall_s,
        'bag': str(options.record) if options.record is not None else None,
        'interrupted': outcome.interrupted}
    save_run(options.output_dir, series, metrics, run_info)
    from ..records.plotting import plot_overview, plot_run
    title = f'{options.config} ({options.variant}) over ROS 2, {options.mode}'
    plot_run(series, robots, options.output_dir / 'fig5.png', title)
    plot_overview(series, robots, options.output_dir / 'overview.png', title)
    window = metrics['window']
    print(format_summary(metrics, f'{title}: {metrics["duration_s"]:.2f} s simulated in '
                                  f'{outcome.wall_s:.1f} s wall'), file=stream)
    if window['samples']:
        print(f"metrics over t = {window['start_s']:.2f} .. {window['end_s']:.2f} s "
              f"({window['samples']} samples: {window['rule']})", file=stream)
    else:
        print('no metrics: no sample with a known leader reference', file=stream)
    print(f'results in {options.output_dir}'
          + (f', bag in {options.record}' if options.record else ''), file=stream, flush=True)
    if outcome.bad or outcome.failed:
        print(f'processes that failed: {outcome.bad or outcome.failed}', file=stream)
        return 1
    return 0


def run(options, stream=sys.stdout):
    """
    Bring the team of ``options`` up, run, stop, write the results; return the exit status.

    Parameters
    ----------
    options : RunOptions
        What to run.
    stream : file
        Where the summary goes.

    Returns
    -------
    int
        0 on success, 1 if a process failed or nothing was recorded.

    """
    team = prepare(options)
    if not options.simulator and options.record is None and options.recorder:
        options.record = options.output_dir / 'bag'
    env, network = network_env(options.simulator, options.output_dir / 'logs' / 'ros',
                               options.domain_id, executor=options.executor)
    domain_id = network.domain_id
    bag = None
    if options.record is not None:
        rho, theta = team.formation()
        info = team_info(options.config, options.variant, team.files, team.robots, rho, theta,
                         options.mode, options.simulator, team.duration, team.topics,
                         options.remaps)
        info['domain_id'] = domain_id
        bag = BagWriter(options.record, info)
    try:
        outcome = run_team(options, team, env, network, bag, stream)
    finally:
        if bag is not None:
            bag.close()
    if not options.recorder:
        print(f'part {",".join(options.only)} stopped (the recorder runs elsewhere: no '
              'results here)', file=stream, flush=True)
        return 1 if outcome.bad or outcome.failed else 0
    if options.simulator and team.record_npz is None:
        print('the simulator runs in another part: no results here', file=stream)
        return 1 if outcome.bad or outcome.failed else 0
    if options.simulator:
        if not team.record_npz.exists():
            print('the simulator wrote no record; no results', file=stream)
            return 1
        series = team_series(team, outcome.states)
    else:
        series = read_series(options.record)[0]
    return report(options, team, outcome, series, stream)
