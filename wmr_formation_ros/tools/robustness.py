"""
``wmr-formation robustness``: Monte-Carlo over plants, initial poses, noise, delay, loss.

The distribution is a YAML file (``config/robustness.yaml`` is the shipped example):
``runs``, ``seed``, ``scenario``, ``controller``, ``variant``, ``params_file`` (extra
parameter files), ``duration``, ``chunk`` (runs per batch), ``windows``
(``transient``, ``command_after``, ``last_window`` in s), ``plant`` (relative
spreads of :data:`.core.perturb.PLANT_FACTORS`: factor uniform in ``1 +- spread``),
``initial_pose`` (``position`` m, ``heading`` rad: uniform offsets per follower),
``noise_scale`` and ``drop_probability`` (``{low, high}``, uniform) and
``delay_steps`` (a list to choose from, control periods).  Formation changes and the
safety filter (issue #22): ``initial_pose: {arena: true, margin, separation}`` draws
every start pose uniformly in the scenario's arena (``arena.x``/``arena.y``, ``margin``
m inside its walls, robots at least ``separation`` m apart, headings within
``heading`` rad of the scenario's own); without ``arena``, ``separation`` redraws the
offsets until the robots start that far apart;
``formation_swaps: {count, window: [t0, t1], transition_time}`` swaps the slots of
``count`` random pairs of followers at random times in the window (the followers'
``formation.changes.*``, replacing the scenario's own); ``safety`` sets ``safety.*`` of
every follower (e.g. ``{enabled: true, min_distance: 0.4}``); ``recovery_time`` (s) is
the time within which a run must be back within 2 cm after the start and after every
change.  Every
run reports ``min_pair_distance`` (m, the closest two robots came), ``collided``
(below ``safety.min_distance``), ``max_recovery_s`` and ``recovered``.

Run ``i`` draws everything from ``numpy.random.default_rng([seed, i])`` and its
sensor uses seed ``seed * 1000003 + i``: a run is reproduced from ``(seed, i)``
alone, whatever the chunking, the number of local threads (``--jobs``) or the Dask
cluster (``--scheduler``) that ran it.  Each chunk is one call of
:func:`.core.batch.run`.
"""

import csv
import json
import math
from pathlib import Path
import time

import numpy as np
import yaml

from ..core import batch
from ..core.config import resolve_config, scenario_files, WILDCARD
from ..core.formation_schedule import CHANGE_KEYS
from ..core.lab import lab_version
from ..core.perturb import perturbed_plant, PLANT_FACTORS
from ..core.safety import SafetyOptions
from ..core.simulation import Scenario

RUN_METRICS = ('rms_e1', 'rms_e2', 'rms_e_window', 'max_e_window', 'rms_e_last', 'max_e_last',
               'rms_u1', 'rms_u2', 'max_abs_u_commanded_late', 'saturated_share',
               'max_w1_norm', 'max_w2_norm')
TEAM_METRICS = {'min_pair_distance': np.min, 'max_recovery_s': np.max,
                'max_abs_u_applied': np.max, 'safety_filtered_share': np.max,
                'safety_braking_share': np.max}
"""Run metrics of a team that hears itself (how each aggregates over the followers)."""
KNOWN_KEYS = {'runs', 'seed', 'scenario', 'controller', 'variant', 'params_file', 'duration',
              'chunk', 'windows', 'plant', 'initial_pose', 'noise_scale', 'drop_probability',
              'delay_steps', 'safety', 'formation_swaps', 'recovery_time'}
SENSOR_SEED_STRIDE = 1000003
LAB_TEMPLATE = 'robustness_lab'   # the distribution a lab file runs on


