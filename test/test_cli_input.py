"""Bad input to the command line: one line naming the file, key and reason, exit status 2."""

import numpy as np
import pytest

from wmr_formation_ros.bringup.run import RunOptions
from wmr_formation_ros.cli import main
from wmr_formation_ros.core.metrics import compute_metrics
from wmr_formation_ros.ros.known import closest, is_known


def params_file(tmp_path, body, name='extra.yaml'):
    path = tmp_path / name
    path.write_text('/**:\n  ros__parameters:\n' + body)
    return str(path)


def run_cli(capsys, *argv):
    """Return (exit status, stderr) of ``wmr-formation argv``."""
    try:
        code = main(list(argv))
    except SystemExit as exc:   # argparse
        code = exc.code
    err = capsys.readouterr().err
    return code, err


def one_line(err):
    lines = [line for line in err.splitlines() if not line.startswith('warning:')]
    assert len(lines) == 1, err
    assert 'Traceback' not in err
    return lines[0]


@pytest.mark.parametrize('argv, expected', [
    (['simulate', '--scenario', '7'], "no parameter file 'scenario_7'"),
    (['simulate', '--duration', '-5'], 'argument --duration: must be a positive number'),
    (['simulate', '--duration', 'x'], "argument --duration: not a number: 'x'"),
    (['run', '1', '--followers', '0'], 'argument --followers: must be at least 1'),
    (['run', '1', '--no-simulator', '--lockstep'], 'lockstep needs the plant simulator'),
    (['reproduce', '--output', 'x', '--jobs', '0'], 'argument --jobs'),
    (['bench', '--sizes', '10,a'], "argument --sizes: not an integer: 'a'"),
    (['plot', '/nonexistent/dir'], 'neither a rosbag2 directory'),
    (['metrics', '/nonexistent/bag'], 'not a rosbag2 directory'),
])
def test_wrong_arguments_exit_2_with_one_line(capsys, tmp_path, argv, expected):
    if argv[0] == 'simulate':
        argv = argv + ['--output', str(tmp_path / 'out')]
    code, err = run_cli(capsys, *argv)
    assert code == 2
    line = one_line(err)
    assert line.startswith('wmr-formation') and expected in line, line


@pytest.mark.parametrize('body, expected', [
    ('    proposed:\n      k_p: [10.0, "ten"]\n',
     "parameter 'proposed.k_p' must be a list of finite numbers, got [10.0, 'ten']"),
    ('    proposd:\n      k_p: [10.0, 10.0]\n',
     "unknown parameter 'proposd.k_p' (did you mean 'proposed.k_p'?)"),
    ('    proposed:\n      k_p: [-1.0, 10.0]\n', "parameter 'proposed.k_p' must be finite and"),
    ('    controller: pid\n', "parameter 'controller' must be one of"),
    ('  [1, 2\n', 'not a ROS 2 parameter file'),
])
@pytest.mark.parametrize('command', ['simulate', 'run'])
def test_invalid_parameter_files_name_file_key_and_reason(capsys, tmp_path, body, expected,
                                                          command):
    if command == 'simulate' and 'controller' in body:
        pytest.skip('simulate takes the law from --controller')
    path = params_file(tmp_path, body)
    argv = ['simulate', '--output', str(tmp_path / 'out')] if command == 'simulate' \
        else ['run', '1', '--output', str(tmp_path / 'out')]
    code, err = run_cli(capsys, *argv, '--params-file', path)
    assert code == 2
    line = one_line(err)
    assert path in line and expected in line, line
    assert not (tmp_path / 'out' / 'metrics.json').exists()


def test_config_is_a_deprecated_alias_and_unknown_keys_may_be_allowed(capsys, tmp_path):
    path = params_file(tmp_path, '    proposd:\n      k_p: [10.0, 10.0]\n')
    code, err = run_cli(capsys, 'simulate', '--config', path, '--output', str(tmp_path))
    assert code == 2 and '--config is deprecated; use --params-file' in err
    code, err = run_cli(capsys, 'simulate', '--params-file', path, '--allow-unknown-keys',
                        '--duration', '0.1', '--no-figures', '--output', str(tmp_path / 'o'))
    assert code == 0 and 'warning: ' in err and 'proposd.k_p' in err
    assert (tmp_path / 'o' / 'metrics.json').exists()


