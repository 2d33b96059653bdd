"""
Holding and extrapolating the leader reference: one rule for the nodes and the records.

A leader reference ``(p, p_dot, p_ddot)`` stamped ``t_r`` is used at a later time
``t`` by second-order extrapolation with constant acceleration
(:func:`extrapolate`); at any time the newest reference not after it is held
(:func:`hold_index`).  The follower node keeps its received references in a
:class:`ReferenceBuffer`; the simulator's record and the bag tools compute the
leader of each recorded step with :func:`held_references`.  Stamps are integer
nanoseconds (:mod:`.timing`).
"""

from collections import deque

import numpy as np

from .timing import to_s


def extrapolate(p, p_dot, p_ddot, h):
    """
    Constant-acceleration extrapolation by ``h`` seconds.

    Parameters
    ----------
    p, p_dot, p_ddot : array_like, shape (..., 3)
        Leader pose ``(x m, y m, phi rad)`` and its first two time derivatives.
    h : float or array_like, shape (...) broadcastable against ``p[..., 0]``
        Time from the reference's stamp, s (may be negative).

    Returns
    -------
    tuple of ndarray, each shaped like ``p``
        ``p + h p_dot + h^2/2 p_ddot``, ``p_dot + h p_ddot``, ``p_ddot``.

    """
    if np.ndim(h):
        h = np.asarray(h, dtype=float)[..., None]
    return (p + h * p_dot + 0.5 * h * h * p_ddot, p_dot + h * p_ddot,
            np.array(p_ddot, dtype=float, copy=True))


def hold_index(source_ns, query_ns):
    """
    Index of the newest source stamp not after each query stamp (-1 if none).

    Parameters
    ----------
    source_ns : array_like of int, shape (M,)
        Increasing source stamps, ns.
    query_ns : array_like of int, shape (K,)
        Query stamps, ns.

    Returns
    -------
    ndarray of int, shape (K,)

    """
    return np.searchsorted(np.asarray(source_ns, dtype=np.int64),
                           np.asarray(query_ns, dtype=np.int64), side='right') - 1


def held_references(ref_ns, p, p_dot, p_ddot, query_ns):
    """
    Leader reference at each query stamp: the newest received not after it, extrapolated.

    Parameters
    ----------
    ref_ns : array_like of int, shape (M,)
        Increasing stamps of the received references, ns.
    p, p_dot, p_ddot : array_like, shape (M, 3)
        The references: pose ``(x, y, phi)`` (m, rad) and its derivatives.
    query_ns : array_like of int, shape (K,)
        Stamps at which the reference is wanted, ns.

    Returns
    -------
    ndarray, shape (3, K, 3)
        ``p``, ``p_dot``, ``p_ddot`` at each query; NaN before the first reference.
        A reference stamped exactly at a query is used as received.

    """
    query_ns = np.asarray(query_ns, dtype=np.int64)
    ref_ns = np.asarray(ref_ns, dtype=np.int64)
    out = np.full((3, len(query_ns), 3), np.nan)
    idx = hold_index(ref_ns, query_ns)
    ok = idx >= 0
    if not ok.any():
        return out
    i = idx[ok]
    src = [np.asarray(a, dtype=float).reshape(-1, 3)[i] for a in (p, p_dot, p_ddot)]
    h = to_s(query_ns[ok]) - to_s(ref_ns[i])
    held = extrapolate(*src, h)
    exact = ref_ns[i] == query_ns[ok]
    for k in range(3):
        out[k, ok] = np.where(exact[:, None], src[k], held[k])
    return out


class ReferenceBuffer:
    """
    The newest leader references of a follower, strictly increasing in stamp.

    Holds ``(stamp_ns, Reference)`` pairs (at most ``maxlen``); :meth:`at` gives the
    reference a control step at a pose stamp uses.
    """

    def __init__(self, maxlen=64):
        self.items = deque(maxlen=maxlen)

    def __len__(self):
        return len(self.items)

    @property
    def newest_stamp(self):
        """Stamp of the newest reference (ns), None when empty."""
        return self.items[-1][0] if self.items else None

    def add(self, stamp_ns, ref):
        """Append a reference; return a reason (and keep nothing) if it is not newer."""
        newest = self.newest_stamp
        if newest is not None and stamp_ns <= newest:
            return f'stamp {stamp_ns} ns not after {newest} ns'
        self.items.append((int(stamp_ns), ref))
        return None

    def covers(self, stamp_ns):
        """Return whether a reference at or after ``stamp_ns`` is held (lockstep)."""
        return bool(self.items) and self.items[-1][0] >= stamp_ns

    def at(self, stamp_ns):
        """
        Return the reference at ``stamp_ns``: the newest not after it (else the oldest).

        It is extrapolated to ``stamp_ns`` unless stamped exactly then.

        Raises ``LookupError`` when the buffer is empty.
        """
        if not self.items:
            raise LookupError('no leader reference held')
        chosen = self.items[0]
        for item in reversed(self.items):
            if item[0] <= stamp_ns:
                chosen = item
                break
        ref_stamp, ref = chosen
        return ref if ref_stamp == stamp_ns else ref.extrapolate(to_s(stamp_ns))