def load_distribution(path):
    """Read and check a distribution YAML (module docstring); returns a plain dict."""
    path = resolve_config(path)
    with open(path) as stream:
        spec = yaml.safe_load(stream) or {}
    unknown = set(spec) - KNOWN_KEYS
    if unknown:
        raise ValueError(f'{path}: unknown keys {sorted(unknown)}; known: {sorted(KNOWN_KEYS)}')
    bad = set(spec.get('plant') or {}) - set(PLANT_FACTORS)
    if bad:
        raise ValueError(f'{path}: unknown plant factors {sorted(bad)}; known: {PLANT_FACTORS}')
    out = {
        'runs': int(spec.get('runs', 100)), 'seed': int(spec.get('seed', 1)),
        'scenario': str(spec.get('scenario', 1)),
        'controller': str(spec.get('controller', 'proposed')),
        'variant': str(spec.get('variant', 'default')),
        'params_file': [str(f) for f in spec.get('params_file', [])],
        'duration': spec.get('duration'), 'chunk': int(spec.get('chunk', 50)),
        'windows': dict({'transient': 5.0, 'command_after': 1.0, 'last_window': 20.0},
                        **(spec.get('windows') or {})),
        'plant': {k: float(v) for k, v in (spec.get('plant') or {}).items()},
        'initial_pose': dict({'position': 0.0, 'heading': 0.0, 'arena': False, 'margin': 0.3,
                              'separation': 0.0}, **(spec.get('initial_pose') or {})),
        'formation_swaps': dict({'count': 0, 'window': [0.0, 0.0], 'transition_time': None},
                                **(spec.get('formation_swaps') or {})),
        'safety': {str(k): v for k, v in (spec.get('safety') or {}).items()},
        'recovery_time': float(spec.get('recovery_time', 10.0)),
        'noise_scale': dict({'low': 1.0, 'high': 1.0}, **(spec.get('noise_scale') or {})),
        'drop_probability': dict({'low': 0.0, 'high': 0.0},
                                 **(spec.get('drop_probability') or {})),
        'delay_steps': [int(d) for d in spec.get('delay_steps', [0])],
        'source': str(path)}
    if out['runs'] < 1 or out['chunk'] < 1:
        raise ValueError(f'{path}: runs and chunk must be positive')
    return out


def load_study(name, lab_distribution=LAB_TEMPLATE, params_files=()):
    """
    Distribution of ``robustness NAME``: a distribution YAML, or a lab file on a template.

    With a lab file, ``lab_distribution``'s ``scenario: LAB`` becomes the lab file and its
    ``duration`` (when absent) the lab file's ``scenario_duration``; ``params_files`` are
    applied after the distribution's own ``params_file`` in both cases.
    """
    path = resolve_config(name)
    if lab_version(path) is None:
        spec = load_distribution(path)
    else:
        spec = load_distribution(lab_distribution)
        if spec['scenario'] != 'LAB':
            raise ValueError(f'{lab_distribution}: scenario must be LAB to run a lab file')
        spec['scenario'] = str(path)
        if spec['duration'] is None:
            spec['duration'] = Scenario(scenario_files(path)).duration
    if spec['scenario'] == 'LAB':
        raise ValueError(f'{path}: scenario LAB needs a lab file (wmr-formation robustness LAB)')
    spec['params_file'] = list(spec['params_file']) + [str(f) for f in params_files]
    return spec


def sample_run(spec, scenario, index):
    """
    Draw the perturbation of run ``index`` (a dict of plain values).

    ``factors`` (plant), ``pose_offsets`` (N, 3), ``noise_scale``, ``delay_steps``,
    ``drop_probability``, ``sensor_seed``.
    """
    rng = np.random.default_rng([spec['seed'], index])
    n = len(scenario.robots)
    factors = {k: float(1.0 + rng.uniform(-s, s)) for k, s in sorted(spec['plant'].items())}
    pos, head = float(spec['initial_pose']['position']), float(spec['initial_pose']['heading'])
    offsets = np.zeros((n, 3))
    offsets[:, :2] = rng.uniform(-pos, pos, size=(n, 2)) if pos > 0 else 0.0
    offsets[:, 2] = rng.uniform(-head, head, size=n) if head > 0 else 0.0
    sep = float(spec['initial_pose']['separation'])
    if sep > 0.0 and pos > 0.0 and not spec['initial_pose']['arena']:
        base = scenario.initial_poses()[:, :2]
        for _ in range(10000):   # redrawn until the robots start sep apart
            d = np.linalg.norm((base + offsets[:, :2])[:, None]
                               - (base + offsets[:, :2])[None], axis=2)
            if n < 2 or d[~np.eye(n, dtype=bool)].min() >= sep:
                break
            offsets[:, :2] = rng.uniform(-pos, pos, size=(n, 2))
        else:
            raise ValueError(f'initial_pose: no start offsets keep the robots {sep:g} m apart')
    ns = spec['noise_scale']
    dp = spec['drop_probability']
    out = {'factors': factors, 'pose_offsets': offsets.tolist(),
           'noise_scale': float(rng.uniform(ns['low'], ns['high'])),
           'delay_steps': int(rng.choice(spec['delay_steps'])),
           'drop_probability': float(rng.uniform(dp['low'], dp['high'])),
           'sensor_seed': int(spec['seed'] * SENSOR_SEED_STRIDE + index)}
    # drawn after the above, so that a distribution without them keeps its runs
    if spec['initial_pose']['arena']:
        out['initial_poses'] = _arena_poses(rng, spec['initial_pose'], scenario).tolist()
    swaps = spec['formation_swaps']
    if int(swaps['count']) > 0:
        if n < 2:
            raise ValueError('formation_swaps needs at least two followers')
        t0, t1 = (float(x) for x in swaps['window'])
        times = np.sort(rng.uniform(t0, t1, size=int(swaps['count'])))
        out['swaps'] = [(float(t), *(int(j) for j in rng.choice(n, size=2, replace=False)))
                        for t in times]
    return out


