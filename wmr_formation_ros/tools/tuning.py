"""
``wmr-formation tune``: search controller gains with CMA-ES, one batch per generation.

The search space, the evaluation set and the objective are a YAML file the user
edits (``config/tuning_proposed.yaml``, ``config/tuning_lab.yaml``):

``parameters``
    dotted parameter -> ``{low, high, log, init}``; ``key[i]`` tunes component
    ``i`` of a vector parameter, a plain key sets every component.
``fixed``
    dotted parameters applied to every candidate (e.g. ``rbf.input``).
``evaluation``
    ``cases``: a list of runs, each ``{scenario, duration, transient, last_window,
    rest, extra}``: ``scenario`` is 1, 2, 3 or a scenario or lab file (its own robot,
    leader, formation, voltage limit and initial poses), ``rest: true`` stops the
    leader smoothly (``leader.stop_at``) so that the last window judges the team
    *holding at rest* (Coulomb friction, no motion to hide behind), ``extra`` are
    parameter files applied after it (a robot model: the simulator's plant).  The old
    form ``scenarios`` + ``duration`` + ``transient`` + ``last_window`` is read as one
    moving case per scenario.  Beside them: ``plants`` (``count`` perturbed plants
    beside each case's nominal one, ``seed``, ``spread`` of
    :data:`.core.perturb.PLANT_FACTORS`), ``delay_steps`` (pose delays to include),
    ``noise_scale``.
``objective``
    weights of the terms (below) and the constraint limits.

Objective of a candidate (minimized), over every member run and every follower:
``w_rms * mean(rms ||e||, window) + w_max * max(max ||e||, window) + w_last *
max(rms ||e||, last window of the moving cases) + w_rest * max(rms ||e||, last window
of the rest cases) + w_effort * mean(rms u)``, plus penalties: ``penalty * (max
|u_commanded| after command_after - limit)+`` with each case's own ``voltage_limit``
(the lab's robot, not a separate number; ``objective.voltage_limit`` only caps it), a
diverged run, weights above ``weight_bound``, and gains that fail validation or
condition (55) (not simulated at all).  The candidates of one generation and all their
runs are one call of :func:`.core.batch.run` per case duration.

``wmr-formation tune LAB_FILE --params-file MODEL`` tunes for a lab: the cases of
``config/tuning_lab.yaml`` run on the lab file's robots, leader, formation, arena and
voltage limit, with MODEL (``identify``'s ``identified.yaml``) as the simulated plant.
"""

from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import pickle
import sys
import time

import numpy as np
import yaml

from ..core import batch
from ..core.config import load_parameter_files, resolve_config
from ..core.controllers import build_gains, ProposedGains
from ..core.lab import lab_version
from ..core.perturb import perturbed_plant, sample_factors
from ..core.simulation import LEADER_NODE, Scenario

INFEASIBLE = 1.0e6
LAB_TEMPLATE = 'tuning_lab'
LAB_PLACEHOLDER = 'LAB'   # a case's scenario in a template: the lab file given on the command line
REST_SETTLE = 3.0         # s between the end of the leader's stop and the rest window
STOP_RAMP = 2.0           # s, the leader's smooth stop in a rest case


