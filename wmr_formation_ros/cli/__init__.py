"""
Command line of wmr_formation_ros: offline tools, the ROS 2 team and its operator.

``simulate`` runs one scenario with one controller and writes ``metrics.json``,
``series.npz`` and the Fig. 5-style figure; ``reproduce`` runs the three scenarios
with both controllers in the ``paper``, ``corrected`` and ``default`` variants and
writes our numbers beside the paper's Table II; ``bench`` measures the simulator's speed.
``run`` brings the team up over ROS 2 (:mod:`wmr_formation_ros.bringup.run`); ``plot``
and ``metrics`` read a rosbag2 recording or a result directory
(:mod:`wmr_formation_ros.records.bag`).
"""

import argparse
from concurrent.futures import ProcessPoolExecutor
import json
from pathlib import Path
import sys
import time

from ..core.config import VARIANTS
from ..core.simulation import Scenario, simulate
from ..records.results import format_summary, PAPER_TABLE_II, save_run, TABLE_KEYS
from ..tools.inputs import (_file_setting, _shipped, check_lab_files,  # noqa: F401
                            check_parameter_files, config_error, EXIT_USAGE, FOREIGN_FILES,
                            int_list, positive_float, positive_int,
                            scenario_parameter_files, UsageError)


class _Parser(argparse.ArgumentParser):
    """Argument parser whose errors are one line (no usage block), exit status 2."""

    def error(self, message):
        self.exit(EXIT_USAGE, f'{self.prog}: error: {message}\n')


def run_one(scenario, controller, variant, output, duration=None, seed=None, config=(),
            figures=True, progress=False, overrides=None, runs=None):
    """
    Simulate one scenario offline and write its result directory.

    Parameters
    ----------
    scenario : str or int
        ``1``, ``2``, ``3``, a scenario name or a scenario parameter file.
    controller : str
        ``proposed`` or ``comparison``.
    variant : str
        ``paper``, ``corrected`` or ``default`` (:data:`.core.config.VARIANTS`).
    output : path
        Result directory (``metrics.json``, ``series.npz``, ``fig5.png``).
    duration : float, optional
        Simulated seconds (default the scenario's ``T_f``).
    seed : int, optional
        Sensor noise seed (``sensor.seed``).
    config : sequence of path
        Parameter files applied after the scenario's.
    figures : bool
        Write ``fig5.png``.
    progress : bool
        Show a progress bar.
    overrides : dict, optional
        Dotted parameters set for every node (``/**``) after the files.
    runs : dict, optional
        Receives ``{output: RunResult}`` (for figures across runs).

    Returns
    -------
    dict
        The run's metrics (:func:`wmr_formation_ros.core.metrics.compute_metrics`).

    """
    overrides = dict(overrides or {})
    if seed is not None:
        overrides['sensor.seed'] = int(seed)
    sc = Scenario.load(scenario, variant, extra=config, overrides=overrides or None)
    bar = None
    if progress:
        from functools import partial

        from tqdm import tqdm
        bar = partial(tqdm, unit='step', leave=False, mininterval=0.5)
    start = time.perf_counter()
    result = simulate(sc, controller, duration, progress=bar)
    wall = time.perf_counter() - start
    info = {'scenario': str(scenario), 'controller': controller, 'variant': variant,
            'files': sc.files, 'robots': result.robots, 'wall_time_s': wall,
            'seed': int(sc.simulator_params()['sensor.seed'])}
    save_run(output, result.series, result.metrics, info)
    if runs is not None:
        runs[str(output)] = result
    if figures:
        from ..records.plotting import plot_run
        plot_run(result.series, result.robots, Path(output) / 'fig5.png',
                 f'scenario {scenario}, {controller} controller, {variant} configuration')
    return result.metrics


def _check_scenario(scenario, controller=None, simulator=True):
    """Build what a run builds first, so that a bad value is refused before it starts."""
    from ..core.controllers import build_controller
    from ..core.leader import build_leader
    from ..core.simulation import World
    rho, theta = scenario.formation()
    for i, robot in enumerate(scenario.robots):
        build_controller(scenario.follower_params(robot), rho[i:i + 1], theta[i:i + 1],
                         controller)
    build_leader(scenario.leader_params())
    if simulator:
        World(scenario.simulator_params(), scenario.initial_poses())