def _arena_poses(rng, spec, scenario, tries=10000):
    """
    Start poses (N, 3) uniform in the scenario's arena, ``separation`` m apart.

    Headings: the scenario's own start headings +- ``heading`` rad (uniform).
    """
    shared = scenario.merged.get(WILDCARD, {})
    if 'arena.x' not in shared or 'arena.y' not in shared:
        raise ValueError('initial_pose.arena needs arena.x and arena.y in /** (a lab file)')
    margin, sep = float(spec['margin']), float(spec['separation'])
    (x0, x1), (y0, y1) = shared['arena.x'], shared['arena.y']
    n = len(scenario.robots)
    for _ in range(tries):
        xy = np.column_stack([rng.uniform(x0 + margin, x1 - margin, n),
                              rng.uniform(y0 + margin, y1 - margin, n)])
        d = np.linalg.norm(xy[:, None] - xy[None], axis=2)
        if n < 2 or d[~np.eye(n, dtype=bool)].min() >= sep:
            head = min(float(spec['heading']), np.pi)
            return np.column_stack([xy, scenario.initial_poses()[:, 2]
                                    + rng.uniform(-head, head, n)])
    raise ValueError(f'initial_pose: {n} robots {sep:g} m apart do not fit in the arena')


def _swap_changes(views, swaps, transition_time):
    """Write the swaps ``(t, i, j)`` into the followers' ``formation.changes.*`` (theirs only)."""
    if swaps:   # the study's swaps replace the scenario's own changes
        for view in views:
            for key in CHANGE_KEYS:
                view.pop(key, None)
    slots = [(float(v['formation.rho']), float(v['formation.theta'])) for v in views]
    changes = [[] for _ in views]
    for t, i, j in swaps:
        slots[i], slots[j] = slots[j], slots[i]
        changes[i].append((t, *slots[i]))
        changes[j].append((t, *slots[j]))
    for view, own in zip(views, changes):
        if own:
            view['formation.changes.time'] = [c[0] for c in own]
            view['formation.changes.rho'] = [c[1] for c in own]
            view['formation.changes.theta'] = [c[2] for c in own]
            if transition_time is not None:
                view['formation.transition_time'] = float(transition_time)


def _scenario(spec):
    return Scenario.load(spec['scenario'], spec['variant'], extra=spec['params_file'])


def run_chunk(spec, indices):
    """
    Run the Monte-Carlo runs ``indices`` as one batch; one row (dict) per run.

    A top-level function of plain arguments so that Dask workers can run it.
    """
    sc = _scenario(spec)
    sim = sc.simulator_params()
    duration = float(spec['duration'] or sc.duration)
    members, samples = [], []
    for i in indices:
        s = sample_run(spec, sc, i)
        plant = perturbed_plant(sim, s['factors'], len(sc.robots)) if s['factors'] else None
        member = batch.Member.from_scenario(
            sc, spec['controller'], plant=plant, seed=s['sensor_seed'],
            noise_scale=s['noise_scale'], delay_steps=s['delay_steps'],
            drop_probability=s['drop_probability'], tag=i)
        member.followers = [dict(view, **{f'safety.{k}': v for k, v in spec['safety'].items()})
                            for view in member.followers]
        _swap_changes(member.followers, s.get('swaps', ()),
                      spec['formation_swaps']['transition_time'])
        if 'initial_poses' in s:
            member.initial_poses = np.array(s['initial_poses'])
        else:
            member.initial_poses = sc.initial_poses() + np.array(s['pose_offsets'])
        members.append(member)
        samples.append(s)
    w = spec['windows']
    res = batch.run(members, duration, windows=(float(w['transient']),
                                                float(w['command_after']),
                                                float(w['last_window'])),
                    distances=len(sc.robots) > 1)
    met = res.robot_metrics()
    rows = []
    for m, (i, s) in enumerate(zip(indices, samples)):
        sl = res.robots(m)
        row = {'run': int(i), 'sensor_seed': s['sensor_seed'], 'noise_scale': s['noise_scale'],
               'delay_steps': s['delay_steps'], 'drop_probability': s['drop_probability']}
        row.update({f'factor_{k}': v for k, v in s['factors'].items()})
        row['diverged'] = bool(met['diverged'][sl].any())
        for key in RUN_METRICS:   # the worst follower of the run
            row[key] = float(np.max(met[key][sl]))
        if len(sc.robots) > 1:
            for key, reduce in TEAM_METRICS.items():
                row[key] = float(reduce(met[key][sl]))
            limit = min(SafetyOptions.from_params(v).min_distance for v in members[m].followers)
            row['collided'] = bool(row['min_pair_distance'] < limit)
            row['recovered'] = bool(row['max_recovery_s'] <= spec['recovery_time'])
            row['swaps'] = len(s.get('swaps', ()))
        rows.append(row)
    return rows