@dataclass
class Case:
    """One evaluation run: a scenario or lab file, its length and windows, moving or at rest."""

    scenario: str
    duration: float
    transient: float = 5.0
    last_window: float = 20.0
    rest: bool = False
    extra: list = field(default_factory=list)

    def __post_init__(self):
        for name in ('duration', 'transient', 'last_window'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'evaluation case {self.scenario}: {name} must be >= 0, '
                                 f'not {value}')
        if self.last_window <= 0.0 or self.last_window >= self.duration:
            raise ValueError(f'evaluation case {self.scenario}: need 0 < last_window < '
                             f'duration, got {self.last_window}, {self.duration}')
        if self.rest and self.duration <= self.last_window + STOP_RAMP + REST_SETTLE:
            raise ValueError(f'evaluation case {self.scenario}: a rest case needs duration > '
                             f'last_window + {STOP_RAMP + REST_SETTLE:g} s')

    @property
    def stop_at(self):
        """Leader time at which a rest case's leader starts its smooth stop (s)."""
        return self.duration - self.last_window - STOP_RAMP - REST_SETTLE

    @property
    def label(self):
        """Short name for reports."""
        name = Path(str(self.scenario)).stem
        return f'{name}{" (rest)" if self.rest else ""}'

    def load(self, variant, extra, fixed):
        """Return the case's :class:`Scenario` (rest: the leader stops at :attr:`stop_at`)."""
        sc = Scenario.load(self.scenario, variant, extra=list(extra) + list(self.extra),
                           overrides=fixed)
        if self.rest:
            leader = sc.merged.setdefault(LEADER_NODE, {})
            leader['leader.stop_at'] = self.stop_at
            leader['leader.stop_ramp'] = STOP_RAMP
        return sc


def _scenario_name(value):
    text = str(value)
    return text if not text.isdigit() else str(int(text))


def _cases(ev, path):
    """Return the evaluation cases of a tuning YAML (``cases`` or the old ``scenarios``)."""
    if 'cases' in ev:
        out = []
        for i, spec in enumerate(ev['cases'] or []):
            if not isinstance(spec, dict) or 'scenario' not in spec or 'duration' not in spec:
                raise ValueError(f'{path}: evaluation.cases[{i}] needs scenario and duration')
            unknown = set(spec) - {'scenario', 'duration', 'transient', 'last_window', 'rest',
                                   'extra'}
            if unknown:
                raise ValueError(f'{path}: evaluation.cases[{i}]: unknown keys {sorted(unknown)}')
            out.append(Case(_scenario_name(spec['scenario']), float(spec['duration']),
                            float(spec.get('transient', 5.0)),
                            float(spec.get('last_window', 20.0)), bool(spec.get('rest', False)),
                            [str(x) for x in spec.get('extra', []) or []]))
        if not out:
            raise ValueError(f'{path}: evaluation.cases is empty')
        return out
    scenarios = [int(s) for s in ev.get('scenarios', [1, 2, 3])]
    transient = {int(k): float(v) for k, v in
                 (ev.get('transient') or {1: 5.0, 2: 5.0, 3: 40.0}).items()}
    return [Case(str(s), float(ev.get('duration', 125.66)), transient.get(s, 5.0),
                 float(ev.get('last_window', 20.0))) for s in scenarios]


@dataclass
class Dimension:
    """One tuned value: ``key`` (dotted, optional ``[index]``), bounds, log scale."""

    key: str
    low: float
    high: float
    log: bool = False
    init: float = None

    def __post_init__(self):
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(f'{self.key}: need finite low < high, got {self.low}, {self.high}')
        if self.log and self.low <= 0.0:
            raise ValueError(f'{self.key}: a log-scale dimension needs low > 0')

    def decode(self, x):
        """Value at normalized coordinate ``x`` in [0, 1]."""
        x = min(max(float(x), 0.0), 1.0)
        if self.log:
            return float(math.exp(math.log(self.low) + x * (math.log(self.high)
                                                            - math.log(self.low))))
        return float(self.low + x * (self.high - self.low))

    def encode(self, value):
        """Return the normalized coordinate of ``value``."""
        value = min(max(float(value), self.low), self.high)
        if self.log:
            return (math.log(value) - math.log(self.low)) / (math.log(self.high)
                                                             - math.log(self.low))
        return (value - self.low) / (self.high - self.low)


