"""
``wmr-formation identify | parity`` and ``metrics --check``: from a bag to a model and verdicts.

* ``identify BAG``: fits the identifiable parameters of (6)-(7), (57) per robot
  (:mod:`core.identification`), prints estimates with standard deviations and the
  parameters the data do not excite, and writes ``identification.json``,
  ``identification.png`` (recorded vs simulated) and two ROS 2 parameter files
  (:func:`write_parameter_files`): ``identified.yaml``, ``robot.*`` and
  ``plant.friction_*`` for ``/plant_simulator`` (all robots pooled: the simulator has
  one robot model), and ``identified_controllers.yaml``, ``robot.*`` of each robot's
  own fit for ``/<robot>/follower_controller`` (the controller's decoupling matrix).
* ``parity BAG [--params-file FILE]``: replays the recorded voltages through the model
  re-anchored every horizon and reports the pose divergence, with the nominal model
  and with the file's ``/plant_simulator`` model (:func:`core.identification.parity`).
* ``metrics BAG --check FILE``: verdicts (:mod:`core.checks`), exit status 1 if any
  fails.

The nominal model of a robot is what its controller was configured with: the
parameters ``/<robot>/follower_controller`` sees in the bag's own parameter files
(stored in the bag), so a simulated bag's true plant (``/plant_simulator``) is not
used.  The model files given with ``--params-file`` are applied on top, their ``/**``
then ``/plant_simulator`` sections.
"""

import json
from pathlib import Path
import sys
import tempfile

import numpy as np
import yaml

from . import contract
from .bag import read_messages, read_series
from .core import identification as ident
from .core.checks import evaluate, parse_thresholds
from .core.config import load_parameter_files, node_parameters, WILDCARD
from .core.model import RobotParameters
from .core.plant import PlantOptions
from .core.simulation import follower_node, SIMULATOR_NODE
from .diagnostics import INDEX, SIZE

HORIZONS = (0.5, 1.0, 5.0)
SOURCES = ('pose', 'ground_truth')


def bag_parameters(bag, info):
    """Return the run's merged parameter files, from the copies stored in the bag."""
    files = list(info.get('files', []))
    msgs = read_messages(bag, [contract.CONFIG.name])
    texts = {}
    if msgs.get(contract.CONFIG.name):
        texts = json.loads(msgs[contract.CONFIG.name][0][1].data).get('files', {})
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for i, name in enumerate(files):
            text = texts.get(name)
            if text is None:
                if not Path(name).exists():
                    raise FileNotFoundError(f'{bag}: parameter file {name} is neither in the '
                                            'bag nor on disk')
                text = Path(name).read_text()
            path = Path(tmp) / f'{i:02d}.yaml'
            path.write_text(text)
            paths.append(path)
        return load_parameter_files(paths)


def model_view(merged, robot, extra=None):
    """Parameters of ``robot``'s model: its controller's view, then ``extra``'s model."""
    view = node_parameters(merged, follower_node(robot))
    if extra:
        view.update(extra.get(WILDCARD, {}))
        view.update(extra.get(SIMULATOR_NODE, {}))
    return view


def model_of(view):
    """``(RobotParameters, PlantOptions, voltage_limit)`` of a parameter view."""
    return (RobotParameters.from_params(view), PlantOptions.from_params(view),
            float(view['voltage_limit']))


def load_record(bag, source):
    """Series, team info, merged parameters and the pose series of ``source``."""
    series, info = read_series(bag)
    merged = bag_parameters(bag, info)
    if source == 'ground_truth':
        if not info['simulator']:
            raise ValueError(f'{bag}: no ground truth (recorded without simulator)')
        poses = series['pose']
    else:
        poses = series['pose_measured']
    plant_t0 = series['stamp_ns'][0] * 1e-9 if info['mode'] == 'lockstep' else 0.0
    return series, info, merged, poses, plant_t0


def _extra(files):
    return load_parameter_files(files) if files else None


def _sigma(view):
    return (float(view.get('sensor.position_noise_std', 0.003)) or 0.003,
            float(view.get('sensor.heading_noise_std', 0.005)) or 0.005)


