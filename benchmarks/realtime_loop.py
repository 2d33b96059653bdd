"""
Real-time loop at 50 Hz: latency, missed control periods, CPU and memory per node.

    .venv/bin/python benchmarks/realtime_loop.py --followers 4 --duration 60 \
        [--per-process K] [--executor events|single]

Starts the followers, the leader (real time) and then the plant simulator
(``mode: realtime``, ``stats_path``).  The simulator measures, per robot and
control period, the **loop latency** from just before it publishes the robot's
pose to the first voltage message it receives from that robot afterwards, and
counts a **missed control period** when no voltage message of the robot
arrived before the next pose was published (the follower answers every pose
with exactly one message).  The first ``--skip`` s (discovery burst) are left
out.  CPU = utime + stime from /proc/<pid>/stat over the measured window, RSS
from /proc/<pid>/status at its end.  ``--followers`` may list several team sizes
(the capacity search of BENCHMARKS.md).

The real-time curve of issue #21: ``--figure-eight`` runs the grid team of
``config/team_32_figure_eight.yaml`` with N followers
(:func:`wmr_formation_ros.bringup.team.write_figure_eight_team`), ``--per-process -1``
the bringup's default layout (one ``follower_team`` process per core,
:func:`~wmr_formation_ros.bringup.team.default_followers_per_process`); the simulator's
record then gives each follower's tracking: the rms of ``||e||`` (true poses) over the
last 5 s of the run.

    .venv/bin/python benchmarks/realtime_loop.py --figure-eight --per-process -1 \
        --followers 4,8,16,32,64 --duration 40 --json curve.json --plot curve.png \
        [--add other_layout.json]

Each run is also simulated offline over the same length (= lockstep to round-off):
``tracking_within_goal`` says whether every follower's real-time rms is within
1.5 x (+ 5 mm) of its offline rms (issue #21 item 2).  ``--plot-only --add F.json
--plot P.png`` redraws a saved curve.
"""

import argparse
import json
import statistics
import sys
import time

from harness import cpu_seconds, machine, percentile, rss_mb, Team, write_report
import numpy as np
from wmr_formation_ros.bringup.team import default_followers_per_process
from wmr_formation_ros.core.simulation import Scenario
from wmr_formation_ros.interface.record import read_record


def _last_rms(t, e, window):
    """Rms over the last ``window`` s of ``||e||`` (K, N, 2), per follower."""
    e = np.linalg.norm(e, axis=2)
    last = (t >= t[-1] - window) & np.all(np.isfinite(e), axis=1)
    return np.sqrt(np.mean(e[last] ** 2, axis=0))


def final_rms(record, files, window=5.0):
    """Rms ``||e||`` (m, true poses) of every follower over the last ``window`` s; end time."""
    rho, theta = Scenario(files).formation()
    series = read_record(record, rho, theta)
    return _last_rms(series['t'], series['e'], window), float(series['t'][-1])


def offline_rms(files, duration, window=5.0):
    """Run the same team offline (= lockstep to round-off) for ``duration`` s: final rms."""
    from wmr_formation_ros.core.simulation import simulate
    series = simulate(Scenario(files), duration=duration).series
    return _last_rms(series['t'], series['e'], window)