@dataclass
class Space:
    """A tuning problem as read from its YAML file (module docstring)."""

    controller: str
    variant: str
    dims: list
    fixed: dict
    cases: list
    command_after: float
    plant_count: int
    plant_seed: int
    spread: dict
    delays: list
    noise_scale: float
    weights: dict
    voltage_limit: float
    penalty: float
    weight_bound: float
    source: str = ''
    extra: list = field(default_factory=list)

    @classmethod
    def load(cls, path, overrides=None, lab=None, model=()):
        """
        Read a tuning YAML.

        Parameters
        ----------
        path : path or str
            The tuning YAML (a shipped name such as ``tuning_lab`` or a path).
        overrides : dict, optional
            ``duration`` (s, every case), ``plants`` (``{count: n}``).
        lab : path, optional
            Lab file that replaces the scenario ``LAB`` of the YAML's cases.
        model : sequence of path
            Parameter files applied after every case's (the robot model to tune on).

        """
        path = resolve_config(path)
        with open(path) as stream:
            doc = yaml.safe_load(stream) or {}
        known = {'controller', 'variant', 'parameters', 'fixed', 'evaluation', 'objective',
                 'extra'}
        unknown = set(doc) - known
        if unknown:
            raise ValueError(f'{path}: unknown keys {sorted(unknown)}; known: {sorted(known)}')
        ev = dict(doc.get('evaluation') or {})
        overrides = dict(overrides or {})
        if 'plants' in overrides:
            ev['plants'] = dict(ev.get('plants') or {}, **overrides.pop('plants'))
        ob = doc.get('objective') or {}
        dims = []
        for key, spec in (doc.get('parameters') or {}).items():
            if not isinstance(spec, dict) or 'low' not in spec or 'high' not in spec:
                raise ValueError(f'{path}: parameters.{key} needs low and high')
            dims.append(Dimension(str(key), float(spec['low']), float(spec['high']),
                                  bool(spec.get('log', False)),
                                  None if spec.get('init') is None else float(spec['init'])))
        if not dims:
            raise ValueError(f'{path}: no parameters to tune')
        plants = ev.get('plants') or {}
        controller = str(doc.get('controller', 'proposed'))
        if controller not in ('proposed', 'comparison'):
            raise ValueError(f'{path}: controller must be proposed or comparison')
        cases = _cases(ev, path)
        if lab is not None:
            cases = [c if c.scenario != LAB_PLACEHOLDER else
                     Case(str(lab), c.duration, c.transient, c.last_window, c.rest, c.extra)
                     for c in cases]
        elif any(c.scenario == LAB_PLACEHOLDER for c in cases):
            raise ValueError(f'{path}: its cases use scenario LAB: give a lab file '
                             '(wmr-formation tune LAB_FILE)')
        if 'duration' in overrides:
            d = float(overrides.pop('duration'))
            cases = [Case(c.scenario, d, min(c.transient, d / 2.0),
                          min(c.last_window, d / 4.0), c.rest, c.extra) for c in cases]
        if overrides:
            raise ValueError(f'unknown overrides {sorted(overrides)}')
        return cls(
            controller=controller, variant=str(doc.get('variant', 'corrected')), dims=dims,
            fixed=dict(doc.get('fixed') or {}), cases=cases,
            command_after=float(ev.get('command_after', 1.0)),
            plant_count=int(plants.get('count', 0)), plant_seed=int(plants.get('seed', 1)),
            spread={str(k): float(v) for k, v in (plants.get('spread') or {}).items()},
            delays=[int(d) for d in ev.get('delay_steps', [0])],
            noise_scale=float(ev.get('noise_scale', 1.0)),
            weights={k: float(ob.get(k, d)) for k, d in
                     (('rms', 1.0), ('max', 0.5), ('last', 1.0), ('rest', 1.0),
                      ('effort', 0.001))},
            voltage_limit=float(ob.get('voltage_limit', 24.0)),
            penalty=float(ob.get('penalty', 1.0)),
            weight_bound=float(ob.get('weight_bound', 1.0e3)),
            source=str(path) if lab is None else f'{path} on {lab}',
            extra=[str(x) for x in doc.get('extra', [])] + [str(m) for m in model])

    def overrides(self, x):
        """Dotted parameter overrides of the candidate at normalized coordinates ``x``."""
        base = self._base_view()
        out = dict(self.fixed)
        for dim, xi in zip(self.dims, x):
            value = dim.decode(xi)
            key, index = dim.key, None
            if key.endswith(']'):
                key, index = key[:-1].split('[')
                index = int(index)
            current = out.get(key, base.get(key))
            if current is None:
                raise KeyError(f'tuned parameter {key!r} is not a known parameter')
            if isinstance(current, (list, tuple)):
                current = [float(c) for c in current]
                if index is None:
                    current = [value] * len(current)
                else:
                    current[index] = value
                out[key] = current
            else:
                out[key] = value
        return out

    def initial(self):
        """Return the normalized start: each dimension's ``init`` or the base value."""
        base = self._base_view()
        x0 = []
        for dim in self.dims:
            if dim.init is not None:
                x0.append(dim.encode(dim.init))
                continue
            key, index = dim.key, 0
            if key.endswith(']'):
                key, index = key[:-1].split('[')
                index = int(index)
            value = base.get(key)
            if isinstance(value, (list, tuple)):
                value = value[index]
            x0.append(dim.encode(value) if value is not None else 0.5)
        return np.array(x0)

    def _base_view(self):
        if not hasattr(self, '_base_cache'):
            sc = self.cases[0].load(self.variant, self.extra, self.fixed)
            self._base_cache = sc.follower_params(sc.robots[0])
        return self._base_cache