def _fit_table(fit):
    lines = [f"{'parameter':<18}{'nominal':>11}{'estimate':>11}{'std':>10}{'rel std':>9}  status"]
    for i, name in enumerate(fit.names):
        std = fit.std[i]
        status = 'estimated' if fit.free[i] else (
            'NOT EXCITED: held at nominal' if name in fit.unexcited else 'held (--fix)')
        rel = f'{std / abs(fit.estimate[i]):>9.3f}' if np.isfinite(std) else f"{'-':>9}"
        lines.append(f'{name:<18}{fit.nominal[i]:>11.5g}{fit.estimate[i]:>11.5g}'
                     + (f'{std:>10.3g}' if np.isfinite(std) else f"{'-':>10}") + rel
                     + f'  {status}')
    lines.append(f'rms residual: position {fit.rms_position * 1e3:.2f} mm, heading '
                 f'{fit.rms_heading * 1e3:.2f} mrad (nominal model: position '
                 f'{fit.rms_position_nominal * 1e3:.2f} mm); {len(fit.segments)} segments')
    return '\n'.join(lines)


def _parameter_values(fit, robot, options):
    identified, opts = ident.with_parameters(fit.estimate, robot, options)
    keys = ('m_c', 'I_c', 'd', 'b', 'K_b')
    return ({k: float(getattr(identified, k)) for k in keys},
            {'friction_viscous': float(opts.friction_viscous),
             'friction_coulomb': float(opts.friction_coulomb)})


def write_parameter_files(directory, bag, team_fit, team_model, per_robot):
    """
    Write ``identified.yaml`` (the plant) and ``identified_controllers.yaml``.

    ``identified.yaml``: ``robot.*`` and ``plant.friction_*`` of ``/plant_simulator``
    (all robots pooled: the simulator has one robot model) -- a simulator that behaves
    like the recorded robots.  ``identified_controllers.yaml``: ``robot.*`` of each
    robot's own fit for ``/<robot>/follower_controller`` (the decoupling matrix of
    (13)).  The leader is untouched.  Returns both paths.
    """
    directory = Path(directory)
    robot_values, plant_values = _parameter_values(team_fit, *team_model[:2])
    plant_doc = {SIMULATOR_NODE: {'ros__parameters': {'robot': robot_values,
                                                      'plant': plant_values}}}
    controllers = {}
    for name, (fit, model) in per_robot.items():
        values, _plant = _parameter_values(fit, *model[:2])
        controllers[follower_node(name)] = {'ros__parameters': {'robot': values}}
    unexcited = {n: f.unexcited for n, (f, _m) in per_robot.items()}
    header = [
        f'# Identified by `wmr-formation identify {bag}` (core/identification.py).',
        '# Estimated: m (-> m_c = m - 2 m_w), I (-> I_c = I - 2 I_m - m_c d^2 - 2 m_w b^2),',
        '# K_b, b, d, plant.friction_viscous, plant.friction_coulomb; fixed at nominal (not',
        '# identifiable from pose and voltage): ' + ', '.join(ident.FIXED) + '.',
    ]
    plant_path = directory / 'identified.yaml'
    ctrl_path = directory / 'identified_controllers.yaml'
    plant_path.write_text('\n'.join(header + [
        '# The plant of all robots pooled; not excited by the record, held at nominal: '
        + (', '.join(team_fit.unexcited) or 'none') + '.',
        '# Use it as the simulator: --params-file / --config this file.']) + '\n'
        + yaml.safe_dump(plant_doc, sort_keys=False))
    ctrl_path.write_text('\n'.join(header + [
        "# Each robot's own fit for its controller's decoupling matrix; held at nominal: "
        + '; '.join(f"{n}: {', '.join(u) or 'none'}" for n, u in unexcited.items()) + '.'])
        + '\n' + yaml.safe_dump(controllers, sort_keys=False))
    return plant_path, ctrl_path


