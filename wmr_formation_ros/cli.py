"""
Command line: ``wmr-formation simulate | reproduce | bench | run | plot | metrics``.

``simulate`` runs one scenario with one controller and writes ``metrics.json``,
``series.npz`` and the Fig. 5-style figure; ``reproduce`` runs the three scenarios
with both controllers in the ``paper`` and ``default`` variants and writes our
numbers beside the paper's Table II; ``bench`` measures the simulator's speed.
``run`` brings the team up over ROS 2 (:mod:`wmr_formation_ros.bringup`); ``plot``
and ``metrics`` read a rosbag2 recording or a result directory
(:mod:`wmr_formation_ros.bag`).
"""

import argparse
from concurrent.futures import ProcessPoolExecutor
import json
from pathlib import Path
import sys
import time

from .core.simulation import Scenario, simulate
from .results import format_summary, PAPER_TABLE_II, save_run, TABLE_KEYS

VARIANTS = ('paper', 'default')


def _overrides(args):
    overrides = {}
    if getattr(args, 'seed', None) is not None:
        overrides['sensor.seed'] = int(args.seed)
    return overrides


def run_one(scenario, controller, variant, output, duration=None, seed=None, config=(),
            figures=True, progress=False):
    """Simulate and write one result directory; returns its metrics."""
    overrides = {'sensor.seed': int(seed)} if seed is not None else None
    sc = Scenario.load(scenario, variant, extra=config, overrides=overrides)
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
    if figures:
        from .plotting import plot_run
        plot_run(result.series, result.robots, Path(output) / 'fig5.png',
                 f'scenario {scenario}, {controller} controller, {variant} configuration')
    return result.metrics


def cmd_simulate(args):
    """``wmr-formation simulate``."""
    metrics = run_one(args.scenario, args.controller, args.variant, args.output, args.duration,
                      args.seed, args.config, figures=not args.no_figures, progress=True)
    print(format_summary(metrics, f'scenario {args.scenario}, {args.controller} controller, '
                                  f'{args.variant} configuration'))
    print(f'results in {args.output}')
    return 0


def _cell(value, digits=4):
    return 'n/a' if value is None else f'{value:.{digits}f}'


def reproduction_table(results):
    """Markdown table: the paper's Table II beside our ``paper`` and ``default`` runs."""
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
    from .bench import main as bench_main
    return bench_main(args)


def cmd_run(args):
    """``wmr-formation run``."""
    from .bringup import run
    lockstep = not args.no_simulator if args.lockstep is None else args.lockstep
    return run(args.config, args.variant, args.duration, lockstep=lockstep,
               simulator=not args.no_simulator, record=args.record, output_dir=args.output,
               domain_id=args.domain_id, extra=args.params_file, visualize=args.visualize,
               progress=not args.no_progress, followers=args.followers,
               followers_per_process=args.followers_per_process, executor=args.executor)


def cmd_plot(args):
    """``wmr-formation plot``."""
    from .bag import load_any
    from .plotting import plot_overview, plot_run
    series, robots, title = load_any(args.source)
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
    from .bag import read_series
    from .core.metrics import compute_metrics
    series, info = read_series(args.bag)
    metrics = compute_metrics(series, info['robots'])
    if args.check:   # verdicts only (the metrics still go to --output)
        from .sysid import check_bag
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


def build_parser():
    """Argument parser of ``wmr-formation``."""
    parser = argparse.ArgumentParser(prog='wmr-formation', description=__doc__.split('\n')[1])
    sub = parser.add_subparsers(dest='command', required=True)
    p = sub.add_parser('simulate', help='run one scenario offline')
    p.add_argument('--scenario', default='1', help='1, 2, 3 or a scenario parameter file')
    p.add_argument('--controller', choices=('proposed', 'comparison'), default='proposed')
    p.add_argument('--variant', choices=VARIANTS, default='default',
                   help="'paper': printed values only; 'default': with config/corrections.yaml")
    p.add_argument('--config', action='append', default=[], metavar='FILE',
                   help='extra ROS 2 parameter file applied last (repeatable)')
    p.add_argument('--duration', type=float,
                   help='simulated seconds (default: T_f of the scenario)')
    p.add_argument('--seed', type=int, help='sensor noise seed')
    p.add_argument('--no-figures', action='store_true')
    p.add_argument('--output', required=True, help='result directory')
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser('reproduce', help='Table II: 3 scenarios x 2 controllers x 2 variants')
    p.add_argument('--output', required=True)
    p.add_argument('--jobs', type=int, default=2)
    p.add_argument('--no-figures', action='store_true')
    p.set_defaults(func=cmd_reproduce)
    p = sub.add_parser('bench', help='measure simulator speed (writes nothing unless --json)')
    p.add_argument('--repeat', type=int, default=5)
    p.add_argument('--sizes', default='10,100,1000,10000')
    p.add_argument('--sim-seconds', type=float, default=2.0,
                   help='simulated seconds per scaling run')
    p.add_argument('--json', help='also write the figures to this JSON file')
    p.set_defaults(func=cmd_bench)
    p = sub.add_parser('run', help='run the team over ROS 2 (separate node processes)')
    p.add_argument('config', help='1, 2, 3, a scenario name or a scenario parameter file')
    p.add_argument('--variant', choices=VARIANTS, default='default')
    p.add_argument('--params-file', action='append', default=[], metavar='FILE',
                   help='extra ROS 2 parameter file applied last (repeatable)')
    p.add_argument('--duration', type=float,
                   help='s (simulated; wall clock without simulator); default T_f')
    mode = p.add_mutually_exclusive_group()
    mode.add_argument('--lockstep', dest='lockstep', action='store_true', default=None,
                      help='simulator steps the team through /clock (default with simulator)')
    mode.add_argument('--realtime', dest='lockstep', action='store_false',
                      help='wall-clock simulation')
    p.add_argument('--no-simulator', action='store_true',
                   help='hardware: start only the leader and the followers (real time)')
    p.add_argument('--record', metavar='DIR', help='write a rosbag2 (MCAP) bag to DIR')
    p.add_argument('--output', default='results/run', help='result directory')
    p.add_argument('--domain-id', type=int, help='ROS_DOMAIN_ID (default: a free one)')
    p.add_argument('--visualize', action='store_true',
                   help='also start formation_visualizer (/formation/markers)')
    p.add_argument('--no-progress', action='store_true')
    p.add_argument('--followers', type=int, metavar='N',
                   help="grow the team to N followers (copies of the scenario's, 2 m apart)")
    p.add_argument('--followers-per-process', type=int, default=1, metavar='K',
                   help='host K follower nodes per follower_team process (default 1: '
                   'one follower_controller process each)')
    p.add_argument('--executor', choices=('events', 'single'),
                   help='rclpy executor of the nodes (default events; '
                   '$WMR_FORMATION_EXECUTOR)')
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
    from .sysid import register as register_identification
    register_identification(sub)   # identify, parity
    return parser


def main(argv=None):
    """Entry point of ``wmr-formation``."""
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == '__main__':
    sys.exit(main())