def cmd_simulate(args):
    """``wmr-formation simulate``."""
    files = scenario_parameter_files(args.scenario, args.variant, args.params_file,
                                     args.allow_unknown_keys, duration=args.duration)
    try:
        scenario = Scenario(files, None if args.seed is None else {'sensor.seed': args.seed})
        _check_scenario(scenario, args.controller)
        if args.duration is None:
            scenario.duration   # noqa: B018 - a missing scenario_duration fails here
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(config_error(exc, files)) from None
    if args.compare_safety:
        return _compare_safety(args, scenario)
    metrics = run_one(args.scenario, args.controller, args.variant, args.output, args.duration,
                      args.seed, args.params_file, figures=not args.no_figures, progress=True)
    print(format_summary(metrics, f'scenario {args.scenario}, {args.controller} controller, '
                                  f'{args.variant} configuration'))
    print(f'results in {args.output}')
    return 0


def _compare_safety(args, scenario):
    """``simulate --compare-safety``: the run with and without the safety filter."""
    from ..core.safety import SafetyOptions
    options = [SafetyOptions.from_params(scenario.follower_params(r)) for r in scenario.robots]
    if not any(o.enabled for o in options):
        raise UsageError(f'{args.scenario}: --compare-safety needs safety.enabled: true for '
                         'some follower')
    out = Path(args.output)
    runs = {}
    labels = {out / 'with_filter': 'with the filter',
              out / 'without_filter': 'without the filter'}
    for path, enabled in zip(labels, (None, {'safety.enabled': False})):
        metrics = run_one(args.scenario, args.controller, args.variant, path, args.duration,
                          args.seed, args.params_file, figures=not args.no_figures,
                          progress=True, overrides=enabled, runs=runs)
        print(format_summary(metrics, f'scenario {args.scenario}, {labels[path]}'))
        print(f"  minimum distance between two robots {metrics['team']['min_distance_m']:.3f} m"
              f"; longest recovery to 2 cm: {_cell(metrics.get('max_recovery_s'), 2)} s")
    if not args.no_figures:
        from ..records.plotting import plot_min_distance
        plot_min_distance({labels[p]: runs[str(p)].series for p in labels},
                          out / 'min_distance.png', min(o.min_distance for o in options),
                          f'{Path(str(args.scenario)).stem}: with and without the safety filter')
    print(f'results in {out}')
    return 0


def _cell(value, digits=4):
    return 'n/a' if value is None else f'{value:.{digits}f}'


def reproduction_table(results):
    """Markdown table: the paper's Table II beside our runs of every variant."""
    lines = ['| index | controller | source | scenario 1 | scenario 2 | scenario 3 |',
             '|---|---|---|---|---|---|']
    units = {'rms_e1': 'm', 'rms_e2': 'm', 'rms_u1': 'V', 'rms_u2': 'V'}
    for j, key in enumerate(TABLE_KEYS):
        for controller in ('comparison', 'proposed'):
            label = 'ref. [26] (60)' if controller == 'comparison' else 'proposed (33)'
            paper = [PAPER_TABLE_II[controller][s][j] for s in (1, 2, 3)]
            lines.append(f'| {key} ({units[key]}) | {label} | Table II | '
                         + ' | '.join(_cell(v) for v in paper) + ' |')
            for variant in VARIANTS:
                ours = [results[(variant, s, controller)]['mean'][key] for s in (1, 2, 3)]
                lines.append(f'| | | ours, `{variant}` | ' + ' | '.join(_cell(v) for v in ours)
                             + ' |')
    lines += ['', '| extra (mean over followers) | controller | config | scenario 1 | '
              'scenario 2 | scenario 3 |', '|---|---|---|---|---|---|']
    for key, digits in (('max_abs_u_commanded', 1), ('max_abs_u_applied', 1),
                        ('settling_time_s', 2), ('max_w1_norm', 2), ('max_w2_norm', 2),
                        ('final_alpha_m1', 2)):
        for controller in ('comparison', 'proposed'):
            for variant in VARIANTS:
                ours = [results[(variant, s, controller)]['mean'][key] for s in (1, 2, 3)]
                lines.append(f'| {key} | {controller} | `{variant}` | '
                             + ' | '.join(_cell(v, digits) for v in ours) + ' |')
    return '\n'.join(lines) + '\n'


