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

from ..core import identification as ident
from ..core.checks import evaluate, parse_thresholds
from ..core.config import load_parameter_files, node_parameters, WILDCARD
from ..core.model import RobotParameters
from ..core.plant import PlantOptions
from ..core.simulation import follower_node, SIMULATOR_NODE
from ..interface import contract
from ..interface.diagnostics import INDEX, SIZE
from ..records.bag import (lockstep_voltages, parse_topic_flag, read_messages, read_series,
                           read_tracks, topic_names)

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
    view = node_parameters(merged, follower_node(robot)) if merged else {}
    if extra:   # a lab file: /**, then /plant_simulator, then the robot's own section
        view.update(extra.get(WILDCARD, {}))
        view.update(extra.get(SIMULATOR_NODE, {}))
        view.update(extra.get(follower_node(robot), {}))
    return view


def model_of(view):
    """``(RobotParameters, PlantOptions, voltage_limit)`` of a parameter view."""
    return (RobotParameters.from_params(view), PlantOptions.from_params(view),
            float(view['voltage_limit']))


def load_record(bag, source):
    """Series, team info, merged parameters and the pose series of ``source`` (parity)."""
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


REFIT_RATIO = 2.0   # a robot's residual this many times the pooled fit's: a local minimum


def _refit_from_pool(fit, team_fit, view, args):
    """
    Refit one robot from the pooled estimate when its own fit stopped in a local minimum.

    Identical robots of one team share most of their physics: a robot whose own fit left
    a position or heading residual more than :data:`REFIT_RATIO` times the pooled fit's
    (measured: 35.8 against 3.0 mrad, after a non-physical first solution had moved the
    other parameters far off) is fitted again starting from, and holding undetermined
    parameters at, the pooled estimate; the refit replaces the first only if its
    weighted residual is lower.  Returns the refit or None.
    """
    if not (fit.rms_heading > REFIT_RATIO * team_fit.rms_heading
            or fit.rms_position > REFIT_RATIO * team_fit.rms_position):
        return None
    sigma = _sigma(view)
    refit = ident.identify(fit.segments, team_fit.model, sigma=sigma,
                           unexcited_rel_std=args.unexcited_rel_std, scale=args.scale,
                           fixed=args.fix, disturbance=args.disturbance)

    def cost(f):
        return (f.rms_position / sigma[0]) ** 2 + (f.rms_heading / sigma[1]) ** 2

    if cost(refit) >= cost(fit):
        return None
    refit.extra['first_fit'] = {'rms_position_m': float(fit.rms_position),
                                'rms_heading_rad': float(fit.rms_heading)}
    return refit


def make_tracks(raw, lockstep):
    """
    :class:`core.identification.Track` per robot from :func:`bag.read_tracks`.

    Real time: poses at their header stamps, the voltage held from its receive time
    (the bag timestamp; the driver applies a command when it receives it).  Lockstep:
    the voltage answering the poses of step k holds over step k (between pose stamps
    k and k + 1), found by :func:`bag.lockstep_voltages` (the follower's
    ``controller_state`` names the step it answered; a bag that lost messages does
    not pair the k-th voltage message with step k); a step whose voltage is not known
    is NaN, which ends a segment (:func:`core.identification.make_segments`).  Times
    in s from the earliest pose stamp of the run.
    """
    firsts = [tr['stamp_ns'][0] for tr in raw['tracks'].values() if len(tr['stamp_ns'])]
    if not firsts:
        return {}
    ref = min(firsts)
    tracks = {}
    for robot, tr in raw['tracks'].items():
        stamps, keep = np.unique(tr['stamp_ns'], return_index=True)   # repeated stamps: once
        if not len(stamps) or not len(tr['u']):
            continue
        t = (stamps - ref) * 1e-9
        if lockstep:
            steps, u, _period = lockstep_voltages(stamps, tr['u'], tr.get('state_t_ns', ()),
                                                  tr.get('state_u', ()))
            t_u = (steps - ref) * 1e-9
        else:
            t_u, u = (tr['u_recv_ns'] - ref) * 1e-9, tr['u']
        tracks[robot] = ident.Track(robot, t, tr['pose'][keep], np.asarray(t_u, float),
                                    np.asarray(u, float), lockstep)
    return tracks


