"""
Team-level arming: call every follower's ``~/arm`` until each accepted (issue #14).

A follower refuses ``~/arm`` until its poses and the leader reference pass every
check (:mod:`.arming`), so the team is armed once every follower is ready: the
bringup (``wmr-formation run --no-simulator``) calls :func:`arm_team` after the
team is up.  Used with any rclpy node and a function that spins it.
"""

import time

from std_srvs.srv import Trigger

RETRY_S = 0.5   # s between two calls to a follower that refused
RESEND_S = 1.0  # s without an answer before the same (idempotent) request is sent again:
#                 a response is lost when the server still discovers the client's reader


def arm_service(robot):
    """Name of the ``std_srvs/Trigger`` arm service of ``robot``'s follower."""
    return f'/{robot}/follower_controller/arm'


def arm_team(node, robots, spin, timeout, stop=lambda: False):
    """
    Arm every follower of ``robots``; return ``{robot: answer message}``.

    Parameters
    ----------
    node : rclpy.node.Node
        Node that creates the service clients.
    robots : sequence of str
        Robot names (namespaces).
    spin : callable
        ``spin(seconds)`` processes the node's callbacks for about that long.
    timeout : float
        s; RuntimeError naming the followers not armed (and their last answer).
    stop : callable
        Returns True to give up early (Ctrl-C); RuntimeError then.

    """
    clients = {r: node.create_client(Trigger, arm_service(r)) for r in robots}
    answers, futures, next_call = {}, {}, dict.fromkeys(robots, 0.0)
    sent = {}
    armed = set()
    deadline = time.monotonic() + float(timeout)
    try:
        while len(armed) < len(clients):
            now = time.monotonic()
            if stop() or now > deadline:
                missing = [f'{r} ({answers.get(r, "no answer")})' for r in robots
                           if r not in armed]
                raise RuntimeError(f'followers not armed after {timeout:g} s: '
                                   + ', '.join(missing))
            for robot, client in clients.items():
                pending = robot in futures and now - sent[robot] < RESEND_S
                if robot in armed or pending or now < next_call[robot] \
                        or not client.service_is_ready():
                    continue
                futures[robot], sent[robot] = client.call_async(Trigger.Request()), now
            spin(0.05)
            for robot, future in list(futures.items()):
                if not future.done():
                    continue
                del futures[robot]
                result = future.result()
                answers[robot] = result.message
                if result.success:
                    armed.add(robot)
                else:
                    next_call[robot] = time.monotonic() + RETRY_S
        return answers
    finally:
        for client in clients.values():
            node.destroy_client(client)


def call_trigger(node, service, spin, timeout, stop=lambda: False, resend=RESEND_S):
    """
    Call an idempotent ``std_srvs/Trigger`` service; return its message.

    The request is sent again after ``resend`` s without an answer (a lost response);
    RuntimeError if refused, not answered within ``timeout`` s, or ``stop()``.
    """
    client = node.create_client(Trigger, service)
    deadline = time.monotonic() + float(timeout)
    try:
        while not client.service_is_ready():
            if stop() or time.monotonic() > deadline:
                raise RuntimeError(f'{service} is not available after {timeout:g} s')
            spin(0.05)
        future, sent = client.call_async(Trigger.Request()), time.monotonic()
        while not future.done():
            now = time.monotonic()
            if stop() or now > deadline:
                raise RuntimeError(f'{service} did not answer within {timeout:g} s')
            if now - sent >= resend:
                future, sent = client.call_async(Trigger.Request()), now
            spin(0.05)
        result = future.result()
        if not result.success:
            raise RuntimeError(f'{service} refused: {result.message}')
        return result.message
    finally:
        node.destroy_client(client)


def release_team(node, spin, timeout, stop=lambda: False):
    """
    Release the team stop: call ``/team/release`` until the guard accepts it.

    The ``team_guard`` starts with the stop latched and refuses the release while a
    violation persists (a robot without a pose yet, out of the arena, ...); the call is
    repeated every :data:`RETRY_S` s.  Returns the guard's answer; RuntimeError with
    its last reason after ``timeout`` s or on ``stop()``.
    """
    from ..interface import contract
    deadline = time.monotonic() + float(timeout)
    while True:
        left = deadline - time.monotonic()
        try:
            return call_trigger(node, contract.TEAM_RELEASE_SERVICE, spin, max(left, 0.1),
                                stop)
        except RuntimeError as exc:
            if stop() or time.monotonic() + RETRY_S > deadline:
                raise RuntimeError(f'team stop not released after {timeout:g} s: {exc}') \
                    from None
            spin(RETRY_S)