class Evaluator:
    """Evaluates candidates of a :class:`Space` as batches (cases x plants x delays)."""

    def __init__(self, space):
        self.space = space
        self.scenarios = [c.load(space.variant, space.extra, space.fixed) for c in space.cases]
        rng = np.random.default_rng(space.plant_seed)
        self.factors = [{}] + sample_factors(rng, space.spread, space.plant_count)
        self.runs = [(c, j, d) for c in range(len(space.cases)) for j in range(len(self.factors))
                     for d in space.delays]

    def members(self, overrides):
        """Return the member runs of one candidate."""
        out = []
        for c, j, d in self.runs:
            sc = self.scenarios[c]
            sim = sc.simulator_params()
            views = [dict(sc.follower_params(n), **overrides) for n in sc.robots]
            plant = perturbed_plant(sim, self.factors[j], len(views)) if self.factors[j] else None
            out.append(batch.Member(sim, sc.leader_params(), views, sc.initial_poses(),
                                    kind=self.space.controller, plant=plant, delay_steps=d,
                                    noise_scale=self.space.noise_scale, tag=(c, j, d),
                                    names=list(sc.robots)))
        return out

    def infeasible(self, overrides):
        """
        ``(reason, violation)`` when a candidate's gains are refused, else ``(None, 0)``.

        Refused: gains that fail validation, and for the proposed law condition (55)
        (``violation`` measures by how much, so CMA-ES ranks infeasible points).
        """
        sc = self.scenarios[0]
        view = dict(sc.follower_params(sc.robots[0]), **overrides)
        try:
            gains = build_gains(view, self.space.controller)
        except (KeyError, ValueError) as exc:
            return str(exc), 1.0
        if isinstance(gains, ProposedGains):
            problems = gains.condition_55()
            if problems:
                lam = np.max(gains.lambda_p)
                violation = (max(0.0, lam - (np.min(gains.k_p) - 1.0))
                             + max(0.0, 0.5 * lam - np.min(gains.lambda_p ** 2))
                             + max(0.0, 1.0 - np.min(gains.omega)))
                return '; '.join(problems), float(violation)
        return None, 0.0

    def evaluate(self, xs):
        """Objective and details of every candidate in ``xs`` (normalized coordinates)."""
        sp = self.space
        results = [None] * len(xs)
        members, owners = [], []
        for c, x in enumerate(xs):
            ov = sp.overrides(x)
            reason, violation = self.infeasible(ov)
            if reason:
                results[c] = {'objective': INFEASIBLE * (1.0 + violation), 'feasible': False,
                              'reason': reason, 'overrides': ov}
                continue
            ms = self.members(ov)
            members.extend(ms)
            owners.extend([c] * len(ms))
            results[c] = {'overrides': ov}
        if members:
            cases = self.space.cases
            rows = {c: [] for c in set(owners)}
            groups = {}
            for m, member in enumerate(members):
                groups.setdefault(cases[member.tag[0]].duration, []).append(m)
            for duration, index in sorted(groups.items()):
                part = [members[m] for m in index]
                windows = [(cases[m.tag[0]].transient, sp.command_after,
                            cases[m.tag[0]].last_window) for m in part]
                res = batch.run(part, duration, windows=windows)
                met = res.robot_metrics()
                for k, m in enumerate(index):
                    case = cases[members[m].tag[0]]
                    n = res.offsets[k + 1] - res.offsets[k]
                    limit = min(sp.voltage_limit, float(members[m].simulator['voltage_limit']))
                    rows[owners[m]].append(dict(
                        {key: v[res.offsets[k]:res.offsets[k + 1]] for key, v in met.items()},
                        rest=np.full(n, case.rest), limit=np.full(n, limit)))
            for c, parts in rows.items():
                results[c].update(self._score({k: np.concatenate([p[k] for p in parts])
                                               for k in parts[0]}))
        return results

    def _score(self, m):
        sp, w = self.space, self.space.weights
        diverged = bool(m['diverged'].any())
        if diverged:
            return {'objective': INFEASIBLE / 10.0, 'feasible': False, 'reason': 'diverged',
                    'diverged': True}
        rms_u = 0.5 * (m['rms_u1'] + m['rms_u2'])
        rest, moving = m['rest'], ~m['rest']
        parts = {'rms_e_window': float(np.mean(m['rms_e_window'][moving])),
                 'max_e_window': float(np.max(m['max_e_window'][moving])),
                 'rms_e_last_max': float(np.max(m['rms_e_last'][moving])),
                 'rms_e_rest_max': float(np.max(m['rms_e_last'][rest])) if rest.any() else 0.0,
                 'rms_u_mean': float(np.mean(rms_u)),
                 'max_u_commanded_late': float(np.max(m['max_abs_u_commanded_late'])),
                 'max_u_excess': float(np.max(m['max_abs_u_commanded_late'] - m['limit'])),
                 'max_w_norm': float(max(np.max(m['max_w1_norm']), np.max(m['max_w2_norm'])))}
        objective = (w['rms'] * parts['rms_e_window'] + w['max'] * parts['max_e_window']
                     + w['last'] * parts['rms_e_last_max'] + w['rest'] * parts['rms_e_rest_max']
                     + w['effort'] * parts['rms_u_mean'])
        excess = max(0.0, parts['max_u_excess'])
        objective += sp.penalty * excess
        if parts['max_w_norm'] > sp.weight_bound:
            objective += sp.penalty * (parts['max_w_norm'] - sp.weight_bound)
        feasible = excess == 0.0 and parts['max_w_norm'] <= sp.weight_bound
        return dict(parts, objective=float(objective), feasible=feasible, diverged=False)