def test_known_parameters_come_from_the_nodes():
    for name in ('proposed.k_p', 'formation.rho', 'leader.amplitude', 'initial_poses.robot_9',
                 'pose_timeout', 'lockstep_timeout', 'scenario_duration', 'use_sim_time'):
        assert is_known(name), name
    assert not is_known('proposd.k_p') and not is_known('initial_poses.')
    assert closest('pose_timout') == 'pose_timeout'


def test_run_options_validate():
    assert RunOptions('1').lockstep and not RunOptions('1', simulator=False).lockstep
    for kwargs, text in (({'duration': -1.0}, 'duration'), ({'variant': 'x'}, 'variant'),
                         ({'followers_per_process': 0}, 'per process'),
                         ({'executor': 'multi'}, 'executor'), ({'domain_id': 300}, 'domain')):
        with pytest.raises(ValueError, match=text):
            RunOptions('1', **kwargs)


def test_metrics_cover_the_valid_window_and_say_which():
    k, n = 100, 2
    t = np.arange(k) * 0.02
    series = {'t': t, 'e': np.ones((k, n, 2)), 'u': np.ones((k, n, 2)),
              'u_commanded': np.ones((k, n, 2)), 'z_dot_hat': np.zeros((k, n, 2)),
              'z_dot': np.zeros((k, n, 2)), 'w_norm': np.ones((k, n, 2)),
              'alpha_m': np.ones((k, n, 2))}
    series['e'][:30] = np.nan   # no leader reference yet
    metrics = compute_metrics(series, ['a', 'b'])
    assert metrics['window']['start_s'] == pytest.approx(0.6)
    assert metrics['window']['end_s'] == pytest.approx(2.0)
    assert metrics['window']['samples'] == 70 and 'leader reference' in metrics['window']['rule']
    assert metrics['mean']['rms_e1'] == pytest.approx(1.0)
    assert metrics['samples'] == 100 and metrics['duration_s'] == pytest.approx(2.0)
    series['u_commanded'][30:40, 1] = np.nan   # follower b answered with zeros (fail-safe)
    series['alpha_m'][-1, 1] = np.nan
    series['u_commanded'][50, 1] = 3.0
    metrics = compute_metrics(series, ['a', 'b'])
    assert metrics['window']['controller_samples'] == [70, 60]
    b = metrics['followers'][1]
    assert b['max_abs_u_commanded'] == 3.0 and b['final_alpha_m1'] == 1.0
    series['e'][:] = np.nan
    assert compute_metrics(series, ['a', 'b'])['mean']['rms_e1'] is None


def test_shipped_parameter_files_are_valid():
    """Every shipped ROS parameter file passes the key and type check (the CLI skips them)."""
    from wmr_formation_ros.cli import _shipped
    from wmr_formation_ros.core.config import config_dir
    from wmr_formation_ros.ros.known import check_files
    files = [f for f in sorted(config_dir().glob('*.yaml'))
             if 'ros__parameters' in f.read_text() and _shipped(f)]
    assert len(files) >= 6
    for path in files:
        assert check_files([path]) == [], path


def test_cli_skips_only_the_shipped_files(tmp_path):
    """A user's file with a typo is still refused although the shipped ones are skipped."""
    from wmr_formation_ros import cli
    from wmr_formation_ros.core.config import config_dir
    bad = tmp_path / 'mine.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    proposd:\n      omega: 1.0\n')
    cli.check_parameter_files([config_dir() / 'paper.yaml'])
    with pytest.raises(cli.UsageError, match='unknown parameter'):
        cli.check_parameter_files([config_dir() / 'paper.yaml', bad])