def run_once(n, duration, skip, executor, per_process, figure_eight=False, transport='per-robot'):
    """One real-time run; return the figures."""
    with Team(n, executor, figure_eight=figure_eight) as team:
        tags = team.start_followers(per_process, team_transport=transport == 'team')
        team.start('virtual_leader', 'virtual_leader')
        for tag in tags:
            team.wait_log(tag, 'controller, rho=', 120)
        stats = team.workdir / 'stats.json'
        record = team.workdir / 'record.npz'
        team.start('plant_simulator', 'plant_simulator', (), [
            '-p', f'duration:={float(skip + duration + 15.0)}', '-p', f'stats_path:={stats}',
            '-p', f'stats_skip:={float(skip)}', '-p', f'record_path:={record}'])
        team.wait_log('plant_simulator', 'realtime simulation', 60)
        time.sleep(skip)
        pids = {tag: proc.pid for tag, proc in team.procs.items()}
        cpu0 = {tag: cpu_seconds(pid) for tag, pid in pids.items()}
        t0 = time.monotonic()
        time.sleep(duration)
        cpu = {tag: (cpu_seconds(pid) - cpu0[tag]) / (time.monotonic() - t0) * 100.0
               for tag, pid in pids.items()}
        rss = {tag: rss_mb(pid) for tag, pid in pids.items()}
        team.procs['plant_simulator'].wait(30)
        data = json.loads(stats.read_text())
        rms, t_end = final_rms(record, team.files)
        offline = offline_rms(team.files, t_end)
    lat = [x for r in data['robots'] for x in data['latency_us'][r]]
    ticks = data['tick_period_us']
    per_node = per_process if per_process > 1 else 1
    follower_cpu = [cpu[t] for t in tags]
    return {
        'followers': n, 'per_process': per_process, 'transport': transport,
        'periods': data['periods'],
        'missed': sum(data['missed'].values()), 'missed_by_robot': data['missed'],
        'missed_share': sum(data['missed'].values()) / max(1, n * data['periods']),
        'final_5s_rms_m': {'median': float(np.median(rms)), 'max': float(np.max(rms)),
                           'by_robot': dict(zip(team.robots, rms.tolist()))},
        'offline_final_5s_rms_m': {'median': float(np.median(offline)),
                                   'max': float(np.max(offline)),
                                   'by_robot': dict(zip(team.robots, offline.tolist()))},
        # issue #21 item 2: every follower within 1.5 x (+ 5 mm) of the same team offline
        'tracking_within_goal': bool(np.all(rms <= 1.5 * offline + 0.005)),
        'latency_us': {'p50': percentile(lat, 50), 'p99': percentile(lat, 99),
                       'max': max(lat), 'samples': len(lat)},
        'tick_period_us': {'p50': percentile(ticks, 50), 'p99': percentile(ticks, 99),
                           'max': max(ticks)},
        'cpu_percent': {'follower_process_median': statistics.median(follower_cpu),
                        'per_follower': sum(follower_cpu) / n,
                        'follower_process_max': max(follower_cpu),
                        'per_follower_node': statistics.median(follower_cpu) / per_node,
                        'simulator': cpu['plant_simulator'], 'leader': cpu['virtual_leader'],
                        'total': sum(cpu.values())},
        'rss_mb': {'follower_process_median': statistics.median(rss[t] for t in tags),
                   'simulator': rss['plant_simulator'], 'leader': rss['virtual_leader']}}


def tracking_ratio(run):
    """Worst follower's ``(final-5-s rms - 5 mm) / offline rms`` (goal <= 1.5, item 2)."""
    rt, off = run['final_5s_rms_m']['by_robot'], run['offline_final_5s_rms_m']['by_robot']
    return max((rt[r] - 0.005) / off[r] for r in rt)