def _nested(flat):
    out = {}
    for key, value in sorted(flat.items()):
        node = out
        parts = key.split('.')
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return out


def parameter_file_text(overrides, header):
    """Return a ROS 2 parameter file (``/**``) holding ``overrides``, with a header."""
    body = yaml.safe_dump({'/**': {'ros__parameters': _nested(overrides)}}, sort_keys=True,
                          default_flow_style=None)
    return ''.join(f'# {line}\n' for line in header) + body


def tune(space, output, generations=20, popsize=12, seed=1, sigma=0.25, resume=False,
         progress=True, figures=True, budget=None):
    """
    Run CMA-ES on ``space``; write state, history, ``tuned.yaml`` and the report to ``output``.

    Parameters
    ----------
    space : Space
        The problem.
    output : path
        Directory of state, history, report and ``tuned.yaml``.
    generations : int
        Generations to run in total (a resumed run continues to this count).
    popsize : int
        Candidates per generation (one batch).
    seed : int
        Seed of CMA-ES.
    sigma : float
        Initial step size in normalized coordinates.
    resume : bool
        Continue from ``output/state.pkl`` if present.
    progress : bool
        Show a progress bar.
    figures : bool
        Draw the report's figures.
    budget : float, optional
        Minutes of wall time: no generation starts after it (the state is saved every
        generation, so ``resume`` continues a run that ran out of budget).

    Returns
    -------
    dict
        The best feasible candidate: ``overrides``, ``objective`` and its terms.

    """
    import cma

    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    state_path, history_path = output / 'state.pkl', output / 'history.json'
    evaluator = Evaluator(space)
    if resume and state_path.exists():
        with open(state_path, 'rb') as stream:
            es = pickle.load(stream)
        history = json.loads(history_path.read_text())
    else:
        es = cma.CMAEvolutionStrategy(space.initial(), sigma,
                                      {'bounds': [0.0, 1.0], 'popsize': popsize, 'seed': seed,
                                       'verbose': -9})
        history = {'space': space.source, 'controller': space.controller, 'generations': [],
                   'initial': None}
        start = evaluator.evaluate([space.initial()])[0]
        history['initial'] = start
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=generations, initial=len(history['generations']), unit='gen',
                   desc=f'tune {space.controller}')
    started = time.monotonic()
    while len(history['generations']) < generations:
        if budget is not None and time.monotonic() - started >= 60.0 * budget:
            if bar is not None:
                bar.write(f'budget of {budget:g} min used: stopping after '
                          f'{len(history["generations"])} generations (--resume continues)')
            break
        t0 = time.perf_counter()
        xs = es.ask()
        results = evaluator.evaluate(xs)
        es.tell(xs, [r['objective'] for r in results])
        for x, r in zip(xs, results):
            r['x'] = [float(v) for v in x]
        history['generations'].append({'wall_s': time.perf_counter() - t0,
                                       'candidates': results})
        with open(state_path, 'wb') as stream:
            pickle.dump(es, stream)
        history_path.write_text(json.dumps(history, indent=1, default=float))
        if bar is not None:
            best = min(r['objective'] for r in results)
            bar.set_postfix(best=f'{best:.4g}')
            bar.update(1)
    if bar is not None:
        bar.close()
    best = best_candidate(history)
    header = [f'Tuned by `wmr-formation tune {space.source}` ({space.controller} controller),',
              f'{len(history["generations"])} generations x {popsize} candidates, seed {seed};',
              f'objective {best["objective"]:.6g} (initial '
              f'{history["initial"]["objective"]:.6g}); report: {output / "report.md"}']
    (output / 'tuned.yaml').write_text(parameter_file_text(best['overrides'], header))
    write_report(space, history, best, output, figures=figures)
    return best