def _reproduce_job(job):
    variant, scenario, controller, output, figures = job
    return job[:3], run_one(scenario, controller, variant, output, figures=figures)


def cmd_reproduce(args):
    """``wmr-formation reproduce``."""
    out = Path(args.output)
    jobs = [(variant, s, c, out / variant / f'scenario_{s}' / c, not args.no_figures)
            for variant in VARIANTS for s in (1, 2, 3) for c in ('proposed', 'comparison')]
    start = time.perf_counter()
    results = {}
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for key, metrics in pool.map(_reproduce_job, jobs):
            results[key] = metrics
    table = reproduction_table(results)
    out.mkdir(parents=True, exist_ok=True)
    (out / 'table.md').write_text(table)
    (out / 'summary.json').write_text(json.dumps(
        {f'{v}/scenario_{s}/{c}': m['mean'] for (v, s, c), m in results.items()}, indent=2))
    print(table)
    print(f'{len(jobs)} runs in {time.perf_counter() - start:.1f} s; results in {out}')
    return 0


def cmd_bench(args):
    """``wmr-formation bench``."""
    from ..tools.bench import main as bench_main
    return bench_main(args)


def _check_parts(options, robots):
    """Refuse unknown ``--only`` parts and remaps of robots not in the team (ValueError)."""
    from ..bringup.team import parse_remap, select_parts
    select_parts([], options.only, robots)
    for text in options.remaps:
        robot = parse_remap(text).robot
        if robot not in robots:
            raise ValueError(f'--remap {text}: {robot!r} is not a robot of the team {robots}')


def cmd_run(args):
    """``wmr-formation run``."""
    from ..bringup.run import run, RunOptions
    files = scenario_parameter_files(args.config, args.variant, args.params_file,
                                     args.allow_unknown_keys, simulator=not args.no_simulator,
                                     duration=args.duration)
    try:
        options = RunOptions(
            args.config, args.variant, args.duration, lockstep=args.lockstep,
            simulator=not args.no_simulator, record=args.record, output_dir=args.output,
            domain_id=args.domain_id, extra=tuple(args.params_file), visualize=args.visualize,
            progress=not args.no_progress, followers=args.followers,
            followers_per_process=args.followers_per_process, executor=args.executor,
            only=tuple(args.only.split(',')) if args.only else (), remaps=tuple(args.remap),
            team_transport={'auto': None, 'team': True}.get(args.transport, False),
            arm=not args.no_arm, start_leader=args.start_leader)
        _check_scenario(Scenario(files), simulator=not args.no_simulator)
        _check_parts(options, Scenario(files).robots)
        if args.duration is None:
            Scenario(files).duration   # noqa: B018 - a missing scenario_duration fails here
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(config_error(exc, files)) from None
    from ..bringup.team import ParticipantLimit
    try:
        return run(options)
    except ParticipantLimit as exc:   # a layout discovery cannot connect (issue #21)
        raise UsageError(str(exc)) from None


def cmd_plot(args):
    """``wmr-formation plot``."""
    from ..records.bag import load_any
    from ..records.plotting import plot_overview, plot_run
    try:
        series, robots, title = load_any(args.source)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        raise UsageError(str(exc.args[0] if isinstance(exc, KeyError) else exc)) from None
    src = Path(args.source)
    if args.output:
        out = Path(args.output)
    elif (src / 'metadata.yaml').exists():
        out = src.parent / f'{src.name}_plots'
    else:
        out = src
    out.mkdir(parents=True, exist_ok=True)
    for path in (plot_run(series, robots, out / 'fig5.png', title),
                 plot_overview(series, robots, out / 'overview.png', title)):
        print(path)
    return 0