def run_study(spec, jobs=None, scheduler=None, progress=True):
    """
    All runs of ``spec``, chunk by chunk, locally or on a Dask cluster; rows sorted by run.

    Parameters
    ----------
    spec : dict
        :func:`load_distribution`'s result.
    jobs : int, optional
        Local threads of the compiled kernel (default: all cores).
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:8786``); chunks are
        sent to its workers.
    progress : bool
        Show a progress bar.

    """
    chunks = [list(range(a, min(spec['runs'], a + spec['chunk'])))
              for a in range(0, spec['runs'], spec['chunk'])]
    rows = []
    if scheduler:
        from dask.distributed import Client, progress as dask_progress
        with Client(scheduler) as client:
            futures = client.map(run_chunk, [spec] * len(chunks), chunks, pure=False)
            if progress:
                dask_progress(futures)
            for part in client.gather(futures):
                rows.extend(part)
    else:
        if jobs:
            import numba
            numba.set_num_threads(max(1, min(int(jobs), numba.config.NUMBA_NUM_THREADS)))
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=spec['runs'], unit='run', desc='robustness')
        for chunk in chunks:
            rows.extend(run_chunk(spec, chunk))
            if bar is not None:
                bar.update(len(chunk))
        if bar is not None:
            bar.close()
    return sorted(rows, key=lambda r: r['run'])


def summarize(rows, percentiles=(5, 50, 95, 99)):
    """Percentiles of every run metric (finite runs) and the count of diverged runs."""
    out = {'runs': len(rows), 'diverged': int(sum(r['diverged'] for r in rows))}
    if rows and 'collided' in rows[0]:
        out.update(collided=int(sum(r['collided'] for r in rows)),
                   not_recovered=int(sum(not r['recovered'] for r in rows)),
                   never_recovered=int(sum(not math.isfinite(r['max_recovery_s'])
                                           for r in rows)),
                   closest_pair_m=float(min(r['min_pair_distance'] for r in rows)),
                   largest_u_applied=float(max(r['max_abs_u_applied'] for r in rows)))
    for key in RUN_METRICS + tuple(k for k in TEAM_METRICS if rows and k in rows[0]):
        values = np.array([r[key] for r in rows if math.isfinite(r[key])])
        out[key] = ({f'p{p}': float(np.percentile(values, p)) for p in percentiles}
                    if values.size else None)
    return out


def write_outputs(spec, rows, output, wall, figures=True, worst=5):
    """``runs.csv``, ``summary.json``, ``cdf.png``, ``histogram.png``; returns the summary."""
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    with open(output / 'runs.csv', 'w', newline='') as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    summary = summarize(rows)
    summary.update(source=spec['source'], seed=spec['seed'], wall_s=wall,
                   runs_per_minute=len(rows) / wall * 60.0 if wall > 0 else None,
                   worst=sorted(rows, key=lambda r: -r['rms_e_last'])[:worst])
    (output / 'summary.json').write_text(json.dumps(summary, indent=1))
    if figures:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        keys = ('rms_e_last', 'max_e_window', 'max_abs_u_commanded_late')
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.5))
        for ax, key in zip(axes, keys):
            v = np.sort([r[key] for r in rows if math.isfinite(r[key])])
            ax.plot(v, np.arange(1, v.size + 1) / max(v.size, 1))
            ax.set_xlabel(key)
            ax.set_ylabel('share of runs')
            ax.grid(True, alpha=0.3)
        fig.tight_layout()
        fig.savefig(output / 'cdf.png', dpi=110)
        plt.close(fig)
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.5))
        for ax, key in zip(axes, keys):
            ax.hist([r[key] for r in rows if math.isfinite(r[key])], bins=30)
            ax.set_xlabel(key)
            ax.set_ylabel('runs')
        fig.tight_layout()
        fig.savefig(output / 'histogram.png', dpi=110)
        plt.close(fig)
    return summary