def _fit_table(fit):
    lines = [f"{'parameter':<18}{'nominal':>11}{'estimate':>11}{'std':>10}{'rel std':>9}"
             f"  {'unit':<10}status"]
    for i, name in enumerate(fit.names):
        std, est = fit.std[i], fit.estimate[i]
        ok = fit.status[name] == 'estimated' and np.isfinite(std)
        rel = f'{std / max(abs(est), 1e-12):>9.3f}' if ok else f"{'-':>9}"
        unit = {'friction_viscous': 'N m s/rad', 'friction_coulomb': 'N m'}.get(
            name, ident.UNITS[name]) if fit.model.friction == 'wheel' else (
            '(57)' if name.startswith('friction') else ident.UNITS[name])
        lines.append(f'{name:<18}{fit.nominal[i]:>11.5g}{est:>11.5g}'
                     + (f'{std:>10.3g}' if ok else f"{'-':>10}") + rel
                     + f'  {unit:<10}{fit.status[name]}')
    m = fit.model
    lines.append(f'derived: m_c {m.m_c:.4g} kg, I_c {m.I_c:.4g} kg m^2, K_tau {m.K_tau:.4g} '
                 f'N m/A (with n {m.n:g}, R_a {m.R_a:g}), back-EMF at the wheel n K_b '
                 f'{m.n * m.K_b:.4g} V s/rad')
    lines.append(f'rms residual: position {fit.rms_position * 1e3:.2f} mm, heading '
                 f'{fit.rms_heading * 1e3:.2f} mrad (nominal model: position '
                 f'{fit.rms_position_nominal * 1e3:.2f} mm); {len(fit.segments)} segments')
    return '\n'.join(lines)


def _written_values(fit, robot, options):
    """``robot.*`` and ``plant.*`` of a fit for the package's nodes (valid, or nominal)."""
    identified = fit.model.robot_parameters(robot)
    values, notes = {}, []
    for key in ('m_c', 'I_c', 'd', 'b', 'K_b', 'K_tau'):
        value = float(getattr(identified, key))
        if key != 'd' and not value > 0.0:
            notes.append(f'robot.{key} = {value:.4g} is not positive: nominal written')
            value = float(getattr(robot, key))
        values[key] = value
    plant = {'friction_viscous': float(fit.model.friction_viscous),
             'friction_coulomb': float(fit.model.friction_coulomb)}
    if fit.model.friction == 'wheel':
        plant['force_map'] = 'derived'
    return values, plant, notes