def cmd_metrics(args):
    """``wmr-formation metrics``."""
    from ..core.metrics import compute_metrics
    from ..records.bag import read_series
    if not (Path(args.bag) / 'metadata.yaml').exists():
        raise UsageError(f'{args.bag}: not a rosbag2 directory (no metadata.yaml)')
    try:
        series, info = read_series(args.bag)
    except (ValueError, KeyError) as exc:
        raise UsageError(str(exc.args[0] if isinstance(exc, KeyError) else exc)) from None
    metrics = compute_metrics(series, info['robots'])
    if args.check:   # verdicts only (the metrics still go to --output)
        from ..tools.sysid import check_bag
        if args.output:
            Path(args.output).write_text(json.dumps(metrics, indent=2) + '\n')
        return check_bag(args.bag, args.check, series, info, metrics)
    metrics['run'] = {'bag': str(args.bag), 'scenario': info['config'],
                      'variant': info['variant'], 'mode': info['mode'],
                      'robots': info['robots']}
    text = json.dumps(metrics, indent=2) + '\n'
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(text)
        print(format_summary(metrics, f'{args.bag}'))
        print(f'metrics in {args.output}')
    else:
        sys.stdout.write(text)
    return 0


class _DeprecatedAlias(argparse.Action):
    """``--config FILE``: the old name of ``--params-file`` (warns once per use)."""

    def __call__(self, parser, namespace, values, option_string=None):
        print(f'warning: {option_string} is deprecated; use --params-file', file=sys.stderr)
        getattr(namespace, self.dest).append(values)


def _params_file_arguments(p, deprecated_alias=None):
    """``--params-file FILE`` (repeatable) and ``--allow-unknown-keys`` of a sub-command."""
    p.add_argument('--params-file', action='append', default=[], metavar='FILE',
                   help='extra ROS 2 parameter file applied last (repeatable)')
    if deprecated_alias:
        p.add_argument(deprecated_alias, dest='params_file', action=_DeprecatedAlias,
                       metavar='FILE', help='deprecated name of --params-file')
    p.add_argument('--allow-unknown-keys', action='store_true',
                   help='warn about parameters no node declares instead of refusing the file')