def register(sub):
    """Add ``robustness`` to the ``wmr-formation`` sub-commands."""
    p = sub.add_parser('robustness', help='Monte-Carlo robustness study (batched, seeded)')
    p.add_argument('distribution', nargs='?', default='robustness',
                   help='distribution YAML (default config/robustness.yaml), or a lab file '
                        '(docs/lab_file.md): the distribution of --distribution on its team')
    p.add_argument('--distribution', dest='lab_distribution', default=LAB_TEMPLATE,
                   metavar='YAML', help='with a lab file: the distribution YAML whose '
                   f'scenario LAB it fills (default config/{LAB_TEMPLATE}.yaml)')
    p.add_argument('--params-file', action='append', default=[], metavar='FILE',
                   help="parameter file applied after the distribution's (a robot model "
                        'for the simulator, tuned gains); repeatable')
    p.add_argument('--output', required=True, help='directory for runs.csv, summary, plots')
    p.add_argument('--runs', type=int, help='override the number of runs')
    p.add_argument('--jobs', type=int, help='local threads (default: all cores)')
    p.add_argument('--scheduler', metavar='ADDRESS', help='Dask distributed scheduler address')
    p.add_argument('--only-run', type=int, metavar='I',
                   help='run only run I and print its row (reproduce one run)')
    p.add_argument('--no-safety', action='store_true',
                   help="every follower's safety.enabled false: the same runs without the "
                        'safety filter (how many collide)')
    p.add_argument('--no-figures', action='store_true')
    p.set_defaults(func=cmd_robustness)


def cmd_robustness(args):
    """``wmr-formation robustness``."""
    from .inputs import check_lab_files, check_parameter_files, UsageError
    try:
        spec = load_study(args.distribution, args.lab_distribution, args.params_file)
        check_parameter_files(spec['params_file'])
        files = scenario_files(spec['scenario'], spec['variant'], spec['params_file'])
        check_lab_files(files, simulator=True, duration=spec['duration'])
        Scenario(files).initial_poses()
    except (FileNotFoundError, KeyError, ValueError, yaml.YAMLError) as exc:
        message = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
        raise UsageError(f'{args.distribution}: {message}') from None
    if args.runs is not None:
        spec['runs'] = int(args.runs)
    if args.no_safety:
        spec['safety'] = dict(spec['safety'], enabled=False)
    if args.only_run is not None:
        print(json.dumps(run_chunk(spec, [int(args.only_run)])[0], indent=1))
        return 0
    start = time.perf_counter()
    rows = run_study(spec, jobs=args.jobs, scheduler=args.scheduler)
    summary = write_outputs(spec, rows, args.output, time.perf_counter() - start,
                            figures=not args.no_figures)
    p95 = summary['rms_e_last']['p95'] if summary['rms_e_last'] else float('nan')
    if 'collided' in summary:
        print(f"{summary['collided']} runs below safety.min_distance (closest "
              f"{summary['closest_pair_m']:.3f} m), {summary['not_recovered']} not back "
              f"within 2 cm in {spec['recovery_time']:g} s after the start or a change "
              f"({summary['never_recovered']} never)")
    print(f"{summary['runs']} runs, {summary['diverged']} diverged; rms ||e|| last "
          f"{spec['windows']['last_window']:g} s: p95 {p95:.4f} m; "
          f"{summary['runs_per_minute']:.1f} runs/min; results in {args.output}")
    for r in summary['worst']:
        print(f"  worst: run {r['run']} rms_e_last {r['rms_e_last']:.4f} m "
              f"max_e_window {r['max_e_window']:.4f} m "
              + ' '.join(f'{k}={v:.3g}' for k, v in r.items() if k.startswith('factor_')))
    return 0
