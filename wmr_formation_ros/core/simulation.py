"""
Offline closed loop: the same core the ROS nodes run, without transport.

One control period of the loop, for step ``k`` at ``t_k = k T_c``:
the leader gives its reference at ``t_k``; the sensor measures every robot; the
controller computes voltages from the measurement with ``dt = t_k - t_{k-1}``; the
plant holds them (zero-order hold) until ``t_{k+1}``.  A lockstep ROS run executes
exactly this sequence across processes.
"""

from dataclasses import dataclass

import numpy as np

from .batch import Member, run as run_batch
from .config import load_parameter_files, node_parameters, scenario_files, WILDCARD
from .metrics import compute_metrics
from .model import RobotParameters
from .plant import PlantOptions, Sensor, SensorOptions, TeamPlant
from .series import derive

SIMULATOR_NODE = '/plant_simulator'
LEADER_NODE = '/virtual_leader'


def follower_node(name):
    """Fully qualified name of a robot's follower controller node."""
    return f'/{name}/follower_controller'


class Scenario:
    """A team configuration merged from ROS 2 parameter files."""

    def __init__(self, files, overrides=None):
        self.files = [str(f) for f in files]
        self.merged = load_parameter_files(files)
        if overrides:
            self.merged.setdefault(WILDCARD, {}).update(overrides)
        shared = self.merged.get(WILDCARD, {})
        if 'robots' not in shared:
            raise KeyError("parameter 'robots' (list of robot names) is missing")
        self.robots = [str(r) for r in shared['robots']]
        if len(set(self.robots)) != len(self.robots) or not self.robots:
            raise ValueError("parameter 'robots' must be a non-empty list of unique names")

    @classmethod
    def load(cls, scenario, variant='default', extra=(), overrides=None):
        """Load a shipped scenario (1, 2, 3 or a file) in the given variant."""
        return cls(scenario_files(scenario, variant, extra), overrides)

    def replicated(self, n_robots, spacing=2.0):
        """
        Return a copy with ``n_robots`` followers (for scaling studies).

        Follower j takes the formation vector and initial pose of follower
        ``j mod N`` of this scenario, its initial pose shifted by ``spacing`` metres
        per copy along -x so the robots do not coincide.
        """
        out = Scenario.__new__(Scenario)
        out.files = list(self.files)
        out.merged = {k: dict(v) for k, v in self.merged.items()
                      if not k.endswith('/follower_controller')}
        base = self.robots
        poses = self.initial_poses()
        names = [f'follower_{j + 1}' for j in range(n_robots)]
        out.merged[WILDCARD]['robots'] = names
        sim = out.merged.setdefault(SIMULATOR_NODE, {})
        for key in [k for k in sim if k.startswith('initial_poses.')]:
            del sim[key]
        for j, name in enumerate(names):
            src = base[j % len(base)]
            pose = poses[j % len(base)].copy()
            pose[0] -= spacing * (j // len(base))
            sim[f'initial_poses.{name}'] = pose.tolist()
            out.merged[follower_node(name)] = dict(self.merged.get(follower_node(src), {}))
        out.robots = names
        return out

    def simulator_params(self):
        """Parameters the plant simulator node sees."""
        return node_parameters(self.merged, SIMULATOR_NODE)

    def leader_params(self):
        """Parameters the virtual leader node sees."""
        return node_parameters(self.merged, LEADER_NODE)

    def follower_params(self, name):
        """Parameters one follower controller node sees."""
        return node_parameters(self.merged, follower_node(name))

    @property
    def duration(self):
        """Run length ``T_f`` in seconds."""
        shared = self.merged.get(WILDCARD, {})
        if 'scenario_duration' not in shared:
            raise KeyError("parameter 'scenario_duration' (s) is missing: set it in /** of the "
                           'file or give --duration')
        return float(shared['scenario_duration'])

    def initial_poses(self):
        """Return the initial poses (N, 3) from ``initial_poses.<robot>``."""
        params = self.simulator_params()
        poses = []
        for name in self.robots:
            key = f'initial_poses.{name}'
            if key not in params:
                raise KeyError(f'missing parameter {key!r}')
            pose = np.asarray(params[key], dtype=float)
            if pose.shape != (3,) or not np.all(np.isfinite(pose)):
                raise ValueError(f'parameter {key!r} must be 3 finite numbers [x, y, phi]')
            poses.append(pose)
        return np.array(poses)

    def formation(self):
        """Return the formation vectors ``rho`` (N,), ``theta`` (N,) of the followers."""
        rho = [float(self.follower_params(n)['formation.rho']) for n in self.robots]
        theta = [float(self.follower_params(n)['formation.theta']) for n in self.robots]
        return np.array(rho), np.array(theta)


class World:
    """The simulated robots and their pose sensor, as the plant simulator node runs them."""

    def __init__(self, params, initial_poses):
        self.robot = RobotParameters.from_params(params)
        self.plant = TeamPlant(self.robot, PlantOptions.from_params(params), initial_poses,
                               float(params['voltage_limit']))
        self.sensor = Sensor(SensorOptions.from_params(params))

    def measure(self):
        """Noisy poses of all robots (N, 3)."""
        return self.sensor.measure(self.plant.p)

    def advance(self, u, duration):
        """Hold ``u`` for ``duration``; return the applied (saturated) voltages."""
        return self.plant.advance(u, duration)


@dataclass
class RunResult:
    """Time series (dict of arrays, leading axis time) and metrics of one run."""

    series: dict
    metrics: dict
    robots: list
    controller: str


def simulate(scenario, controller=None, duration=None, progress=None):
    """
    Run the closed loop of ``scenario`` offline and record every series.

    Parameters
    ----------
    scenario : Scenario
        The team (parameter files merged).
    controller : {'proposed', 'comparison'}, optional
        Law of every follower (default: the ``controller`` parameter).
    duration : float, optional
        s of simulated time (default ``scenario_duration``).
    progress : callable, optional
        ``progress(total_steps)`` -> object with ``update(n)`` and ``close()`` (tqdm).

    Returns
    -------
    RunResult
        ``series`` (:mod:`.series`: K samples, arrays (K, N, 2), (K, N, 3), (K, 3)),
        ``metrics`` (:func:`.metrics.compute_metrics`), robot names and law.

    """
    duration = scenario.duration if duration is None else float(duration)
    member = Member.from_scenario(scenario, controller)
    kind = controller or str(member.followers[0]['controller'])
    result = run_batch([member], duration, record=True, progress=progress)
    rec = result.series
    series = {k: rec[k] for k in ('t', 'pose', 'pose_measured', 'u', 'u_commanded', 'e_measured',
                                  'z_dot_hat', 'v', 'v_hat', 'w_norm', 'alpha_m',
                                  'error_signal')}
    leader = rec['leader'][:, 0]
    series['leader'] = leader[:, 0:3]
    series['leader_dot'] = leader[:, 3:6]
    series['leader_ddot'] = leader[:, 6:9]
    form = rec['formation']   # (K, N, 6): the formation of every step (formation.changes.*)
    series.update(derive(series['pose'], series['v'], series['leader'], form[..., 0],
                         form[..., 1]))
    for key in ('safety_status', 'safety_margin', 'safety_wall_margin', 'min_distance'):
        if key in rec:      # a team whose followers filter (safety.enabled)
            series[key] = rec[key]
    if np.any(form[..., 2:] != 0.0):
        series['formation'] = np.ascontiguousarray(form)
    metrics = compute_metrics(series, scenario.robots)
    metrics.update(_safety_metrics(result, series))
    return RunResult(series, metrics, list(scenario.robots), kind)


def _safety_metrics(result, series):
    """Run metrics of the formation changes and, with the filter, of the filter."""
    met = result.robot_metrics()
    worst = float(np.max(met['max_recovery_s']))
    out = {'max_recovery_s': worst if np.isfinite(worst) else None}   # None: not recovered
    if 'min_distance' in series:
        status = series['safety_status']
        out.update(min_pair_distance=float(np.nanmin(series['min_distance'])),
                   safety_filtered_share=float(np.max(met['safety_filtered_share'])),
                   safety_braking_share=float(np.max(met['safety_braking_share'])),
                   safety_status_counts={int(c): int(np.sum(status == c))
                                         for c in np.unique(status[np.isfinite(status)])})
    return out