def best_candidate(history):
    """
    Return the candidate with the smallest objective, feasible ones first.

    When no candidate met the constraints the smallest objective is returned (its
    ``feasible`` is False and the report says so).
    """
    everything = [history['initial']] + [r for gen in history['generations']
                                         for r in gen['candidates']]
    feasible = [r for r in everything if r.get('feasible')]
    return min(feasible or everything, key=lambda r: r['objective'])


def write_report(space, history, best, output, figures=True):
    """``report.md`` (+ ``objective.png``, ``tradeoff.png``, ``best_fig5.png``)."""
    gens = history['generations']
    lines = [f'# Tuning report: {space.controller} controller', '',
             f'Space: `{space.source}`; evaluation: '
             + ', '.join(f'{c.label} {c.duration:g} s' for c in space.cases)
             + f', each with the nominal + {space.plant_count} perturbed plants '
             f'(spread {space.spread}), pose delays {space.delays} control periods, '
             f'noise x{space.noise_scale:g}.', '',
             '| generation | best objective | feasible candidates | wall s |', '|---|---|---|---|']
    for g, gen in enumerate(gens):
        objs = [r['objective'] for r in gen['candidates']]
        feas = sum(1 for r in gen['candidates'] if r.get('feasible'))
        lines.append(f'| {g + 1} | {min(objs):.5g} | {feas}/{len(objs)} | {gen["wall_s"]:.1f} |')
    verdict = ('' if best.get('feasible') else
               ' **No candidate met every constraint; this is the least bad one.**')
    lines += ['', f'Initial objective {history["initial"]["objective"]:.5g}; '
              f'best {best["objective"]:.5g}.{verdict}', '', '| term | initial | best |',
              '|---|---|---|']
    for key in ('rms_e_window', 'max_e_window', 'rms_e_last_max', 'rms_e_rest_max',
                'rms_u_mean', 'max_u_commanded_late', 'max_w_norm'):
        a, b = history['initial'].get(key), best.get(key)
        lines.append(f'| {key} | {a if a is None else f"{a:.4g}"} | '
                     f'{b if b is None else f"{b:.4g}"} |')
    lines += ['', '## Best values', '', '```yaml', yaml.safe_dump(best['overrides'],
                                                                  sort_keys=True).strip(), '```']
    if figures:
        _figures(space, history, best, output)
        lines += ['', '![objective](objective.png)', '![trade-off](tradeoff.png)',
                  '![best run, first case](best_fig5.png)']
    (output / 'report.md').write_text('\n'.join(lines) + '\n')


