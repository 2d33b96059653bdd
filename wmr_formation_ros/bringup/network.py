"""
Where the bringup's processes look for each other: isolated or the caller's network.

* Simulation (the plant simulator runs): isolation -- a free random
  ``ROS_DOMAIN_ID`` in 1..101 (or ``--domain-id``), discovery on this computer only
  (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, ``ROS_STATIC_PEERS`` removed), so
  two simulated runs never see each other and nothing on the network steers them.
* Hardware (``--no-simulator``): the caller's network -- ``ROS_DOMAIN_ID`` (or
  ``--domain-id``; ROS' default 0 when unset), ``ROS_AUTOMATIC_DISCOVERY_RANGE``
  (ROS' default ``SUBNET`` when unset) and ``ROS_STATIC_PEERS`` are kept as they
  are, so that followers on the robots, the leader and the recorder on a base
  station form one team (docs/multi_machine.md).  A Fast DDS discovery server
  (``ROS_DISCOVERY_SERVER``) is kept as well.

:func:`network_env` returns the environment and one line that the bringup prints
either way.  No ROS import.
"""

from dataclasses import dataclass

from .processes import child_env, free_domain_id

NETWORK_VARIABLES = ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS',
                     'ROS_DISCOVERY_SERVER', 'RMW_IMPLEMENTATION')


@dataclass(frozen=True)
class Network:
    """The network the team's processes use."""

    domain_id: int
    discovery_range: str
    static_peers: str
    isolated: bool

    def describe(self):
        """One line for the user: domain, discovery range, peers, isolated or not."""
        peers = f', ROS_STATIC_PEERS={self.static_peers}' if self.static_peers else ''
        kind = ('isolated simulation (this computer only)' if self.isolated else
                "the caller's network (robots on other computers can join)")
        return (f'ROS_DOMAIN_ID={self.domain_id}, ROS_AUTOMATIC_DISCOVERY_RANGE='
                f'{self.discovery_range}{peers}: {kind}')


def network_env(simulator, log_dir, domain_id=None, base=None, executor=None):
    """
    Return ``(environment, Network)`` of the team's processes.

    Parameters
    ----------
    simulator : bool
        Simulation: isolate; hardware: keep the caller's network settings.
    log_dir : path
        ``ROS_LOG_DIR`` unless the caller set one.
    domain_id : int, optional
        ``--domain-id``; default a free one (simulation) or ``$ROS_DOMAIN_ID``.
    base : dict, optional
        The caller's environment (default ``os.environ``).
    executor : str, optional
        The nodes' rclpy executor (``events`` | ``single``).

    """
    import os
    base = dict(os.environ if base is None else base)
    if simulator:
        domain = free_domain_id() if domain_id is None else int(domain_id)
        env = child_env(domain, log_dir, base, executor=executor)
        return env, Network(domain, 'LOCALHOST', '', True)
    domain = int(base.get('ROS_DOMAIN_ID') or 0) if domain_id is None else int(domain_id)
    env = child_env(domain, log_dir, base, executor=executor)
    for name in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS'):
        env.pop(name, None)
        if base.get(name):
            env[name] = base[name]
    if base.get('ROS_LOCALHOST_ONLY') and not base.get('ROS_AUTOMATIC_DISCOVERY_RANGE'):
        env['ROS_LOCALHOST_ONLY'] = base['ROS_LOCALHOST_ONLY']   # deprecated, still honoured
    return env, Network(domain, env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET'),
                        env.get('ROS_STATIC_PEERS', ''), False)
