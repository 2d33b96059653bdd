"""
Shared helpers of the ROS 2 benchmarks: start a team's node processes, read /proc.

Not part of the test suite.  Every benchmark runs its processes on a free ROS
domain with localhost discovery (as ``wmr-formation run`` does) and stops them
with SIGINT (then SIGTERM, SIGKILL) by process group
(:mod:`wmr_formation_ros.bringup.processes`, as the bringup).
"""

import json
import os
from pathlib import Path
import platform
import re
import statistics
import tempfile
import time

from wmr_formation_ros.bringup.processes import (child_env, free_domain_id, node_command,
                                                 NodeProcess, stop_processes)
from wmr_formation_ros.bringup.team import replicated_file, write_figure_eight_team
from wmr_formation_ros.core.config import scenario_files

CLK_TCK = os.sysconf('SC_CLK_TCK')


def machine():
    """Machine facts: cores, CPU model, load average, kernel, date."""
    model = ''
    for line in Path('/proc/cpuinfo').read_text().splitlines():
        if line.startswith('model name'):
            model = line.split(':', 1)[1].strip()
            break
    return {'nproc': os.cpu_count(), 'cpu': model,
            'loadavg': Path('/proc/loadavg').read_text().split()[:3],
            'kernel': platform.release(), 'python': platform.python_version(),
            'date': time.strftime('%Y-%m-%d %H:%M:%S %Z')}


def cpu_seconds(pid):
    """Return utime + stime of a process (s), from /proc/<pid>/stat."""
    text = Path(f'/proc/{pid}/stat').read_text()
    fields = text[text.rindex(')') + 2:].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def write_report(path, report):
    """Write a benchmark's ``report`` as JSON to ``path`` (nothing when ``path`` is empty)."""
    if path:
        with open(path, 'w') as stream:
            json.dump(report, stream, indent=2)


def median_of(runs, key, sub=None):
    """Median over ``runs`` of ``run[key]`` (or ``run[key][sub]``)."""
    return statistics.median(r[key][sub] if sub else r[key] for r in runs)


def team_cpu(team):
    """CPU seconds of every process of ``team`` by tag (NaN for one that is gone)."""
    cpu = {}
    for tag, proc in team.procs.items():
        try:
            cpu[tag] = cpu_seconds(proc.pid)
        except OSError:
            cpu[tag] = float('nan')
    return cpu


# the plant simulator's lockstep summary line: steps, simulated s, wall s
LOCKSTEP_SPEED = re.compile(
    r'lockstep speed: (\d+) steps \(([\d.]+) s simulated\) in ([\d.]+) s wall')


def rss_mb(pid):
    """Resident set size of a process (MiB), from /proc/<pid>/status."""
    match = re.search(r'VmRSS:\s+(\d+) kB', Path(f'/proc/{pid}/status').read_text())
    return int(match.group(1)) / 1024.0


class Team:
    """Node processes of one benchmark run (context manager; stops them on exit)."""

    def __init__(self, followers=4, executor='events', workdir=None, scenario=1,
                 figure_eight=False, domain=None):
        self.workdir = Path(workdir or tempfile.mkdtemp(prefix='wmr_bench_'))
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.domain = free_domain_id() if domain is None else int(domain)
        self.env = child_env(self.domain, self.workdir / 'ros_log', executor=executor)
        extra = []
        if figure_eight:   # the grid team of config/team_32_figure_eight.yaml, N followers
            scenario = str(write_figure_eight_team(
                followers, self.workdir / f'team_{followers}_figure_eight.yaml'))
        elif followers != 4 or scenario != 1:
            extra.append(str(replicated_file(scenario, followers,
                                             self.workdir / f'team_{followers}.yaml')))
        self.files = [str(f) for f in scenario_files(scenario, 'default', extra)]
        self.robots = [f'follower_{j + 1}' for j in range(followers)]
        self.procs = {}

    def params(self):
        """``--params-file`` arguments of the team's configuration."""
        out = []
        for path in self.files:
            out += ['--params-file', path]
        return out

    def start(self, tag, module, args=(), ros_args=()):
        """Start ``python -m wmr_formation_ros.nodes.<module>``; output to <tag>.log."""
        process = NodeProcess(node_command(module, [*self.params(), *ros_args], args),
                              self.env, self.workdir / f'{tag}.log', tag)
        self.procs[tag] = process
        return process

    def start_followers(self, per_process=1, lockstep=False, team_transport=False):
        """
        Start the followers, ``per_process`` per process; return the tags.

        ``team_transport``: ``follower_team`` processes (also of one follower) reading
        ``/team/poses`` and answering on ``/team/wheel_voltages``.
        """
        extra = ['-p', 'arm_on_start:=true'] + (['-p', 'lockstep:=true'] if lockstep else [])
        if team_transport:
            extra += ['-p', 'team_transport:=true']
        tags = []
        if per_process == 1 and not team_transport:
            for robot in self.robots:
                self.start(robot, 'follower_controller', (), ['-r', f'__ns:=/{robot}', *extra])
                tags.append(robot)
        else:
            for j in range(0, len(self.robots), per_process):
                tag = f'follower_team_{j // per_process + 1}'
                self.start(tag, 'follower_team', self.robots[j:j + per_process], extra)
                tags.append(tag)
        return tags

    def log(self, tag):
        """Return what a process printed so far."""
        return self.procs[tag].output()

    def wait_log(self, tag, text, timeout):
        """Wait until ``text`` appears in a process's output; False on timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log(tag):
                return True
            if self.procs[tag].poll() is not None:
                return text in self.log(tag)
            time.sleep(0.1)
        return False

    def stop(self, timeout=10.0):
        """SIGINT every process, SIGTERM and SIGKILL what is left after ``timeout`` each."""
        stop_processes(list(self.procs.values()), timeout)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def percentile(values, q):
    """Nearest-rank percentile ``q`` (0..100) of ``values``."""
    ordered = sorted(values)
    if not ordered:
        return float('nan')
    k = max(0, min(len(ordered) - 1, int(round(q / 100.0 * len(ordered) + 0.5)) - 1))
    return ordered[k]
