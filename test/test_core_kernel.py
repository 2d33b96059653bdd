"""
The compiled step equals the readable numpy reference; a batch equals separate runs.

The compiled kernel (:mod:`wmr_formation_ros.core.kernel`) and the vectorized numpy
form of :mod:`wmr_formation_ros.core.controllers` implement the same step; both are
run side by side on long closed loops (the numpy path is what a robot computer
without numba runs).
"""

from dataclasses import replace

import numpy as np
import pytest

from wmr_formation_ros.core import batch, kernel
from wmr_formation_ros.core.controllers import build_controller
from wmr_formation_ros.core.formation import formation_rate_matrix, jacobian, output
from wmr_formation_ros.core.model import RobotParameters
from wmr_formation_ros.core.plant import plant_coefficients, PlantOptions, TeamPlant
from wmr_formation_ros.core.simulation import Scenario

pytestmark = pytest.mark.skipif(not kernel.COMPILED, reason='numba not installed')
KINDS = ('proposed', 'comparison')
INPUTS = {
    'paper': {'rbf.input': 'paper'},
    'body_velocity': {'rbf.input': 'body_velocity'},
}


def _closed_loop(scenario, kind, compiled, seconds, overrides=None, moving=False):
    """Step controller and plant from Python, as the nodes do (lockstep order)."""
    views = [dict(scenario.follower_params(n), **(overrides or {})) for n in scenario.robots]
    rho, theta = scenario.formation()
    ctrl = build_controller(views[0], rho, theta, kind, compiled=compiled)
    sim = scenario.simulator_params()
    plant = TeamPlant(RobotParameters.from_params(sim), PlantOptions.from_params(sim),
                      scenario.initial_poses(), 24.0)   # plant paths: test_core_plant
    rng = np.random.default_rng(4)
    period = 0.02
    us = []
    for k in range(int(round(seconds / period))):
        t = k * period
        z_d = np.array([np.cos(0.2 * t), np.sin(0.2 * t)]) * 2.0
        z_dd = np.array([-np.sin(0.2 * t), np.cos(0.2 * t)]) * 0.4
        z_ddd = -0.04 * z_d
        if moving and k == 50:
            ctrl.set_formation(rho * 1.1, theta, np.tile([0.05, 0.01, 0.0, 0.0], (len(rho), 1)))
        pose = plant.p + rng.normal(scale=0.003, size=plant.p.shape)
        out = ctrl.step(pose, z_d, z_dd, z_ddd, period if k else 0.0)
        plant.advance(out.u, period)
        us.append(out.u)
    return ctrl, plant, np.array(us)


@pytest.mark.parametrize('mode', sorted(INPUTS))
@pytest.mark.parametrize('kind', KINDS)
def test_compiled_step_equals_numpy_reference_step_by_step(kind, mode):
    """From the same random states, every output of a step agrees to 1e-12."""
    sc = Scenario.load(1, 'corrected')
    rho, theta = sc.formation()
    view = dict(sc.follower_params(sc.robots[0]), **INPUTS[mode])
    a = build_controller(view, rho, theta, kind, compiled=True)
    b = build_controller(view, rho, theta, kind, compiled=False)
    rng = np.random.default_rng(1)
    for k in range(50):
        pose, ref = rng.normal(size=(4, 3)), [rng.normal(size=2) for _ in range(3)]
        dt = rng.uniform(0.0, 0.05, size=4) if k else 0.0
        oa, ob = a.step(pose, *ref, dt), b.step(pose, *ref, dt)
        for name in ('u', 'u_commanded', 'z', 'e', 'z_dot_hat', 'v_hat', 'error_signal', 'w_norm',
                     'alpha_m'):
            np.testing.assert_allclose(getattr(oa, name), getattr(ob, name), rtol=1e-12,
                                       atol=1e-12, err_msg=name)
    np.testing.assert_allclose(a.w, b.w, rtol=1e-12, atol=1e-12)


# the comparison law saturates bang-bang with the body input: chaotic, so only step by step
@pytest.mark.parametrize('kind, mode', [('proposed', 'paper'), ('proposed', 'body_velocity'),
                                        ('comparison', 'paper')])