def _figures(space, history, best, output):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from ..core.simulation import simulate
    from ..records.plotting import plot_run

    gens = history['generations']
    fig, ax = plt.subplots(figsize=(6, 4))
    best_so_far = np.minimum.accumulate([min(r['objective'] for r in g['candidates'])
                                         for g in gens])
    ax.semilogy(np.arange(1, len(gens) + 1), best_so_far, 'o-', label='best so far')
    ax.semilogy(np.arange(1, len(gens) + 1),
                [np.median([r['objective'] for r in g['candidates']]) for g in gens], 'x--',
                label='median of generation')
    ax.set_xlabel('generation')
    ax.set_ylabel('objective')
    ax.legend()
    fig.tight_layout()
    fig.savefig(output / 'objective.png', dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 4))
    pts = [(r['rms_u_mean'], r['rms_e_window'], g) for g, gen in enumerate(gens)
           for r in gen['candidates'] if r.get('feasible')]
    if pts:
        u, e, g = map(np.array, zip(*pts))
        sc = ax.scatter(u, e, c=g, s=12, cmap='viridis')
        fig.colorbar(sc, ax=ax, label='generation')
        ax.set_yscale('log')
    ax.plot([best.get('rms_u_mean', np.nan)], [best.get('rms_e_window', np.nan)], 'r*',
            ms=14, label='best')
    ax.set_xlabel('mean rms u (V)')
    ax.set_ylabel('mean rms ||e|| after the transient (m)')
    ax.legend()
    fig.tight_layout()
    fig.savefig(output / 'tradeoff.png', dpi=120)
    plt.close(fig)
    case = space.cases[0]
    sc = case.load(space.variant, space.extra, dict(space.fixed, **best['overrides']))
    result = simulate(sc, space.controller, duration=case.duration)
    plot_run(result.series, result.robots, output / 'best_fig5.png',
             f'{case.label}, {space.controller} controller, tuned')