def plot_identification(path, fits, models, title):
    """Plot recorded vs simulated poses per robot (nominal and identified), and the errors."""
    from .plotting import plt, save_figure
    fig, axes = plt.subplots(len(fits), 2, figsize=(12, 4.5 * len(fits)), squeeze=False)
    for row, (name, fit) in enumerate(fits.items()):
        robot, options, limit = models[name]
        identified, opts = ident.with_parameters(fit.estimate, robot, options, validate=False)
        p0, v0 = fit.initial_states[:, :3], fit.initial_states[:, 3:]
        nominal_sim = ident.simulate_segments(robot, options, limit, fit.segments, p0, v0)
        ident_sim = ident.simulate_segments(identified, opts, limit, fit.segments, p0, v0)
        ax, ax_err = axes[row]
        for j, seg in enumerate(fit.segments):
            ax.plot(seg.pose[:, 0], seg.pose[:, 1], '.', color='gray', ms=2,
                    label='recorded' if j == 0 else None)
            ax.plot(nominal_sim[j][:, 0], nominal_sim[j][:, 1], color='tab:red', lw=1,
                    label='nominal model' if j == 0 else None)
            ax.plot(ident_sim[j][:, 0], ident_sim[j][:, 1], color='tab:blue', lw=1,
                    label='identified model' if j == 0 else None)
            t = seg.t0 + np.concatenate([[0.0], np.cumsum(seg.dt)])
            for sim, color in ((nominal_sim[j], 'tab:red'), (ident_sim[j], 'tab:blue')):
                err = ident.pose_error(sim, seg.pose)
                ax_err.plot(t, 1e3 * np.hypot(err[:, 0], err[:, 1]), color=color, lw=0.8)
        ax.set(title=f'{name}: recorded vs simulated segments', xlabel='x (m)', ylabel='y (m)')
        ax.axis('equal')
        ax.legend(fontsize=7)
        ax_err.set(title=f'{name}: position error per segment (red nominal, blue identified)',
                   xlabel='plant time (s)', ylabel='mm')
        ax_err.grid(alpha=0.3)
    return save_figure(fig, path, title)


def cmd_identify(args):
    """``wmr-formation identify``."""
    series, info, merged, poses, plant_t0 = load_record(args.bag, args.source)
    robots = args.robot or info['robots']
    extra = _extra(args.params_file)
    out = Path(args.output) if args.output else Path(str(Path(args.bag)) + '_identification')
    out.mkdir(parents=True, exist_ok=True)
    fits, models, report = {}, {}, {'bag': str(args.bag), 'source': args.source,
                                    'fixed_at_nominal': list(ident.FIXED), 'robots': {}}
    segments_all = []
    for name in robots:
        i = info['robots'].index(name)
        view = model_view(merged, name, extra)
        models[name] = model_of(view)
        segments = ident.make_segments(series['t'], poses[:, i], series['u'][:, i],
                                       args.segment, name, plant_t0)
        segments_all += segments
        fit = ident.identify(segments, *models[name], sigma=_sigma(view),
                             unexcited_rel_std=args.unexcited_rel_std, fixed=args.fix)
        fits[name] = fit
        report['robots'][name] = fit.as_dict()
        if args.bootstrap:
            boot = ident.bootstrap(fit, *models[name], args.bootstrap, _sigma(view))
            report['robots'][name]['bootstrap_std'] = {
                n: (None if not np.isfinite(b) else float(b)) for n, b in zip(fit.names, boot)}
        print(f'{name}:')
        print(_fit_table(fit))
        if args.bootstrap:
            print('bootstrap std over segments (' + str(args.bootstrap) + ' resamples): '
                  + ', '.join(f'{n} {b:.3g}' for n, b in zip(fit.names, boot)
                              if np.isfinite(b)))
    if len(robots) > 1:
        team_model = models[robots[0]]
        team_fit = ident.identify(segments_all, *team_model,
                                  sigma=_sigma(model_view(merged, robots[0], extra)),
                                  unexcited_rel_std=args.unexcited_rel_std, fixed=args.fix)
        report['team'] = team_fit.as_dict()
        print('team (all robots pooled, for /plant_simulator):')
        print(_fit_table(team_fit))
    else:
        team_fit, team_model = fits[robots[0]], models[robots[0]]
    unexcited = sorted({n for f in fits.values() for n in f.unexcited} | set(team_fit.unexcited))
    if unexcited:
        print(f"not excited by this record: {', '.join(unexcited)} (held at nominal). "
              'Record a run that accelerates and turns, e.g. `wmr-formation run excitation '
              '--record DIR` (leader type excitation_wmr: chirps on u_ad).')
    params = write_parameter_files(out, args.bag, team_fit, team_model,
                                   {n: (fits[n], models[n]) for n in robots})
    (out / 'identification.json').write_text(json.dumps(report, indent=2) + '\n')
    if not args.no_figures:
        print(plot_identification(out / 'identification.png', fits, models,
                                  f'identification of {args.bag}'))
    print(f'parameter files {params[0]} (plant), {params[1]} (controllers); report '
          f'{out / "identification.json"}')
    return 0