def test_compiled_step_equals_numpy_reference_on_a_long_run(kind, mode):
    """20 s of closed loop: voltages, poses, weights agree to 1e-9 (compiled vs numpy)."""
    sc = Scenario.load(1, 'corrected')
    a_ctrl, a_plant, a_u = _closed_loop(sc, kind, True, 20.0, INPUTS[mode])
    b_ctrl, b_plant, b_u = _closed_loop(sc, kind, False, 20.0, INPUTS[mode])
    assert a_ctrl.compiled and not b_ctrl.compiled
    np.testing.assert_allclose(a_u, b_u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a_plant.p, b_plant.p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a_ctrl.w, b_ctrl.w, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a_ctrl.alpha, b_ctrl.alpha, rtol=0, atol=1e-9)
    assert np.abs(a_u).max() > 1.0   # the robots were driven


@pytest.mark.parametrize('kind', KINDS)
def test_compiled_step_equals_numpy_with_a_moving_formation(kind):
    """The formation-rate terms (drift with q_dot, R q_dot) agree too."""
    sc = Scenario.load(2, 'corrected')
    a_ctrl, _, a_u = _closed_loop(sc, kind, True, 4.0, moving=True)
    b_ctrl, _, b_u = _closed_loop(sc, kind, False, 4.0, moving=True)
    np.testing.assert_allclose(a_u, b_u, rtol=0, atol=1e-9)


def test_observer_coefficients_equal_the_matrix_exponential():
    """The kernel's real-arithmetic ZOH matrices equal observer.zoh_matrices (3 damping cases)."""
    from wmr_formation_ros.core.observer import zoh_matrices
    out = np.empty(6)
    for delta, gamma in ((0.04, 2.0), (0.04, 3.0), (0.2, 0.5), (1.0, 2.0 + 1e-12)):
        for dt in (1e-9, 0.001, 0.02, 0.5):
            Phi, Gamma = zoh_matrices(np.array([delta]), np.array([gamma]), dt)
            kernel.observer_coefficients(delta, gamma, dt, out)
            expected = [Phi[0, 0, 0], Phi[0, 0, 1], Gamma[0, 0], Phi[0, 1, 0], Phi[0, 1, 1],
                        Gamma[0, 1]]
            np.testing.assert_allclose(out, expected, rtol=1e-9, atol=1e-12)


def test_kernel_moving_formation_terms_match_formation_functions():
    """R q_dot of the kernel is formation_rate_matrix; its output z is (9)."""
    sc = Scenario.load(1, 'corrected')
    rho, theta = sc.formation()
    ctrl = build_controller(sc.follower_params(sc.robots[0]), rho, theta, 'proposed')
    p = sc.initial_poses()
    out = ctrl.step(p, np.zeros(2), np.zeros(2), np.zeros(2), 0.0)
    np.testing.assert_allclose(out.z, output(p, rho, theta), rtol=0, atol=1e-14)
    q = np.tile([0.3, -0.2], (len(rho), 1))
    R = formation_rate_matrix(p, rho, theta)
    ctrl.formation_rates[:, :2] = q
    ctrl.observer.pi2[:] = 0.0
    out = ctrl.step(p, np.zeros(2), np.zeros(2), np.zeros(2), 1e-12)
    J = jacobian(p, rho, theta)
    expected = np.einsum('nij,nj->ni', np.linalg.inv(J),
                         out.z_dot_hat - np.einsum('nij,nj->ni', R, q))
    np.testing.assert_allclose(out.v_hat, expected, rtol=1e-9, atol=1e-9)


def _members(variants):
    out = []
    for scenario, kind, seed, scale in variants:
        sc = Scenario.load(scenario, 'corrected')
        m = batch.Member.from_scenario(sc, kind, seed=seed)
        if scale != 1.0:
            sim = sc.simulator_params()
            robot = replace(RobotParameters.from_params(sim), m_c=10.0 * scale)
            m.plant = plant_coefficients(robot, PlantOptions.from_params(sim), m.n)
        out.append(m)
    return out


