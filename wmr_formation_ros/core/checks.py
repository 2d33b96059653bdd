"""
Pass/fail verdicts of a run against thresholds a user writes (``metrics BAG --check``).

A threshold file is YAML; every key is optional, unknown keys are an error::

    formation_error:              # ||e_i|| = ||h(p_i) - z_d|| (eq. (9)) of every follower
      after_s: 5.0                # s, the transient left out (default 0)
      max_m: 0.30                 # m, largest error after after_s
      rms_m: 0.10                 # m, rms error after after_s
    saturation_share_max: 0.05    # share of control periods with a saturated wheel
    min_distance_min_m: 0.5       # m, closest approach of any two robots
    failsafe_events_max: 0        # fail-safe onsets (zero voltages instead of the law)
    control_period_misses_max: 0  # control periods without a voltage command

Per-follower quantities are judged on the worst follower.  A quantity the run does not
hold (e.g. no controller state in the bag) fails: a CI gate must not pass silently.
"""

from dataclasses import dataclass
import math

import numpy as np

FORMATION_KEYS = ('after_s', 'max_m', 'rms_m')
# threshold key -> (fact key, 'max' or 'min' bound, per follower)
BOUNDS = {
    'saturation_share_max': ('saturated_share', 'max', True),
    'min_distance_min_m': ('min_distance_m', 'min', False),
    'failsafe_events_max': ('failsafe_events', 'max', True),
    'control_period_misses_max': ('control_period_misses', 'max', True),
}


@dataclass(frozen=True)
class Verdict:
    """One check: what was measured against which bound."""

    name: str
    measured: object      # float, or None when the run does not hold the quantity
    bound: float
    kind: str             # 'max': measured <= bound passes; 'min': measured >= bound
    where: str = ''       # the worst follower, if per follower

    @property
    def passed(self):
        """Return whether the check holds (an unknown measurement fails)."""
        if self.measured is None or not math.isfinite(self.measured):
            return False
        return self.measured <= self.bound if self.kind == 'max' else self.measured >= self.bound

    def line(self):
        """One line of text: ``PASS name: measured <= bound (where)``."""
        op = '<=' if self.kind == 'max' else '>='
        value = 'not in the run' if self.measured is None else f'{self.measured:.6g}'
        where = f' ({self.where})' if self.where else ''
        verdict = 'PASS' if self.passed else 'FAIL'
        return f'{verdict} {self.name}: {value} {op} {self.bound:g}{where}'


def _number(value, key):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f'{key}: expected a finite number, got {value!r}')
    return float(value)


def parse_thresholds(document):
    """
    Validate a threshold document (the parsed YAML); returns it with floats.

    Raises
    ------
    ValueError
        Naming the key of an unknown entry or a value that is not a finite number.

    """
    if not isinstance(document, dict) or not document:
        raise ValueError('expected a mapping of thresholds (see core/checks.py)')
    out = {}
    for key, value in document.items():
        if key == 'formation_error':
            if not isinstance(value, dict):
                raise ValueError('formation_error: expected a mapping with after_s, max_m, rms_m')
            unknown = set(value) - set(FORMATION_KEYS)
            if unknown:
                raise ValueError(f'formation_error.{sorted(unknown)[0]}: unknown key '
                                 f'(known: {", ".join(FORMATION_KEYS)})')
            out[key] = {k: _number(v, f'formation_error.{k}') for k, v in value.items()}
        elif key in BOUNDS:
            out[key] = _number(value, key)
        else:
            raise ValueError(f'{key}: unknown key (known: formation_error, '
                             f'{", ".join(BOUNDS)})')
    return out


def formation_error_after(t, e, after_s):
    """
    Largest and rms error norm of every follower for ``t >= after_s``.

    Parameters
    ----------
    t : ndarray, shape (K,)
        s.
    e : ndarray, shape (K, N, 2)
        Formation errors, m; non-finite samples are skipped.
    after_s : float
        s, start of the judged window.

    Returns
    -------
    (list, list)
        Per follower ``max ||e||`` and ``rms ||e||`` (None without a finite sample).

    """
    norm = np.linalg.norm(np.asarray(e, dtype=float), axis=-1)[np.asarray(t) >= after_s]
    maxima, rms = [], []
    for i in range(norm.shape[1]):
        x = norm[:, i][np.isfinite(norm[:, i])]
        maxima.append(float(x.max()) if x.size else None)
        rms.append(float(np.sqrt(np.mean(x ** 2))) if x.size else None)
    return maxima, rms


def _worst(values, names, kind):
    known = [(v, n) for v, n in zip(values, names) if v is not None and math.isfinite(v)]
    if len(known) < len(values) or not known:
        missing = [n for v, n in zip(values, names) if v is None or not math.isfinite(v)]
        return None, ', '.join(missing)
    value, name = max(known) if kind == 'max' else min(known)
    return value, name


def evaluate(thresholds, facts, names):
    """
    Judge a run.

    Parameters
    ----------
    thresholds : dict
        From :func:`parse_thresholds`.
    facts : dict
        ``t`` (K,), ``e`` (K, N, 2), per follower lists ``saturated_share``,
        ``failsafe_events``, ``control_period_misses`` (None where unknown) and the
        team's ``min_distance_m`` (float or None).
    names : list of str
        Follower names, in the order of the per-follower lists.

    Returns
    -------
    list of Verdict

    """
    verdicts = []
    formation = thresholds.get('formation_error')
    if formation:
        after = formation.get('after_s', 0.0)
        maxima, rms = formation_error_after(facts['t'], facts['e'], after)
        for key, values, label in (('max_m', maxima, 'max'), ('rms_m', rms, 'rms')):
            if key in formation:
                value, where = _worst(values, names, 'max')
                verdicts.append(Verdict(f'formation error {label} after {after:g} s (m)', value,
                                        formation[key], 'max', where))
    for key, (fact, kind, per_follower) in BOUNDS.items():
        if key not in thresholds:
            continue
        if per_follower:
            value, where = _worst(facts.get(fact, [None] * len(names)), names, kind)
        else:
            value, where = facts.get(fact), ''
        verdicts.append(Verdict(fact, value, thresholds[key], kind, where))
    return verdicts