def register(sub):
    """Add ``tune`` to the ``wmr-formation`` sub-commands."""
    p = sub.add_parser('tune', help='search controller gains (CMA-ES, batched evaluation)',
                       description='Tune the gains on a tuning YAML (search space, cases, '
                       'objective) or on a lab file (docs/lab_file.md): `tune LAB_FILE '
                       '--params-file MODEL` runs the cases of config/tuning_lab.yaml on the '
                       "lab's robots, leader, formation and voltage limit with MODEL as plant.")
    p.add_argument('space', nargs='?', default='tuning_proposed',
                   help='tuning YAML (default config/tuning_proposed.yaml) or a lab file')
    p.add_argument('--space', dest='lab_space', default=LAB_TEMPLATE, metavar='YAML',
                   help='with a lab file: the tuning YAML whose LAB cases it fills '
                        f'(default config/{LAB_TEMPLATE}.yaml)')
    p.add_argument('--params-file', action='append', default=[], metavar='FILE',
                   help='parameter file applied after every case (the robot model to tune '
                        "on, e.g. identify's identified.yaml); repeatable")
    p.add_argument('--output', required=True, help='directory for state, report, tuned.yaml')
    p.add_argument('--generations', type=int, default=20)
    p.add_argument('--budget', type=float, metavar='MIN',
                   help='minutes of wall time; no generation starts after it')
    p.add_argument('--popsize', type=int, default=12)
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--sigma', type=float, default=0.25)
    p.add_argument('--duration', type=float, help="override every case's duration (s)")
    p.add_argument('--plants', type=int, help='override evaluation.plants.count')
    p.add_argument('--resume', action='store_true', help='continue from OUTPUT/state.pkl')
    p.add_argument('--no-figures', action='store_true')
    p.set_defaults(func=cmd_tune)


def load_space(name, lab_space=LAB_TEMPLATE, model=(), overrides=None):
    """Return the :class:`Space` of ``tune NAME``: a tuning YAML, or a lab file."""
    path = resolve_config(name)
    for f in model:
        load_parameter_files([f])          # unreadable model files fail here, named
    if lab_version(path) is not None:
        return Space.load(lab_space, overrides, lab=path, model=model)
    return Space.load(path, overrides, model=model)


def cmd_tune(args):
    """``wmr-formation tune``."""
    overrides = {}
    if args.duration is not None:
        overrides['duration'] = args.duration
    if args.plants is not None:
        overrides['plants'] = {'count': args.plants}
    if args.budget is not None and not (math.isfinite(args.budget) and args.budget > 0.0):
        print(f'wmr-formation tune: error: --budget must be > 0 minutes, not {args.budget}',
              file=sys.stderr)
        return 2
    from .inputs import UsageError
    try:
        space = load_space(args.space, args.lab_space, args.params_file, overrides)
        if space.cases and lab_version(resolve_config(args.space)) is not None:
            from .inputs import check_parameter_files
            check_parameter_files([resolve_config(args.space)] + list(args.params_file))
            _check_lab_cases(space)
        Evaluator(space)   # builds every case: a bad lab file fails here, not mid-run
    except (FileNotFoundError, KeyError, ValueError, yaml.YAMLError) as exc:
        message = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
        raise UsageError(f'{args.space}: {message}') from None
    best = tune(space, args.output, args.generations, args.popsize, args.seed, args.sigma,
                args.resume, figures=not args.no_figures, budget=args.budget)
    print(f'best objective {best["objective"]:.6g}; {Path(args.output) / "tuned.yaml"}')
    return 0


def _check_lab_cases(space):
    """Check every lab file among the cases as a simulated run (core/lab.py)."""
    from ..core.config import scenario_files
    from ..core.lab import check_lab
    for case in space.cases:
        path = resolve_config(case.scenario) if not str(case.scenario).isdigit() else None
        if path is not None and lab_version(path) is not None:
            files = scenario_files(case.scenario, space.variant, space.extra + case.extra)
            check_lab(path, load_parameter_files(files), simulator=True, duration=case.duration)