def parity_report(series, info, merged, poses, plant_t0, horizons, files=()):
    """``{robot: {'nominal': ..., 'model': ...}}`` of :func:`core.identification.parity`."""
    extra = _extra(files)
    report, traces = {}, {}
    for i, name in enumerate(info['robots']):
        report[name], traces[name] = {}, {}
        cases = [('nominal', None)] + ([('model', extra)] if extra else [])
        for label, model_files in cases:
            robot, options, limit = model_of(model_view(merged, name, model_files))
            report[name][label], traces[name][label] = ident.parity(
                series['t'], poses[:, i], series['u'][:, i], robot, options, limit, horizons,
                plant_t0)
        if extra:
            for key, nominal in report[name]['nominal'].items():
                model = report[name]['model'][key]
                if nominal.get('windows') and model.get('final_position_error_mean_m'):
                    model['tighter_than_nominal'] = (nominal['final_position_error_mean_m']
                                                     / model['final_position_error_mean_m'])
    return report, traces


def plot_parity(path, t, traces, title):
    """Position divergence with re-anchoring, per robot (rows) and horizon (columns)."""
    from .plotting import plt, save_figure
    robots = list(traces)
    horizons = list(traces[robots[0]]['nominal'])
    fig, axes = plt.subplots(len(robots), len(horizons), figsize=(4.5 * len(horizons),
                             3.2 * len(robots)), squeeze=False)
    for r, name in enumerate(robots):
        for c, key in enumerate(horizons):
            ax = axes[r, c]
            for label, color in (('nominal', 'tab:red'), ('model', 'tab:blue')):
                if label in traces[name]:
                    ax.plot(t, 1e3 * traces[name][label][key], color=color, lw=0.8,
                            label=label)
            ax.set(title=f'{name}, re-anchored every {key} s', xlabel='t (s)',
                   ylabel='position error (mm)')
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    return save_figure(fig, path, title)


def _parity_table(report):
    lines = [f"{'robot':<12}{'H (s)':>7}{'model':>9}{'windows':>8}{'mean (mm)':>11}"
             f"{'max (mm)':>10}{'rms (mm)':>10}{'heading (mrad)':>15}{'x tighter':>10}"]
    for name, cases in report.items():
        for key in cases['nominal']:
            for label, rows in cases.items():
                row = rows[key]
                if not row.get('windows'):
                    continue
                ratio = row.get('tighter_than_nominal')
                lines.append(f'{name:<12}{key:>7}{label:>9}{row["windows"]:>8}'
                             f'{1e3 * row["final_position_error_mean_m"]:>11.2f}'
                             f'{1e3 * row["final_position_error_max_m"]:>10.2f}'
                             f'{1e3 * row["rms_position_error_m"]:>10.2f}'
                             f'{1e3 * row["final_heading_error_mean_rad"]:>15.2f}'
                             + (f'{ratio:>10.1f}' if ratio else f"{'':>10}"))
    return '\n'.join(lines)


def cmd_parity(args):
    """``wmr-formation parity``."""
    series, info, merged, poses, plant_t0 = load_record(args.bag, args.source)
    horizons = [float(h) for h in args.horizons.split(',')]
    report, traces = parity_report(series, info, merged, poses, plant_t0, horizons,
                                   args.params_file)
    print('pose divergence at the end of each re-anchored window ("nominal": the '
          "controllers' parameters in the bag; \"model\": + --params-file)")
    print(_parity_table(report))
    out = Path(args.output) if args.output else Path(str(Path(args.bag)) + '_parity')
    out.mkdir(parents=True, exist_ok=True)
    (out / 'parity.json').write_text(json.dumps(
        {'bag': str(args.bag), 'source': args.source, 'files': list(args.params_file),
         'robots': report}, indent=2) + '\n')
    if not args.no_figures:
        print(plot_parity(out / 'parity.png', series['t'], traces, f'parity of {args.bag}'))
    print(f'report {out / "parity.json"}')
    return 0