def write_parameter_files(directory, bag, team_fit, team_model, per_robot):
    """
    Write ``identified.yaml`` (the plant) and ``identified_controllers.yaml``.

    ``identified.yaml``: ``robot.*`` and ``plant.friction_*`` of ``/plant_simulator``
    (all robots pooled: the simulator has one robot model) -- a simulator that behaves
    like the recorded robots.  ``identified_controllers.yaml``: ``robot.*`` of each
    robot's own fit for ``/<robot>/follower_controller`` (the decoupling matrix of
    (13)).  The leader is untouched.  Returns both paths and the warnings.
    """
    directory = Path(directory)
    robot_values, plant_values, warnings = _written_values(team_fit, *team_model[:2])
    plant_doc = {SIMULATOR_NODE: {'ros__parameters': {'robot': robot_values,
                                                      'plant': plant_values}}}
    controllers = {}
    for name, (fit, model) in per_robot.items():
        values, _plant, notes = _written_values(fit, *model[:2])
        warnings += [f'{name}: {n}' for n in notes]
        controllers[follower_node(name)] = {'ros__parameters': {'robot': values}}
    held = {n: [p for p in f.names if f.status[p] != 'estimated']
            for n, (f, _m) in per_robot.items()}
    scale = 'm' if team_fit.status['m'].startswith('held: scale') else 'K1'
    header = [
        f'# Identified by `wmr-formation identify {bag}` (core/identification.py).',
        f'# Scale: {scale} held at the lab value (the data fix only ratios to it); K_tau =',
        '# K1 R_a / n with the lab n, R_a; fixed (not identifiable from pose and voltage): '
        + ', '.join(ident.FIXED) + '.',
        f'# Friction model: {team_fit.model.friction}; disturbance: {team_fit.disturbance}'
        + (' (none assumed).' if team_fit.disturbance == 'zero' else ' (per segment).'),
    ]
    if team_fit.model.friction == 'wheel':
        header.append('# Wheel friction: the viscous part is inside K_b (effective); the '
                      'per-wheel Coulomb torque is written as plant.friction_coulomb with '
                      'force_map derived, which (57) applies on v, not on the wheel speeds: '
                      'an approximation for the simulator.')
    plant_path = directory / 'identified.yaml'
    ctrl_path = directory / 'identified_controllers.yaml'
    plant_path.write_text('\n'.join(header + [
        '# The plant of all robots pooled; held (not estimated): '
        + (', '.join(p for p in team_fit.names if team_fit.status[p] != 'estimated')
           or 'none') + '.',
        '# Use it as the simulator: --params-file / --config this file.']) + '\n'
        + yaml.safe_dump(plant_doc, sort_keys=False))
    ctrl_path.write_text('\n'.join(header + [
        "# Each robot's own fit for its controller's decoupling matrix; held: "
        + '; '.join(f"{n}: {', '.join(u) or 'none'}" for n, u in held.items()) + '.'])
        + '\n' + yaml.safe_dump(controllers, sort_keys=False))
    return plant_path, ctrl_path, warnings


def plot_identification(path, fits, title):
    """Plot recorded vs simulated poses per robot (nominal and identified), and the errors."""
    from ..records.plotting import plt, save_figure
    fig, axes = plt.subplots(len(fits), 2, figsize=(12, 4.5 * len(fits)), squeeze=False)
    for row, (name, (fit, nominal)) in enumerate(fits.items()):
        nominal_sim = ident.simulate_fit(fit, nominal)
        ident_sim = ident.simulate_fit(fit)
        ax, ax_err = axes[row]
        for j, seg in enumerate(fit.segments):
            ax.plot(seg.pose[:, 0], seg.pose[:, 1], '.', color='gray', ms=2,
                    label='recorded' if j == 0 else None)
            ax.plot(nominal_sim[j][:, 0], nominal_sim[j][:, 1], color='tab:red', lw=1,
                    label='nominal model' if j == 0 else None)
            ax.plot(ident_sim[j][:, 0], ident_sim[j][:, 1], color='tab:blue', lw=1,
                    label='identified model' if j == 0 else None)
            t = seg.t0 + seg.times
            for sim, color in ((nominal_sim[j], 'tab:red'), (ident_sim[j], 'tab:blue')):
                err = sim - seg.pose
                ax_err.plot(t, 1e3 * np.hypot(err[:, 0], err[:, 1]), color=color, lw=0.8)
        ax.set(title=f'{name}: recorded vs simulated segments', xlabel='x (m)', ylabel='y (m)')
        ax.axis('equal')
        ax.legend(fontsize=7)
        ax_err.set(title=f'{name}: position error per segment (red nominal, blue identified)',
                   xlabel='t (s)', ylabel='mm')
        ax_err.grid(alpha=0.3)
    return save_figure(fig, path, title)


def _topic_flags(flags):
    return dict(parse_topic_flag(f) for f in flags or [])