def build_parser():
    """Argument parser of ``wmr-formation``."""
    parser = _Parser(prog='wmr-formation', description=__doc__.split('\n')[1])
    sub = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)
    p = sub.add_parser('simulate', help='run one scenario offline')
    p.add_argument('--scenario', default='1', help='1, 2, 3 or a scenario parameter file')
    p.add_argument('--controller', choices=('proposed', 'comparison'), default='proposed')
    p.add_argument('--variant', choices=VARIANTS, default='default',
                   help="'paper': printed values only; 'corrected': + config/corrections.yaml; "
                   "'default': + config/tuned.yaml")
    _params_file_arguments(p, deprecated_alias='--config')
    p.add_argument('--duration', type=positive_float,
                   help='simulated seconds (default: T_f of the scenario)')
    p.add_argument('--seed', type=int, help='sensor noise seed')
    p.add_argument('--compare-safety', action='store_true',
                   help='run it with its safety filter and again without (OUTPUT/with_filter, '
                   'OUTPUT/without_filter) and draw OUTPUT/min_distance.png')
    p.add_argument('--no-figures', action='store_true')
    p.add_argument('--output', required=True, help='result directory')
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser('reproduce', help='Table II: 3 scenarios x 2 controllers x 3 variants')
    p.add_argument('--output', required=True)
    p.add_argument('--jobs', type=positive_int, default=2)
    p.add_argument('--no-figures', action='store_true')
    p.set_defaults(func=cmd_reproduce)
    p = sub.add_parser('bench', help='measure simulator speed (writes nothing unless --json)')
    p.add_argument('--repeat', type=positive_int, default=5)
    p.add_argument('--sizes', type=int_list, default='10,100,1000,10000',
                   help='comma-separated team sizes')
    p.add_argument('--sim-seconds', type=positive_float, default=2.0,
                   help='simulated seconds per scaling run')
    p.add_argument('--json', help='also write the figures to this JSON file')
    p.set_defaults(func=cmd_bench)
    p = sub.add_parser('run', help='run the team over ROS 2 (separate node processes)')
    p.add_argument('config', help='1, 2, 3, a scenario name or a scenario parameter file')
    p.add_argument('--variant', choices=VARIANTS, default='default')
    _params_file_arguments(p)
    p.add_argument('--duration', type=positive_float,
                   help='s (simulated; wall clock without simulator); default T_f')
    mode = p.add_mutually_exclusive_group()
    mode.add_argument('--lockstep', dest='lockstep', action='store_true', default=None,
                      help='simulator steps the team through /clock (default with simulator)')
    mode.add_argument('--realtime', dest='lockstep', action='store_false',
                      help='wall-clock simulation')
    p.add_argument('--no-simulator', action='store_true',
                   help='hardware: start only the leader, the followers and, with a lab '
                   'file (an arena), the team_guard (real time)')
    p.add_argument('--record', metavar='DIR', help='write a rosbag2 (MCAP) bag to DIR')
    p.add_argument('--output', default='results/run', help='result directory')
    p.add_argument('--domain-id', type=int,
                   help='ROS_DOMAIN_ID (default: a free one in 1..101 with the simulator; '
                   'with --no-simulator $ROS_DOMAIN_ID, else 0)')
    p.add_argument('--visualize', action='store_true',
                   help='also start formation_visualizer (/formation/markers)')
    p.add_argument('--no-progress', action='store_true')
    p.add_argument('--followers', type=positive_int, metavar='N',
                   help="grow the team to N followers (copies of the scenario's, 2 m apart)")
    p.add_argument('--followers-per-process', type=positive_int, metavar='K',
                   help='host K follower nodes per follower_team process (1: one '
                   'follower_controller process each; default: a simulated team in one '
                   'follower_team process per core, hardware 1)')
    p.add_argument('--transport', choices=('auto', 'per-robot', 'team'), default='auto',
                   help="simulation: 'team' = each follower_team process reads /team/poses "
                   'and answers on /team/wheel_voltages, one message per step instead of one '
                   "per robot; 'per-robot' = the topic contract; 'auto' (default): team for "
                   'a simulated team of 16 or more followers without --record or --remap')
    p.add_argument('--executor', choices=('events', 'single'),
                   help='rclpy executor of the nodes (default events; '
                   '$WMR_FORMATION_EXECUTOR)')
    p.add_argument('--only', metavar='PARTS',
                   help='start only these comma-separated parts of the team: simulator, '
                        'leader, guard, recorder, visualizer, robot names '
                        '(docs/multi_machine.md)')
    p.add_argument('--remap', action='append', default=[], metavar='ROBOT:FROM:=TO',
                   help='remap one topic of one follower, e.g. '
                        'follower_1:pose:=/vrpn_mocap/robot1/pose (repeatable)')
    p.add_argument('--no-arm', action='store_true',
                   help='without simulator: leave arming the followers (~/arm) to you')
    p.add_argument('--start-leader', action='store_true',
                   help='without simulator: start the paused leader once the team is armed')
    p.set_defaults(func=cmd_run)
    p = sub.add_parser('plot', help='Fig. 5-style figures of a bag or a result directory')
    p.add_argument('source', metavar='BAG_OR_RESULT_DIR')
    p.add_argument('--output', help='directory (default: the result dir / BAG_plots)')
    p.set_defaults(func=cmd_plot)
    p = sub.add_parser('metrics', help='recompute metrics.json from a bag')
    p.add_argument('bag')
    p.add_argument('--output', metavar='FILE', help='default: print the JSON')
    p.add_argument('--check', metavar='FILE.yaml',
                   help='print pass/fail against the thresholds in FILE (core/checks.py); '
                   'exit status 1 if any fails')
    p.set_defaults(func=cmd_metrics)
    from ..tools.sysid import register as register_identification
    register_identification(sub)   # identify, parity
    from ..tools import robustness, tuning   # their heavy imports happen only when they run
    tuning.register(sub)
    robustness.register(sub)
    from ..tools import team_control   # arm, stop, start, status, heartbeat (rclpy when run)
    team_control.register(sub)
    return parser


def main(argv=None):
    """Entry point of ``wmr-formation``: exit status 2 and one line for bad input."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except UsageError as exc:
        print(f'wmr-formation {args.command}: error: {exc}', file=sys.stderr)
        return EXIT_USAGE


if __name__ == '__main__':
    sys.exit(main())