def plot_curve(runs, path, title=''):
    """Draw the real-time curve (issue #21 item 1): missed share, latency, tracking vs N."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    def group(r):   # (transport, default layout)
        return (r.get('transport', 'per-robot'),
                r['per_process'] == default_followers_per_process(r['followers']))
    groups = sorted({group(r) for r in runs}, key=lambda g: (g[0] != 'team', not g[1]))
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), constrained_layout=True)
    styles = {('team', True): '-o', ('per-robot', True): '--s', ('per-robot', False): ':^',
              ('team', False): '-.v'}
    for key in groups:
        sel = sorted((r for r in runs if group(r) == key), key=lambda r: r['followers'])
        n = [r['followers'] for r in sel]
        tag = ('team transport' if key[0] == 'team' else 'per-robot topics') + (
            ', default layout' if key[1] else ', one process per follower')
        style = styles[key]
        axes[0].plot(n, [max(100 * r['missed_share'], 0.01) for r in sel], style, label=tag)
        axes[1].plot(n, [r['latency_us']['p99'] / 1e3 for r in sel], style,
                     label=f'p99, {tag}')
        axes[1].plot(n, [r['latency_us']['p50'] / 1e3 for r in sel], style, alpha=0.5,
                     label=f'p50, {tag}')
        if all('offline_final_5s_rms_m' in r for r in sel):
            axes[2].plot(n, [tracking_ratio(r) for r in sel], style, label=tag)
    axes[0].axhline(0.1, color='r', ls=':', label='goal: 0.1 %')
    axes[1].axhline(5.0, color='r', ls=':', label='goal: p99 5 ms')
    axes[2].axhline(1.5, color='r', ls=':', label='goal: 1.5')
    for ax, ylabel in zip(axes, ('missed control periods (%, 0.01 = none)',
                                 'pose -> command latency (ms)',
                                 'worst follower: (rms - 5 mm) / offline rms')):
        ax.set_xscale('log', base=2)
        ax.set_xlabel('simulated followers (50 Hz, real time)')
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_yscale('log')
    fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--followers', default='4', help='team sizes, comma-separated')
    parser.add_argument('--duration', type=float, default=60.0, help='measured s')
    parser.add_argument('--skip', type=float, default=3.0, help='s left out at the start')
    parser.add_argument('--executor', choices=('events', 'single'), default='events')
    parser.add_argument('--per-process', type=int, default=1,
                        help='followers per process (> 1: follower_team); 0 = all in one; '
                        '-1 = the bringup default (one follower_team process per core)')
    parser.add_argument('--transport', choices=('per-robot', 'team'), default='per-robot',
                        help="'team': /team/poses and /team/wheel_voltages (follower_team)")
    parser.add_argument('--figure-eight', action='store_true',
                        help="the grid team of config/team_32_figure_eight.yaml's kind")
    parser.add_argument('--json', help='write the figures to this file')
    parser.add_argument('--plot', help='draw the curve (PNG) from this run and --add')
    parser.add_argument('--add', action='append', default=[],
                        help='JSON of an earlier run whose runs join the plot (repeatable)')
    parser.add_argument('--plot-only', action='store_true',
                        help='no run: plot the --add files only')
    args = parser.parse_args()
    added = [r for path in args.add for r in json.loads(open(path).read())['runs']]
    if args.plot_only:
        plot_curve(added, args.plot)
        return 0
    facts = machine()
    print(f"{facts['date']}, nproc {facts['nproc']}, {facts['cpu']}, load {facts['loadavg']}, "
          f'executor {args.executor}, {args.duration} s measured after {args.skip} s')
    print('\n| followers | per process | periods | missed (share) | latency p50 / p99 / max '
          '(ms) | tick p99 (ms) | CPU % per follower | sim % | leader % | final-5-s rms '
          'median / max (mm) | RSS MB follower proc / sim |')
    print('|---|---|---|---|---|---|---|---|---|---|---|')
    out = []
    for n in (int(x) for x in args.followers.split(',')):
        per = args.per_process or n
        if per < 0:
            per = default_followers_per_process(n)
        r = run_once(n, args.duration, args.skip, args.executor, per, args.figure_eight,
                     args.transport)
        out.append(r)
        lat, c, m = r['latency_us'], r['cpu_percent'], r['rss_mb']
        rms = r['final_5s_rms_m']
        print(f"| {n} | {per} | {r['periods']} | {r['missed']} ({100 * r['missed_share']:.2f} "
              f"%) | {lat['p50'] / 1e3:.2f} / {lat['p99'] / 1e3:.2f} / {lat['max'] / 1e3:.2f} "
              f"| {r['tick_period_us']['p99'] / 1e3:.1f} | {c['per_follower']:.2f} "
              f"| {c['simulator']:.1f} | {c['leader']:.1f} "
              f"| {rms['median'] * 1e3:.1f} / {rms['max'] * 1e3:.1f} "
              f"(offline {r['offline_final_5s_rms_m']['median'] * 1e3:.1f} / "
              f"{r['offline_final_5s_rms_m']['max'] * 1e3:.1f}; "
              f"goal {'met' if r['tracking_within_goal'] else 'not met'}) "
              f"| {m['follower_process_median']:.0f} / {m['simulator']:.0f} |", flush=True)
    write_report(args.json, {'machine': facts, 'args': vars(args), 'runs': out})
    if args.plot:
        plot_curve(out + added, args.plot, f"{facts['date']}, {facts['cpu']}, "
                   f"nproc {facts['nproc']}, {args.duration} s measured")
    return 0


if __name__ == '__main__':
    sys.exit(main())