def _nominal_views(raw, robots, files):
    """Nominal parameter view per robot: the bag's files, then the lab file(s)."""
    merged = {}
    info = raw['info']
    if info and info.get('files'):
        with tempfile.TemporaryDirectory() as tmp:
            paths = []
            for i, name in enumerate(info['files']):
                text = raw['files'].get(name)
                if text is None:
                    if not Path(name).exists():
                        raise FileNotFoundError(f'parameter file {name} is neither in the bag '
                                                'nor on disk (give the lab file with '
                                                '--params-file)')
                    text = Path(name).read_text()
                path = Path(tmp) / f'{i:02d}.yaml'
                path.write_text(text)
                paths.append(path)
            merged = load_parameter_files(paths)
    extra = _extra(files)
    return {r: model_view(merged, r, extra) for r in robots}


def cmd_identify(args):
    """``wmr-formation identify``."""
    def fail(message, status=1):
        print(f'wmr-formation identify: {message}', file=sys.stderr)
        return status
    try:
        pose_topics = _topic_flags(args.pose_topic)
        voltage_topics = _topic_flags(args.voltage_topic)
    except ValueError as exc:
        return fail(exc, 2)
    bags = list(args.bag)
    for bag in bags:
        if not (Path(bag) / 'metadata.yaml').exists():
            return fail(f'{bag}: not a rosbag2 directory (no metadata.yaml)', 2)
    try:
        raw = read_tracks(bags, args.robot, pose_topics, voltage_topics, args.source)
    except Exception as exc:   # noqa: B902 - a damaged bag: one line, not a traceback
        return fail(f'cannot read {", ".join(bags)}: {exc}')
    info = raw['info']
    lab = _extra(args.params_file)
    robots = raw['robots'] or list((lab or {}).get(WILDCARD, {}).get('robots', []))
    if not robots:
        return fail('no robot named: the bags have no team info; give --robot NAME and/or '
                    '--pose-topic ROBOT:=TOPIC', 2)
    if not info and not args.params_file:
        return fail('the bags have no team info and no stored parameter files: give the lab '
                    'file with --params-file', 2)
    if raw['robots'] == [] and robots:
        raw = read_tracks(bags, robots, pose_topics, voltage_topics, args.source)
    if args.source == 'ground_truth' and info and not info.get('simulator'):
        return fail('no ground truth (recorded without simulator)', 2)
    lockstep = bool(info and info.get('mode') == 'lockstep')
    friction = args.friction if args.friction != 'auto' else (
        'paper' if info and info.get('simulator') else 'wheel')
    try:
        views = _nominal_views(raw, robots, args.params_file)
        tracks = make_tracks(raw, lockstep)
    except (OSError, ValueError, KeyError) as exc:
        return fail(exc)
    out = Path(args.output) if args.output else Path(str(Path(bags[0])) + '_identification')
    out.mkdir(parents=True, exist_ok=True)
    report = {'bags': [str(b) for b in bags], 'source': args.source,
              'mode': 'lockstep' if lockstep else 'realtime', 'scale': args.scale,
              'friction_model': friction, 'disturbance': args.disturbance,
              'fixed_at_nominal': list(ident.FIXED), 'robots': {}}
    print(f"mode {report['mode']}: " + (
        'voltage k held over step k' if lockstep else
        'poses at their header stamps, voltages from their receive times, transport delay '
        'estimated'))
    scale = ('mass held at the lab value, motor gain K1 estimated' if args.scale == 'mass'
             else 'motor gain K1 held at the lab value, mass estimated')
    print(f'scale: {scale} (--scale); friction model: {friction}; disturbance: '
          + ('none assumed (held at zero)' if args.disturbance == 'zero'
             else 'one constant per segment, estimated'))
    ignored = {r: float(v.get('plant.disturbance_amplitude', 0.0)) for r, v in views.items()}
    if args.disturbance == 'zero' and any(ignored.values()):
        print('note: the nominal files set plant.disturbance_amplitude '
              f"{max(ignored.values()):g} (the paper's (58), a synthetic input): not assumed")
    fits, models, segments_all, warnings = {}, {}, [], []
    for name in robots:
        view = views[name]
        if name not in tracks:
            warnings.append(f'{name}: no poses or no voltages in the bags (topics '
                            f"{raw['tracks'][name]['topics']}): skipped")
            continue
        try:
            robot, options, limit = model_of(view)
        except (KeyError, ValueError) as exc:
            return fail(f'{name}: nominal model incomplete: {exc} (give a lab file with '
                        '--params-file)')
        model = ident.Model.from_parameters(robot, options, limit, friction)
        segments = ident.make_segments(tracks[name], args.segment)
        if not segments:
            warnings.append(f'{name}: no usable segment: skipped')
            continue
        fit = ident.identify(segments, model, sigma=_sigma(view),
                             unexcited_rel_std=args.unexcited_rel_std, scale=args.scale,
                             fixed=args.fix, disturbance=args.disturbance)
        segments_all += segments
        fits[name] = (fit, model)
        models[name] = (robot, options, limit)
        report['robots'][name] = {**fit.as_dict(), 'topics': raw['tracks'][name]['topics']}
        print(f'{name}:')
        print(_fit_table(fit))
        for key, value in fit.nonphysical.items():
            warnings.append(f'{name}: the fit gave a non-physical {key} = {value:.4g}; held at '
                            'the nominal value')
        if args.bootstrap:
            boot = ident.bootstrap(fit, _sigma(view), args.bootstrap)
            report['robots'][name]['bootstrap_std'] = {
                n: (None if not np.isfinite(b) else float(b)) for n, b in zip(fit.names, boot)}
            print(f'bootstrap std over segments ({args.bootstrap} resamples): '
                  + ', '.join(f'{n} {b:.3g}' for n, b in zip(fit.names, boot)
                              if np.isfinite(b)))
    if not fits:
        for w in warnings:
            print(f'warning: {w}', file=sys.stderr)
        return fail('nothing to identify in the bags')
    names = list(fits)
    if len(names) > 1:
        first = names[0]
        team_fit = ident.identify(segments_all, fits[first][1], sigma=_sigma(views[first]),
                                  unexcited_rel_std=args.unexcited_rel_std, scale=args.scale,
                                  fixed=args.fix, disturbance=args.disturbance)
        report['team'] = team_fit.as_dict()
        print('team (all robots pooled, for /plant_simulator):')
        print(_fit_table(team_fit))
        team_model = models[first]
        for name in names:
            refit = _refit_from_pool(fits[name][0], team_fit, views[name], args)
            if refit is not None:
                fits[name] = (refit, fits[name][1])
                report['robots'][name].update(refit.as_dict(), refitted_from_pool=True)
                before = refit.extra['first_fit']['rms_heading_rad'] * 1e3
                print(f'{name}: its own fit stopped far above the noise (heading residual '
                      f'{before:.1f} mrad, pooled {team_fit.rms_heading * 1e3:.1f}): refitted '
                      'from the pooled estimate ("nominal" below = pooled):')
                print(_fit_table(refit))
    else:
        team_fit, team_model = fits[names[0]][0], models[names[0]]
    undetermined = sorted({p for f, _m in fits.values() for p in f.unexcited}
                          | set(team_fit.unexcited))
    if undetermined:
        print(f"not determined by this record: {', '.join(undetermined)} (held at the nominal "
              'value). Record a run that accelerates and turns both ways, e.g. `wmr-formation '
              'run LAB_FILE --params-file config/lab_excitation.yaml --record DIR` (the '
              "leader's speed modulated along its path; docs/lab_workflow.md).")
    plant_path, ctrl_path, notes = write_parameter_files(
        out, ' '.join(bags), team_fit, team_model,
        {n: (fits[n][0], models[n]) for n in names})
    warnings += notes
    report['warnings'] = warnings
    (out / 'identification.json').write_text(json.dumps(report, indent=2) + '\n')
    if not args.no_figures:
        print(plot_identification(out / 'identification.png', fits,
                                  f'identification of {" ".join(bags)}'))
    for w in warnings:
        print(f'warning: {w}')
    print(f'parameter files {plant_path} (plant), {ctrl_path} (controllers); report '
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
    from ..records.plotting import plt, save_figure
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
    names = {r: topic_names(info, r) for r in robots}   # remapped topics: their real names
    msgs = read_messages(bag, {name for r in robots for name in names[r].values()})
    failsafe, misses = [], []
    source = contract.pose_source(info['simulator']).name
    for robot in robots:
        states = msgs.get(names[robot]['controller_state'], [])
        flags = np.array([m.data[INDEX['failsafe']] for _r, m in states if len(m.data) == SIZE])
        failsafe.append(int(np.sum(np.diff(np.concatenate([[0.0], flags])) > 0.5))
                        if flags.size else None)
        poses = [r for r, _m in msgs.get(names[robot][source], [])]
        volts = np.array([r for r, _m in msgs.get(names[robot]['wheel_voltages'], [])],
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
        from ..core.metrics import compute_metrics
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
    p = sub.add_parser('identify', help='fit the robot model (6)-(7), (57) to bags of a run; '
                       'writes parameter files')
    p.add_argument('bag', nargs='+', help='bag directories of one run (a split run: several)')
    p.add_argument('--robot', action='append', metavar='NAME',
                   help='identify only this robot (repeatable; default: all)')
    p.add_argument('--pose-topic', action='append', default=[], metavar='ROBOT:=TOPIC',
                   help="a robot's pose topic in the bags (default: the team info's, else "
                   '/<robot>/pose)')
    p.add_argument('--voltage-topic', action='append', default=[], metavar='ROBOT:=TOPIC',
                   help="a robot's wheel voltage topic (default /<robot>/wheel_voltages)")
    p.add_argument('--source', choices=SOURCES, default='pose',
                   help="poses to fit: the measured 'pose' topic (default) or the simulator's "
                   "'ground_truth'")
    p.add_argument('--segment', type=float, default=1.0, metavar='S',
                   help='s, length of the shooting segments (default 1)')
    p.add_argument('--params-file', action='append', default=[], metavar='FILE',
                   help="nominal model, e.g. the lab file: applied over the bag's files (/**, "
                   '/plant_simulator, /<robot>/follower_controller)')
    p.add_argument('--scale', choices=ident.SCALES, default='mass',
                   help='the data fix only ratios: hold the (weighed) mass and estimate the '
                   "motor gain K1 ('mass', default) or hold K1 and estimate the mass ('motor')")
    p.add_argument('--friction', choices=('auto',) + ident.FRICTIONS, default='auto',
                   help="'wheel' (torque per wheel, a real robot), 'paper' ((57) as the "
                   "package's plant applies it); default auto: paper for simulator bags")
    p.add_argument('--disturbance', choices=ident.DISTURBANCES, default='zero',
                   help="'zero' (default: none assumed) or 'segment' (a constant per segment, "
                   'estimated)')
    p.add_argument('--fix', action='append', default=[], choices=ident.ESTIMATED,
                   help='hold this parameter at nominal (repeatable)')
    p.add_argument('--unexcited-rel-std', type=float, default=ident.UNEXCITED_REL_STD,
                   metavar='X', help='relative std above which a parameter counts as not '
                   f'determined (default {ident.UNEXCITED_REL_STD})')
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
                   help='model to compare with the nominal one (identified.yaml, or a lab file)')
    p.add_argument('--horizons', default=','.join(f'{h:g}' for h in HORIZONS),
                   help='s, re-anchoring horizons (default 0.5,1,5)')
    p.add_argument('--source', choices=SOURCES, default='pose')
    p.add_argument('--output', metavar='DIR', help='default: BAG_parity')
    p.add_argument('--no-figures', action='store_true')
    p.set_defaults(func=cmd_parity)