def test_batch_of_k_equals_k_separate_runs():
    """Scenarios, laws, seeds and plants mixed in one batch equal their separate runs."""
    variants = [(1, 'proposed', 0, 1.0), (2, 'comparison', 3, 1.0), (3, 'proposed', 5, 1.3),
                (1, 'comparison', 9, 0.7)]
    together = batch.run(_members(variants), 10.0, parallel=True)
    metrics = together.robot_metrics()
    for m, variant in enumerate(variants):
        alone = batch.run(_members([variant]), 10.0, parallel=False)
        sl = together.robots(m)
        np.testing.assert_allclose(together.acc[sl], alone.acc, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(together.w[sl], alone.w, rtol=1e-12, atol=1e-12)
        single = alone.robot_metrics()
        for key in ('rms_e1', 'rms_u2', 'max_e_window'):
            np.testing.assert_allclose(metrics[key][sl], single[key], rtol=1e-12)
    assert not metrics['diverged'].any()


def test_batch_blocks_do_not_change_the_result():
    """Splitting the run into kernel calls of other lengths gives the same result."""
    a = batch.run(_members([(1, 'proposed', 0, 1.0)]), 6.0, block=512)
    b = batch.run(_members([(1, 'proposed', 0, 1.0)]), 6.0, block=37)
    np.testing.assert_array_equal(a.acc, b.acc)


def test_pose_delay_and_drop_change_the_run_reproducibly():
    """A delayed or lossy pose stream is a different but seeded, repeatable run."""
    base = _members([(1, 'proposed', 0, 1.0)])
    delayed = _members([(1, 'proposed', 0, 1.0)])
    delayed[0].delay_steps = 3
    lossy = _members([(1, 'proposed', 0, 1.0)])
    lossy[0].drop_probability = 0.2
    runs = [batch.run(m, 8.0).robot_metrics()['rms_e1'] for m in (base, delayed, lossy)]
    assert not np.allclose(runs[0], runs[1]) and not np.allclose(runs[0], runs[2])
    again = _members([(1, 'proposed', 0, 1.0)])
    again[0].drop_probability = 0.2
    np.testing.assert_array_equal(batch.run(again, 8.0).robot_metrics()['rms_e1'], runs[2])


# ---- the ahead-of-time extension (core/aot.py) -----------------------------------------------

needs_extension = pytest.mark.skipif(
    kernel.BACKEND != 'aot', reason=f'kernel extension not in use (backend {kernel.BACKEND})')


@needs_extension
@pytest.mark.parametrize('kind', KINDS)
def test_extension_equals_numba_jit_on_a_closed_loop(kind, monkeypatch):
    """The extension and numba's JIT run the same source: a 10 s batch agrees to 1e-12."""
    assert kernel.jit(), 'numba is needed to compare'
    sc = Scenario.load(1, 'default')
    member = batch.Member.from_scenario(sc, kind)
    aot = batch.run([member], 10.0, record=True, parallel=False)
    assert kernel.batch_function(False) is not kernel.JIT['run_batch_serial']
    monkeypatch.setattr(kernel, 'batch_function', lambda parallel: kernel.JIT['run_batch_serial'])
    jit = batch.run([member], 10.0, record=True, parallel=False)
    np.testing.assert_allclose(aot.acc, jit.acc, rtol=1e-12, atol=1e-12)
    for name in ('u', 'u_commanded', 'v_hat', 'w_norm'):
        np.testing.assert_allclose(aot.series[name], jit.series[name], rtol=1e-12, atol=1e-12)


@needs_extension
def test_extension_controller_and_plant_equal_numba_jit():
    """Node entry points: one controller step and one plant hold agree to 1e-12."""
    assert kernel.jit()
    sc = Scenario.load(1, 'default')
    rho, theta = sc.formation()
    results = []
    for fn_step, fn_plant in ((kernel.control_step, kernel.plant_advance),
                              (kernel.JIT['control_step'], kernel.JIT['plant_advance'])):
        ctrl = build_controller(sc.follower_params(sc.robots[0]), rho, theta, 'proposed')
        plant = TeamPlant(RobotParameters.from_params(sc.simulator_params()),
                          PlantOptions.from_params(sc.simulator_params()), sc.initial_poses(),
                          24.0)
        us = []
        for k in range(200):
            inp = ctrl._input(plant.p.copy(), np.array([0.1 * k, 0.0]), np.array([0.5, 0.0]),
                              np.zeros(2), 0.02 if k else 0.0)
            out = np.empty((ctrl.n, kernel.N_OUT))
            fn_step(inp, ctrl.table, ctrl.form, ctrl.rbf.centers, ctrl.inv_width_sq,
                    ctrl.rbf.code, ctrl.state, ctrl.flags, ctrl.w, out, ctrl._valid)
            u = np.ascontiguousarray(out[:, 0:2])
            fn_plant(plant.coefficients, plant.p, plant.v, u, 0.02 * k, 20, 0.001, True)
            us.append(u)
        results.append((np.array(us), plant.p.copy(), ctrl.w.copy()))
    for a, b in zip(*results):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def _install_extension(monkeypatch, fake):
    """Make ``from . import _kernel_aot`` in :mod:`kernel` find ``fake``; enable the AOT path."""
    import sys
    from wmr_formation_ros import core
    monkeypatch.setitem(sys.modules, 'wmr_formation_ros.core._kernel_aot', fake)
    monkeypatch.setattr(core, '_kernel_aot', fake, raising=False)
    monkeypatch.delenv('WMR_FORMATION_NO_AOT', raising=False)
    monkeypatch.delenv('WMR_FORMATION_NO_NUMBA', raising=False)


def test_stale_extension_is_refused(monkeypatch):
    """An extension built from another kernel.py is ignored (with a warning), never run."""
    class Stale:
        __file__ = '_kernel_aot.so'

        @staticmethod
        def source_hash():
            return kernel.source_hash() ^ 1

        @staticmethod
        def cpu_features():
            return kernel.cpu_features()

    _install_extension(monkeypatch, Stale)
    with pytest.warns(RuntimeWarning, match='another version'):
        assert kernel._load_aot() is None
    Stale.source_hash = staticmethod(kernel.source_hash)
    assert kernel._load_aot() is Stale


@needs_extension
def test_nodes_core_path_imports_no_numba():
    """With the extension, a follower's and the simulator's core never import numba."""
    import subprocess
    import sys
    code = """
import sys
import numpy as np
from wmr_formation_ros.core import kernel
from wmr_formation_ros.core.controllers import build_controller
from wmr_formation_ros.core.simulation import Scenario, World
sc = Scenario.load(1, 'default')
ctrl = build_controller(sc.follower_params(sc.robots[0]), [1.5], [0.3], 'proposed')
out = ctrl.step(np.zeros((1, 3)), np.zeros(2), np.zeros(2), np.zeros(2), 0.0)
World(sc.simulator_params(), sc.initial_poses()).advance(np.ones((4, 2)), 0.02)
print(kernel.BACKEND, ctrl.compiled, any(m.split('.')[0] == 'numba' for m in sys.modules))
"""
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            check=True)
    assert result.stdout.split() == ['aot', 'True', 'False'], result.stdout + result.stderr


def test_extension_built_for_a_richer_cpu_is_refused(monkeypatch):
    """An extension compiled where the CPU had an extension this one lacks is not loaded."""
    here = kernel.cpu_features()
    if here < 0:
        pytest.skip('no /proc/cpuinfo flags')
    missing = next(i for i in range(len(kernel.ISA_FLAGS)) if not here >> i & 1) \
        if here != (1 << len(kernel.ISA_FLAGS)) - 1 else None
    if missing is None:
        pytest.skip('this CPU has every listed extension')

    class Foreign:
        __file__ = '_kernel_aot.so'
        source_hash = staticmethod(kernel.source_hash)

        @staticmethod
        def cpu_features():
            return here | 1 << missing

    _install_extension(monkeypatch, Foreign)
    with pytest.warns(RuntimeWarning, match='instruction-set'):
        assert kernel._load_aot() is None
    Foreign.cpu_features = staticmethod(lambda: here & 1)   # built on a poorer CPU: fine
    assert kernel._load_aot() is Foreign
