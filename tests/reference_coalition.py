"""The numpy reference of coalition-br's compiled table pricing (:class:`TablePricer.price`),
used only to check the kernel bit for bit (``tests/solvers/test_coalition_br.py``)."""

from __future__ import annotations

import numpy as np


def price_numpy(pricer, I, J, masks, cost):
    """``pricer.price(I, J, masks, cost)`` written in numpy: the best split of every pair's pool."""
    pools = masks[I] | masks[J]
    at = pricer.bit_positions                                         # only the M sensors' bits can be set
    bits = (pools[:, None] >> at) & 1
    k = bits.sum(axis=1)
    pos = np.sort(np.where(bits == 1, at, 62), axis=1)[:, : pricer.width]
    if pos.shape[1] < pricer.width:  # fewer sensors than slots: the missing slots are empty
        pos = np.pad(pos, ((0, 0), (0, pricer.width - pos.shape[1])), constant_values=62)
    value = np.where(pos < 62, np.left_shift(np.int64(1), np.minimum(pos, 61)), 0)
    sub = pricer.patterns @ value.T                                   # (P, pairs)
    # a pattern may use only the pool's k slots: its bits all below bit k
    slot_ok = pricer.pattern_value[:, None] < (np.int64(1) << k)[None, :]
    valid = slot_ok & ((k[None, :] - pricer.pop[:, None]) <= pricer.K)  # every pattern has pop <= K
    rest = pools[None, :] ^ sub
    sa, oka = pricer.ids(sub)
    sb, okb = pricer.ids(rest)
    c = pricer.E[I[None, :], sa] + pricer.E[J[None, :], sb]
    c = np.where(valid & oka & okb, c, np.inf)
    best = np.argmin(c, axis=0)
    cols = np.arange(len(I))
    gain = cost[I] + cost[J] - c[best, cols]
    return gain, sub[best, cols], rest[best, cols]