def run_facts(bag, series, info, metrics):
    """Facts for :func:`core.checks.evaluate` from a bag and its metrics."""
    robots = info['robots']
    topics = [name for r in robots for name in contract.robot_topics(r, info['simulator'])]
    msgs = read_messages(bag, topics)
    failsafe, misses = [], []
    source = contract.pose_source(info['simulator'])
    for robot in robots:
        states = msgs.get(contract.CONTROLLER_STATE.of(robot), [])
        flags = np.array([m.data[INDEX['failsafe']] for _r, m in states if len(m.data) == SIZE])
        failsafe.append(int(np.sum(np.diff(np.concatenate([[0.0], flags])) > 0.5))
                        if flags.size else None)
        poses = [r for r, _m in msgs.get(source.of(robot), [])]
        volts = np.array([r for r, _m in msgs.get(contract.WHEEL_VOLTAGES.of(robot), [])],
                         dtype=np.int64)
        if not poses:
            misses.append(None)
        elif info['mode'] == 'lockstep':
            misses.append(max(0, len(poses) - 1 - len(volts)))
        else:   # a period missed: no command received between two poses
            recv = np.array(sorted(poses), dtype=np.int64)
            got = np.searchsorted(volts, recv[1:], side='right') - \
                np.searchsorted(volts, recv[:-1], side='right')
            misses.append(int(np.sum(got == 0)))
    return {'t': series['t'], 'e': series['e'],
            'saturated_share': [f['saturated_share'] for f in metrics['followers']],
            'min_distance_m': metrics['team']['min_distance_m'],
            'failsafe_events': failsafe, 'control_period_misses': misses}


def check_bag(bag, threshold_file, series=None, info=None, metrics=None):
    """Print the verdicts of a bag against a threshold file; returns the exit status."""
    try:
        thresholds = parse_thresholds(yaml.safe_load(Path(threshold_file).read_text()))
    except (OSError, yaml.YAMLError, ValueError) as exc:
        print(f'wmr-formation metrics: {threshold_file}: {exc}', file=sys.stderr)
        return 2
    if series is None:
        from .core.metrics import compute_metrics
        series, info = read_series(bag)
        metrics = compute_metrics(series, info['robots'])
    verdicts = evaluate(thresholds, run_facts(bag, series, info, metrics), info['robots'])
    for verdict in verdicts:
        print(verdict.line())
    failed = [v for v in verdicts if not v.passed]
    print(f'{len(verdicts) - len(failed)} of {len(verdicts)} checks passed'
          + (f"; failed: {', '.join(v.name for v in failed)}" if failed else ''))
    return 1 if failed else 0


def register(sub):
    """Add the ``identify`` and ``parity`` sub-commands to the CLI's sub-parsers."""
    p = sub.add_parser('identify', help='fit the robot model (6)-(7), (57) to a bag; writes a '
                       'parameter file')
    p.add_argument('bag')
    p.add_argument('--robot', action='append', metavar='NAME',
                   help='identify only this robot (repeatable; default: all)')
    p.add_argument('--source', choices=SOURCES, default='pose',
                   help="poses to fit: the measured 'pose' topic (default) or the simulator's "
                   "'ground_truth'")
    p.add_argument('--segment', type=float, default=1.0, metavar='S',
                   help='s, length of the shooting segments (default 1)')
    p.add_argument('--params-file', action='append', default=[], metavar='FILE',
                   help="nominal model: applied over the bag's files (/** and /plant_simulator)")
    p.add_argument('--fix', action='append', default=[], choices=ident.ESTIMATED,
                   help='hold this parameter at nominal (repeatable)')
    p.add_argument('--unexcited-rel-std', type=float, default=ident.UNEXCITED_REL_STD,
                   metavar='X', help='relative std above which a parameter counts as not '
                   f'excited (default {ident.UNEXCITED_REL_STD})')
    p.add_argument('--bootstrap', type=int, default=0, metavar='N',
                   help='also estimate the std by N refits on segments resampled with '
                   'replacement (default 0: Jacobian only)')
    p.add_argument('--output', metavar='DIR', help='default: BAG_identification')
    p.add_argument('--no-figures', action='store_true')
    p.set_defaults(func=cmd_identify)
    p = sub.add_parser('parity', help="replay a bag's voltages through the model: pose "
                       'divergence per horizon, nominal vs --params-file')
    p.add_argument('bag')
    p.add_argument('--params-file', action='append', default=[], metavar='FILE',
                   help='model to compare with the nominal one (e.g. identified.yaml)')
    p.add_argument('--horizons', default=','.join(f'{h:g}' for h in HORIZONS),
                   help='s, re-anchoring horizons (default 0.5,1,5)')
    p.add_argument('--source', choices=SOURCES, default='pose')
    p.add_argument('--output', metavar='DIR', help='default: BAG_parity')
    p.add_argument('--no-figures', action='store_true')
    p.set_defaults(func=cmd_parity)
