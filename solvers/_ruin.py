"""Ruin and recreate over the heading-free bounds: coalition-br's ``presolve = "ruin"`` stage.

The bound game (:class:`~mes_bench.routes.sets.SetCosts`' pair bounds): a segment
``p -> q`` costs the free-time rest-to-rest straight-line energy ``E_line(|p - q|)``,
which depends on the two points alone, so a robot's tour cost is a sum over its
consecutive pairs, home first and last. Nothing is planned.

One step (Schrimpf et al. 2000's ruin and recreate, with the radial ruin of
Christiaens and Vanden Berghe 2020's SISR and simulated-annealing acceptance):

* **ruin**: a seed sensor, drawn uniformly, and its ``q - 1`` nearest sensors (``q``
  uniform in ``[q_min, q_max]``) leave the tours they are in: the coalition of the
  robots that held them deviates jointly;
* **recreate**: the removed sensors, in a random order, are each inserted where they
  cost least: over every robot with room (fewer than ``m_max`` sensors) and every
  position of its tour. This is a sequential auction: each sensor goes to the lowest
  marginal-cost bid, as in CBBA's bundle building;
* **accept**: the new plan replaces the current one when it is cheaper, or, with the
  Metropolis probability ``exp(-increase / T)``, when it is not; the temperature falls
  geometrically from ``T0`` to ``T1`` over the steps. The cheapest plan seen is kept.

Randomness: every uniform number a step uses is drawn by the caller from its seeded
:class:`numpy.random.Generator` (``U``); the kernel draws none. Steps run in chunks so the
caller checks its clock between them.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from numba import njit

from mes_bench.routes.budgets import penalised
from mes_bench.routes.turns import TurnTable, no_turns, start_turn, tour_surcharge, turn


@njit(cache=True, nogil=True)
def _tour_cost(D, H, T, turns, r, tour, n):  # pragma: no cover - compiled
    """Robot ``r``'s tour cost: its pair bounds, plus its turn surcharges when ``turns`` (``T`` the
    :class:`~mes_bench.routes.turns.TurnTable`'s kernel arguments)."""
    if n == 0:
        return 0.0
    c = H[r, tour[0]] + H[r, tour[n - 1]]
    for k in range(n - 1):
        c += D[tour[k], tour[k + 1]]
    if turns:
        c += tour_surcharge(T[0], T[1], T[2], T[3], D.shape[0], r, tour, n)
    return c


@njit(cache=True, nogil=True, inline="always")  # inlined in the kernel: a call per robot cost 2x
def _cheapest_insertion(D, H, T, turns, r, tour, n, s):  # pragma: no cover - compiled
    """``(cost, position)`` of the cheapest insertion of sensor ``s`` into robot ``r``'s tour of ``n``
    sensors (the first cheapest position, home end first; ``2 H[r, s]`` into an empty tour), with the
    change of the turn surcharges at the sensors on either side and at ``s`` when ``turns``."""
    M = D.shape[0]
    h = M + r
    if n == 0:
        d = 2.0 * H[r, s]
        if turns:
            d += start_turn(T[0], T[1], T[2], T[3], M, r, s) + turn(T[0], T[1], T[2], h, s, h)
        return d, 0
    bd = np.inf
    bp = 0
    for p in range(n + 1):  # between a (home for p = 0) and b (home for p = n)
        if p == 0:
            a = h
            b = tour[0]
            d = H[r, s] + D[s, b] - H[r, b]
        elif p == n:
            a = tour[n - 1]
            b = h
            d = D[a, s] + H[r, s] - H[r, a]
        else:
            a = tour[p - 1]
            b = tour[p]
            d = D[a, s] + D[s, b] - D[a, b]
        if turns:
            if p == 0:  # the start turn now faces s
                d += start_turn(T[0], T[1], T[2], T[3], M, r, s) - start_turn(T[0], T[1], T[2], T[3], M, r, b)
            else:  # a now faces s
                z = h if p == 1 else tour[p - 2]
                d += turn(T[0], T[1], T[2], z, a, s) - turn(T[0], T[1], T[2], z, a, b)
            d += turn(T[0], T[1], T[2], a, s, b)
            if p < n:  # b is now reached from s
                c = h if p + 1 == n else tour[p + 1]
                d += turn(T[0], T[1], T[2], s, b, c) - turn(T[0], T[1], T[2], a, b, c)
        if d < bd:
            bd, bp = d, p
    return bd, bp


@njit(cache=True, nogil=True)
def _total(rcost, B, charge, w, budgeted):  # pragma: no cover - compiled
    """The plan's cost: the tours' sum, each penalised over its budget when ``budgeted``."""
    if not budgeted:
        return rcost.sum()
    t = 0.0
    for r in range(len(rcost)):
        t += penalised(rcost[r], B[r], charge, w)
    return t


@njit(cache=True, nogil=True)
def _within(rcost, B):  # pragma: no cover - compiled
    """Whether every tour's cost is within its robot's budget."""
    for r in range(len(rcost)):
        if rcost[r] > B[r]:
            return False
    return True


@njit(cache=True, nogil=True)
def _log(r, nt, mark, touched, save_t, save_l, save_c, tours, lens, rcost):  # pragma: no cover - compiled
    """Robot ``r`` into the step's undo log (its row saved once per step); returns the log's new length."""
    if not mark[r]:
        mark[r] = True
        touched[nt] = r
        nt += 1
        save_t[r, :] = tours[r]
        save_l[r] = lens[r]
        save_c[r] = rcost[r]
    return nt


@njit(cache=True, nogil=True)
def _strings(D, H, T, turns, near, tours, lens, rcost, owner, removed, was, mark, touched, save_t, save_l, save_c, u, c,
             kmax, lmax, cbar, rcap):  # pragma: no cover - compiled
    """SISR's string removal (Christiaens and Vanden Berghe 2020) from seed ``c``: the strings' most sensors a tour
    ``ls = min(lmax, mean sensors of a non-empty tour)``, ``ks = 1 + floor(u[1] (4 cbar / (1 + ls) - 1))``
    strings (at most ``kmax``); walking ``near[c]``, each sensor still in a tour not ruined yet takes a string
    of ``1 + floor(u (min(len, ls)))`` of that tour's sensors through it, placed uniformly among the windows that
    hold it, until ``ks`` tours are ruined (or ``rcap`` sensors removed). Returns ``(removed, logged robots)``."""
    N = tours.shape[0]
    busy = 0  # the non-empty tours; between steps they hold every sensor
    for r in range(N):
        if lens[r] > 0:
            busy += 1
    ls = min(float(lmax), owner.shape[0] / max(busy, 1))
    ks = min(max(1 + int(u[1] * (4.0 * cbar / (1.0 + ls) - 1.0)), 1), kmax)
    q, nt, ns = 0, 0, 0
    for k in range(near.shape[1]):
        if ns >= ks or q >= rcap:
            break
        s = near[c, k]
        r = owner[s]
        if r < 0 or mark[r]:
            continue
        n = lens[r]
        lt = min(1 + int(u[4 + 2 * ns] * min(float(n), ls)), n, rcap - q)
        p = 0
        while tours[r, p] != s:
            p += 1
        lo, hi = max(0, p - lt + 1), min(p, n - lt)
        a = lo + min(int(u[5 + 2 * ns] * (hi - lo + 1)), hi - lo)
        nt = _log(r, nt, mark, touched, save_t, save_l, save_c, tours, lens, rcost)
        for j in range(a, a + lt):
            x = tours[r, j]
            removed[q] = x
            was[q] = r
            owner[x] = -1
            q += 1
        for j in range(a, n - lt):
            tours[r, j] = tours[r, j + lt]
        lens[r] = n - lt
        rcost[r] = _tour_cost(D, H, T, turns, r, tours[r], n - lt)
        ns += 1
    return q, nt


@njit(cache=True, nogil=True, inline="always")
def _offered(cnear, hnear, owner, s, cmark, out):  # pragma: no cover - compiled
    """The granular recreate's robots for sensor ``s`` into ``out``, each once: the owners of its ``cnear`` sensors
    (a removed one has none), then its ``hnear`` robots; returns how many (``cmark`` all False again after).
    :func:`ruin_recreate`'s greedy loop writes this out (speed, its comment says)."""
    G = cnear.shape[1]
    n = 0
    for k2 in range(G + hnear.shape[1]):
        r = owner[cnear[s, k2]] if k2 < G else hnear[s, k2 - G]
        if r >= 0 and not cmark[r]:
            cmark[r] = True
            out[n] = r
            n += 1
    for i in range(n):
        cmark[out[i]] = False
    return n


@njit(cache=True, nogil=True, inline="always")
def _bid(D, H, T, turns, K, tours, lens, rcost, r, s, B, charge, w, budgeted):  # pragma: no cover - compiled
    """``(cost, position)`` of robot ``r``'s cheapest insertion of ``s`` as the recreate prices it (penalised
    over its budget when ``budgeted``); ``(inf, -1)`` when its tour is full."""
    if lens[r] >= K:
        return np.inf, -1
    d, p = _cheapest_insertion(D, H, T, turns, r, tours[r], lens[r], s)
    if budgeted:
        d = penalised(rcost[r] + d, B[r], charge, w) - penalised(rcost[r], B[r], charge, w)
    return d, p


@njit(cache=True, nogil=True, inline="always")
def _insert(D, H, T, turns, tours, lens, rcost, owner, br, bp, bd, s, budgeted, nt, mark, touched, save_t, save_l,
            save_c):  # pragma: no cover - compiled
    """Sensor ``s`` into robot ``br``'s tour at position ``bp`` (``bd``: its marginal cost; with ``budgeted`` the
    penalised one, so the tour's cost is summed afresh), the robot logged first; returns the log's new length.
    :func:`ruin_recreate`'s greedy loop writes this out (speed, its comment says)."""
    nt = _log(br, nt, mark, touched, save_t, save_l, save_c, tours, lens, rcost)
    n = lens[br]
    for j in range(n, bp, -1):
        tours[br, j] = tours[br, j - 1]
    tours[br, bp] = s
    lens[br] = n + 1
    if budgeted:
        rcost[br] = _tour_cost(D, H, T, turns, br, tours[br], n + 1)
    else:
        rcost[br] += bd
    owner[s] = br
    return nt


@njit(cache=True, nogil=True)
def _regret(D, H, T, turns, K, cnear, hnear, tours, lens, rcost, owner, removed, q, keys, B, charge, w, budgeted,
            mark, touched, save_t, save_l, save_c, nt, cr, cn, ic, ip, done, cmark):  # pragma: no cover - compiled
    """Regret-2 recreate (Potvin and Rousseau 1993; Ropke and Pisinger 2006's regret heuristics): the removed
    sensors ``removed[:q]`` go, one at a time, the one whose second-cheapest robot costs most above its cheapest
    first (a sensor with at most one robot with room ranks first; ties by ``keys``, the step's sort keys), each
    to its cheapest insertion. A sensor's robots are the greedy recreate's: the owners of its ``cnear`` sensors
    (each removed one's robot once it is back) and its ``hnear`` robots, every robot where none has room or
    there are no lists. Bids are kept per (sensor, robot) and only a robot that gains a sensor is bid again.
    ``cr, cn, ic, ip, done``: scratch rows, one per removed sensor. Returns the undo log's new length."""
    N = tours.shape[0]
    G = cnear.shape[1]
    listed = G + hnear.shape[1] > 0
    for k in range(q):
        s = removed[k]
        if listed:
            n = _offered(cnear, hnear, owner, s, cmark, cr[k])
        else:
            for r in range(N):
                cr[k, r] = r
            n = N
        cn[k] = n
        for j in range(n):
            ic[k, j], ip[k, j] = _bid(D, H, T, turns, K, tours, lens, rcost, cr[k, j], s, B, charge, w, budgeted)
        done[k] = False
    for _ in range(q):
        bk = -1
        breg = -np.inf
        for k in range(q):
            if done[k]:
                continue
            b1 = np.inf
            b2 = np.inf
            for j in range(cn[k]):
                v = ic[k, j]
                if v < b1:
                    b2 = b1
                    b1 = v
                elif v < b2:
                    b2 = v
            reg = np.inf if b2 == np.inf else b2 - b1
            if bk < 0 or reg > breg or (reg == breg and keys[k] < keys[bk]):
                bk, breg = k, reg
        s = removed[bk]
        bd = np.inf
        br = -1
        bp = -1
        for j in range(cn[bk]):
            if ic[bk, j] < bd:
                bd, br, bp = ic[bk, j], cr[bk, j], ip[bk, j]
        if br < 0:  # none of its robots has room: every robot
            for r in range(N):
                d, p = _bid(D, H, T, turns, K, tours, lens, rcost, r, s, B, charge, w, budgeted)
                if d < bd:
                    bd, br, bp = d, r, p
        nt = _insert(D, H, T, turns, tours, lens, rcost, owner, br, bp, bd, s, budgeted, nt, mark, touched, save_t,
                     save_l, save_c)
        done[bk] = True
        for k in range(q):  # robot br's bids again; br joins the robots of the sensors s is near
            if done[k]:
                continue
            x = removed[k]
            found = False
            for j in range(cn[k]):
                if cr[k, j] == br:
                    found = True
                    ic[k, j], ip[k, j] = _bid(D, H, T, turns, K, tours, lens, rcost, br, x, B, charge, w, budgeted)
            if not found and listed:
                for k2 in range(G):
                    if cnear[x, k2] == s:
                        cr[k, cn[k]] = br
                        ic[k, cn[k]], ip[k, cn[k]] = _bid(D, H, T, turns, K, tours, lens, rcost, br, x, B, charge, w,
                                                          budgeted)
                        cn[k] += 1
                        break
    return nt


@njit(cache=True, nogil=True)
def ruin_recreate(D, H, T, turns, K, near, cnear, hnear, tours, lens, rcost, owner, best_tours, best_lens, best_cost,
                  U, temps, qmin, qmax, B, charge, w, budgeted, within=False, tally=None, kmax=0, lmax=0,
                  cbar=0.0, mix=1.0, regret=0.0):  # pragma: no cover - compiled; tests/solvers/test_ruin.py checks it
    """Run ``len(U)`` steps from the plan ``(tours, lens)``; the current and best plans are updated in place.

    ``D`` (M, M) sensor-sensor and ``H`` (N, M) home-sensor bounds; ``near[s]`` the sensors
    by distance from ``s`` (``s`` first); ``tours`` (N, K) sensor indices, ``lens`` (N,),
    ``rcost`` (N,) each tour's cost, ``owner`` (M,) each sensor's robot; ``best_cost`` a
    one-element array. Row ``U[i]`` holds step ``i``'s uniforms: seed, ``q``, acceptance,
    then one sort key per removed sensor. ``T, turns``: the turn surcharges' arguments and whether
    tours pay them (:mod:`mes_bench.routes.turns`). Granular recreate: a removed sensor ``s`` is
    offered to the robots that own one of ``cnear[s]`` (its nearest sensors) or whose homes are
    ``hnear[s]`` (the nearest), and to every robot where none of them has room or both arrays have
    no columns. Returns the number of accepted steps. With ``budgeted``,
    plan costs are penalised over the budgets ``B`` (:func:`~mes_bench.routes.budgets.penalised`) and a sensor goes where its
    penalised marginal cost is least; else they are the tours' sums, as without budgets. With ``within`` (soft
    budgets), only plans within every budget become the best plan, and a step that makes a new best one is
    always taken; ``tally[0]`` (when given) counts the steps after which the current plan is within them.

    With ``kmax > 0`` a step whose ``U[it, 3]`` is below ``mix`` removes strings (SISR, :func:`sisr_sizes`) instead
    of the seed's ``q`` nearest sensors: ``U[it, 1]`` draws the number of strings, ``U[it, 4 + 2 j]`` and
    ``U[it, 5 + 2 j]`` string ``j``'s length and place; the removed sensors' sort keys then follow from column
    ``4 + 2 kmax`` (else from 3), and ``near`` is the adjacency the strings' sensors are found in.

    With ``regret > 0`` the next column (``4 + 2 kmax``, else 3) draws the recreate: below ``regret`` the removed
    sensors go back by regret-2 (:func:`_regret`, ties by their sort keys, which follow from the column after),
    else in the sort keys' random order each to its cheapest insertion.

    A step changes the current plan in place and keeps the rows of the robots it touches
    (an undo log): a rejected step restores them, an accepted one recomputes their costs
    exactly (no running sums drift over many steps).
    """
    N = tours.shape[0]
    Kc = tours.shape[1]
    kr = 4 + 2 * kmax if kmax > 0 else 3  # the recreate's draw (with regret > 0): after the strings' draws
    ko = kr + 1 if regret > 0 else kr  # the removed sensors' sort keys: the columns after them
    rcap = U.shape[1] - ko if kmax > 0 else qmax  # the most sensors a string removal takes
    removed = np.empty(max(rcap, qmax, 1), dtype=np.int64)
    order = np.empty(max(rcap, qmax, 1), dtype=np.int64)
    was = np.empty(max(rcap, qmax, 1), dtype=np.int64)  # each removed sensor's robot before the step
    touched = np.empty(N, dtype=np.int64)
    mark = np.zeros(N, dtype=np.bool_)
    save_t = np.empty((N, Kc), dtype=np.int64)
    save_l = np.empty(N, dtype=np.int64)
    save_c = np.empty(N)
    cand = np.empty(cnear.shape[1] + hnear.shape[1], dtype=np.int64)
    cmark = np.zeros(N, dtype=np.bool_)
    R = max(rcap, qmax, 1) if regret > 0 else 1  # the regret recreate's scratch rows: a sensor's robots and bids
    W = (cnear.shape[1] + hnear.shape[1] if cnear.shape[1] + hnear.shape[1] > 0 else N) if regret > 0 else 1
    cr = np.empty((R, W), dtype=np.int64)
    cn = np.empty(R, dtype=np.int64)
    ic = np.empty((R, W))
    ip = np.empty((R, W), dtype=np.int64)
    done = np.empty(R, dtype=np.bool_)
    cur = _total(rcost, B, charge, w, budgeted)
    accepted = 0
    for it in range(U.shape[0]):
        nt = 0
        c = min(int(U[it, 0] * near.shape[0]), near.shape[0] - 1)
        strung = kmax > 0 and U[it, 3] < mix
        if strung:  # strings (SISR): up to ks tours near the seed each lose a string through a sensor of theirs
            q, nt = _strings(D, H, T, turns, near, tours, lens, rcost, owner, removed, was, mark, touched, save_t,
                             save_l, save_c, U[it], c, kmax, lmax, cbar, rcap)
        else:
            q = qmin + min(int(U[it, 1] * (qmax - qmin + 1)), qmax - qmin)
        # ruin: the seed and its nearest sensors leave their tours
        for k in range(0 if strung else q):
            s = near[c, k]
            removed[k] = s
            r = owner[s]
            was[k] = r
            nt = _log(r, nt, mark, touched, save_t, save_l, save_c, tours, lens, rcost)
            n = lens[r]
            p = 0
            while tours[r, p] != s:
                p += 1
            for j in range(p, n - 1):
                tours[r, j] = tours[r, j + 1]
            lens[r] = n - 1
            rcost[r] = _tour_cost(D, H, T, turns, r, tours[r], n - 1)
            owner[s] = -1
        if regret > 0 and U[it, kr] < regret:  # regret-2 recreate
            nt = _regret(D, H, T, turns, K, cnear, hnear, tours, lens, rcost, owner, removed, q, U[it, ko:], B, charge,
                         w, budgeted, mark, touched, save_t, save_l, save_c, nt, cr, cn, ic, ip, done, cmark)
            q_random = 0
        else:
            q_random = q
        # a random order of the removed sensors: insertion sort of their keys (stable, q is small)
        for k in range(q_random):
            j = k
            key = U[it, ko + k]
            while j > 0 and U[it, ko + order[j - 1]] > key:
                order[j] = order[j - 1]
                j -= 1
            order[j] = k
        # recreate: each removed sensor, in that order, to its cheapest insertion. _offered's, _bid's and _insert's
        # rules are written out here, the kernel's hot loop: through the inline helpers it ran 1.2-1.7x slower
        # (uniform_67x200, 100,000 steps, back to back against the loop as written)
        for k in range(q_random):
            s = removed[order[k]]
            bd = np.inf
            br = -1
            bp = -1
            nc = 0  # granular: the owners of s's nearest sensors, then the robots with the nearest homes
            for k2 in range(cnear.shape[1] + hnear.shape[1]):
                r = owner[cnear[s, k2]] if k2 < cnear.shape[1] else hnear[s, k2 - cnear.shape[1]]
                if r >= 0 and not cmark[r]:
                    cmark[r] = True
                    cand[nc] = r
                    nc += 1
            for i in range(nc):
                cmark[cand[i]] = False
            for sweep in range(2):  # the candidates (every robot without any), then every robot if none had room
                if sweep and (br >= 0 or nc == 0):
                    break
                listed = nc > 0 and sweep == 0
                for i in range(nc if listed else N):
                    r = cand[i] if listed else i
                    if lens[r] >= K:
                        continue
                    d, p = _cheapest_insertion(D, H, T, turns, r, tours[r], lens[r], s)
                    if budgeted:
                        d = penalised(rcost[r] + d, B[r], charge, w) - penalised(rcost[r], B[r], charge, w)
                    if d < bd:
                        bd, br, bp = d, r, p
            nt = _log(br, nt, mark, touched, save_t, save_l, save_c, tours, lens, rcost)
            n = lens[br]
            for j in range(n, bp, -1):
                tours[br, j] = tours[br, j - 1]
            tours[br, bp] = s
            lens[br] = n + 1
            if budgeted:  # bd was the penalised marginal cost: the tour's own cost afresh
                rcost[br] = _tour_cost(D, H, T, turns, br, tours[br], n + 1)
            else:
                rcost[br] += bd
            owner[s] = br
        new = _total(rcost, B, charge, w, budgeted)
        ok = not within or _within(rcost, B)
        if new < cur - temps[it] * np.log(max(U[it, 2], 1e-300)) or (within and ok and new < best_cost[0]):
            for t in range(nt):
                r = touched[t]
                rcost[r] = _tour_cost(D, H, T, turns, r, tours[r], lens[r])
            cur = _total(rcost, B, charge, w, budgeted)
            ok = not within or _within(rcost, B)
            accepted += 1
            if ok and cur < best_cost[0]:
                best_cost[0] = cur
                best_tours[:, :] = tours
                best_lens[:] = lens
        else:  # undo
            for t in range(nt):
                r = touched[t]
                tours[r, :] = save_t[r]
                lens[r] = save_l[r]
                rcost[r] = save_c[r]
            for k in range(q):
                owner[removed[k]] = was[k]
            ok = not within or _within(rcost, B)
        if tally is not None and ok:
            tally[0] += 1
        for t in range(nt):
            mark[touched[t]] = False
    return accepted


#: Steps per compiled call: the caller's clock is checked between chunks. Under a clock the first chunk
#: is :data:`FIRST_CHUNK` steps, and the others at most half the time left at its pace (at least
#: :data:`MIN_CHUNK`).
CHUNK = 4096
#: Soft budgets (``soft``): the first weight of a joule over a budget, and the share of steps the weight's
#: control aims to end within every budget (Vidal et al. 2012's HGS: 1.2x up below it, 0.85x down above).
SOFT_WEIGHT = 1.0
SOFT_TARGET = 0.2
FIRST_CHUNK = 256
MIN_CHUNK = 64


def warmup() -> None:
    """Compile (or load from numba's cache) the kernel outside any timed solve."""
    D = np.zeros((2, 2))
    H = np.ones((1, 2))
    tours = np.array([[0, 1]], dtype=np.int64)
    fake = TurnTable(np.zeros((2, 2)), np.ones(2), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(1), 0)
    T = fake.kernel_args()
    insertion_order(D, H, 0, [0, 1], fake)  # the Python-level calls' own specialisations
    tour_costs(D, H, tours, np.array([2]), fake)
    for turns in (False, True):
        ruin_recreate(D, H, T, turns, 2, np.array([[0, 1], [1, 0]], dtype=np.int64), *granular_lists(D, H, 2, 1),
                      tours.copy(), np.array([2]),
                      np.array([2.0]), np.zeros(2, dtype=np.int64), tours.copy(), np.array([2]), np.array([2.0]),
                      np.full((1, 5), 0.5), np.ones(1), 1, 2, np.full(1, np.inf), 0.0, 0.0, False, False,
                      np.zeros(1, dtype=np.int64), 0, 0, 0.0, 0.0, 0.0)  # every argument given: the solves' own types


def nearest_first(D, width: int) -> np.ndarray:
    """``(M, width)`` each sensor's sensors by bound, itself first (ties by index): the ruin's neighbour lists."""
    Dn = np.array(D, dtype=float)
    np.fill_diagonal(Dn, -1.0)
    return np.ascontiguousarray(np.argsort(Dn, axis=1, kind="stable")[:, :width])  # the full sort not kept


def granular_widths(granular: int, K: int, N: int, M: int) -> tuple[int, int]:
    """``(g, h)``: the granular recreate's near sensors a sensor has (``min(granular, M - 1)``) and near homes
    (``ceil(g / K)``, at most ``N``; 0 with ``g``), :func:`granular_lists`' widths."""
    g = int(min(max(granular, 0), max(M - 1, 0)))
    return g, (min(-(-g // max(K, 1)), N) if g > 0 else 0)


def granular_lists(D, H, K: int, granular: int, order=None) -> tuple[np.ndarray, np.ndarray]:
    """The granular recreate's candidate lists: ``(M, g)`` each sensor's ``g = min(granular, M - 1)`` nearest
    other sensors (their owners are offered it) and ``(M, h)`` the robots of its ``h = ceil(g / K)`` nearest
    homes (robots with room but no sensor near); both without columns for ``granular = 0`` (every robot).
    ``order``: :func:`nearest_first` of ``D`` at least ``g + 1`` wide, where the caller has it."""
    N, M = H.shape
    g, h = granular_widths(granular, K, N, M)
    if g == 0:
        return np.zeros((M, 0), dtype=np.int64), np.zeros((M, 0), dtype=np.int64)
    order = nearest_first(D, g + 1) if order is None else order
    cnear = np.ascontiguousarray(order[:, 1:g + 1], dtype=np.int64)
    hnear = np.ascontiguousarray(np.argsort(H, axis=0, kind="stable")[:h].T, dtype=np.int64)
    return cnear, hnear


def _turn_args(turns) -> tuple:
    """The kernels' ``(T, turns)`` for a :class:`~mes_bench.routes.turns.TurnTable` or ``None``."""
    return (no_turns(), False) if turns is None else (turns.kernel_args(), True)


def tour_costs(D, H, tours, lens, turns=None) -> np.ndarray:
    """Each robot's tour cost under the bounds (a plain-Python sum of the pairs), plus its turn
    surcharges (:func:`mes_bench.routes.turns.tour_surcharge`) with a ``turns`` table."""
    out = np.zeros(len(lens))
    for r in range(len(lens)):
        t = [int(s) for s in tours[r, :lens[r]]]
        if t:
            out[r] = H[r, t[0]] + H[r, t[-1]] + sum(D[a, b] for a, b in zip(t, t[1:]))
            if turns is not None:
                out[r] += tour_surcharge(*turns.kernel_args(), D.shape[0], r, np.asarray(t, dtype=np.int64), len(t))
    return out


class _Chain:
    """One annealing chain's state between chunks: its current plan (tours, lengths, costs, owners), what its
    steps price with and its best plan (:class:`_Phase`), its schedule's length and position, and its pace
    (steps and seconds before the pace the projection follows, its first chunk's rate, kernel seconds)."""

    def __init__(self, t, ln, c, o, phase, steps):
        self.t, self.ln, self.c, self.o, self.phase = t, ln, c, o, phase
        self.steps, self.at = int(steps), 0
        self.since, self.rate, self.spent = (0, 0.0), None, 0.0


class _Phase(NamedTuple):
    """What a chain's steps price with (the turn table's kernel arguments, whether tours pay the surcharges,
    the budgets) and the best plan they update in place."""

    T: tuple
    turns: bool
    B: np.ndarray
    best_t: np.ndarray
    best_l: np.ndarray
    best_c: np.ndarray


def ruin_and_recreate(D, H, K: int, start, rng: np.random.Generator, steps: int, *, t0: float, t1: float,
                      qmin: int, qmax: int, chains: int = 1, deadline=None,
                      fill: bool = False, penalty=None, turns=None, granular: int = 0, turns_from: float = 0.0,
                      turns_penalty=None, race: int = 1, race_at: float = 0.3,
                      soft: bool = False, strings: float = 0.0, regret: float = 0.0) -> tuple[list[tuple[int, ...]], dict]:
    """The cheapest plan (under the bounds, with ``turns`` their turn surcharges) of ``chains`` annealing chains of ``steps`` steps each from ``start``.

    Parameters
    ----------
    D, H
        ``(M, M)`` sensor-sensor and ``(N, M)`` home-sensor heading-free bounds, J (finite off the diagonal).
    K
        ``m_max``.
    start
        One sensor set per robot, at most ``K`` each, every sensor once; each is put in
        :func:`insertion_order` (``ruin_start_bound`` is that plan's bound).
    rng
        The run's generator: every uniform number comes from it.
    steps
        Steps of each chain (fewer when ``deadline`` expires first).
    chains
        Independent chains, one after the other, each from ``start`` with the full
        temperature schedule (the runs of one chain vary widely at ``big_50x200``: the best
        of a few short chains beats one long one of the same steps).
    t0, t1
        First and last temperature, as shares of :func:`temperature_scale` (the mean
        single-sensor tour's bound).
    qmin, qmax
        Sensors removed per step (clipped to ``[1, M]``).
    deadline
        Optional :class:`~mes_bench.solving.stop.Deadline`: expired on entry, no step runs (the
        start is returned); else checked between chunks (:data:`CHUNK`).
    fill
        Under a ``deadline`` with a limit: each chain gets an equal share of the time left and
        stretches its temperature schedule over it (its steps re-projected after every chunk
        from the chain's measured pace), to at most ``steps``. Where the clock does not bind,
        nothing changes. Without ``fill``, a chain the clock cuts ends the stage with its
        schedule unfinished.
    penalty
        A :class:`~mes_bench.routes.budgets.Penalty` (battery budgets): plans are priced with
        each tour's bound penalised over its robot's budget; ``None``: the bounds' sums.
    turns
        A :class:`~mes_bench.routes.turns.TurnTable`: every tour costs its bounds plus its turn
        surcharges (the insertions, the starts' order and the budgets alike); ``None``: the bounds.
    granular
        Sensors whose robots a removed sensor is offered to (:func:`granular_lists`); 0: every robot.
    turns_from
        With ``turns``: the share of each chain's schedule priced on the bounds alone before the turn
        surcharges take over (0: every step pays them). The chain goes on from its current plan,
        re-priced; only plans of the turn-aware steps compete for the best plan, so every chain's best
        is priced alike. Under ``fill`` the steps left are re-projected from the pace since the switch.
    turns_penalty
        With ``turns_from > 0`` and budgets: ``penalty``'s budgets as the turn-aware steps price them
        (``penalty`` is then the bounds' own); ``None``: ``penalty`` for both.
    race, race_at
        With ``race > 1``, each chain's place is taken by ``race`` chains from ``start``, one after the
        other, each run to ``race_at`` of its schedule (under ``fill`` the schedules stretched together
        over the chain's share, about ``1 + (race - 1) race_at`` of them); the one with the cheapest plan
        (its own best, or its current plan once it prices the turn surcharges) goes on to the end, and every
        racer's best competes for the best as a chain's does.
    soft
        With ``penalty``: soft budgets. No fixed charge; a joule over a budget costs a weight that starts at
        :data:`SOFT_WEIGHT` and, after every chunk, rises 1.2x where fewer than :data:`SOFT_TARGET` of its
        steps ended within every budget and falls 0.85x where more did (within ``[1e-3, 1e3]``); only plans
        within every budget become a chain's best. ``False``: :class:`~mes_bench.routes.budgets.Penalty`'s
        charge and weight throughout.
    strings
        The share of steps whose ruin removes strings of tours near the seed (SISR, :func:`sisr_sizes`: on average
        about the mean of ``qmin, qmax`` sensors) instead of the seed's nearest sensors (0: none, 1: every step).
    regret
        The share of steps whose recreate is regret-2 (:func:`_regret`: the sensor with the most to lose by
        waiting goes back first) instead of the random order's cheapest insertions (0: none, 1: every step).

    Returns
    -------
    The best plan's sensor sets (sorted tuples, one per robot) and counters
    ``{"ruin_steps", "ruin_accepted", "ruin_chains", "ruin_start_bound", "ruin_best_bound"}``
    (``ruin_steps`` over every chain; ``ruin_chains`` the chains begun), with ``race > 1`` also
    ``"ruin_raced"`` (the racers begun over every chain).
    """
    N, M = H.shape
    D = np.ascontiguousarray(D, dtype=float)
    H = np.ascontiguousarray(H, dtype=float)
    staged = turns is not None and turns_from > 0
    first = None if staged else turns  # what the first steps (all steps, unstaged) price tours with
    tours = np.full((N, max(K, 1)), -1, dtype=np.int64)
    lens = np.zeros(N, dtype=np.int64)
    owner = np.full(M, -1, dtype=np.int64)
    for r, t in enumerate(start):
        t = insertion_order(D, H, r, t, first)
        tours[r, :len(t)] = t
        lens[r] = len(t)
        owner[t] = r
    info = {"ruin_steps": 0, "ruin_accepted": 0, "ruin_chains": 0}
    rcost = tour_costs(D, H, tours, lens, first)
    T, use_turns = _turn_args(first)
    budgeted = penalty is not None
    B = np.ascontiguousarray(penalty.budget if budgeted else np.full(N, np.inf), dtype=float)
    B2 = np.ascontiguousarray(turns_penalty.budget, dtype=float) if budgeted and turns_penalty is not None else B
    charge, weight = (penalty.charge, penalty.weight) if budgeted else (0.0, 0.0)
    soft = bool(soft) and budgeted
    if soft:  # no fixed charge; the weight a joule over costs follows the share of steps within the budgets
        charge, weight = 0.0, SOFT_WEIGHT
    wv = [weight]
    tally = np.zeros(1, dtype=np.int64)
    start_cost = float(penalty(rcost, np.arange(N)).sum()) if budgeted else float(rcost.sum())
    info["ruin_start_bound"] = info["ruin_best_bound"] = start_cost
    qmax = int(min(max(qmax, 1), M))
    qmin = int(min(max(qmin, 1), qmax))
    if M == 0 or steps <= 0 or np.any(owner < 0) or (deadline is not None and deadline.expired()):
        return [tuple(sorted(t)) for t in _rows(tours, lens)], info
    strings = float(strings)
    kmax, lmax, cbar, rcap, width = sisr_sizes(qmin, qmax, K, M) if strings > 0 else (0, 0, 0.0, 0, qmax)
    regret = float(regret)
    cols = step_columns(qmin, qmax, K, M, strings, regret)
    order = nearest_first(D, max(width, granular + 1))  # one sort for the ruin's and the recreate's lists
    near = np.ascontiguousarray(order[:, :width])
    cnear, hnear = granular_lists(D, H, K, granular, order)
    best_t, best_l, best_c = tours.copy(), lens.copy(), np.array([start_cost if budgeted else rcost.sum()])
    if staged:  # the best plan is the turn-aware steps' own: no plan has been priced with the turns yet
        best_c[0] = np.inf
    unit = temperature_scale(H)

    def temps(at, n, steps):  # a geometric schedule's steps at .. at + n - 1 (per chunk: no array of every step)
        return unit * t0 * (t1 / t0) ** (np.arange(at, at + n) / max(steps - 1, 1))

    timed = deadline is not None and deadline.limit_s is not None
    fill = bool(fill) and timed
    cap = steps
    race, race_at = max(1, int(race)), float(race_at)

    def chain_state():
        """A chain at its first step: the start plan, a best plan of its own, the pace not measured yet."""
        own = _Phase(T, use_turns, B, best_t.copy(), best_l.copy(), np.array([np.inf]))
        return _Chain(tours.copy(), lens.copy(), rcost.copy(), owner.copy(), own, cap)

    def advance(st, until: float, chain_s: float, began: float) -> None:
        """Steps of chain ``st`` until ``until`` of its schedule (1: the end), the clock or the cap; under
        ``fill`` its schedule is stretched over ``chain_s`` seconds from ``began`` at its measured pace."""
        while st.at < st.steps and st.at < until * st.steps:
            if timed and deadline.expired():
                return
            if staged and not st.phase.turns and st.at >= turns_from * st.steps:  # the turn surcharges take over
                Tt = turns.kernel_args()
                st.c[:] = _priced(D, H, Tt, st.t, st.ln)
                if math.isfinite(st.phase.best_c[0]):  # the bounds' best plan, re-priced, competes too
                    bc = float(_total(_priced(D, H, Tt, st.phase.best_t, st.phase.best_l), B2, charge, weight,
                                      budgeted))
                    if bc < best_c[0]:
                        best_c[0] = bc
                        best_t[:, :], best_l[:] = st.phase.best_t, st.phase.best_l
                st.phase = _Phase(Tt, True, B2, best_t, best_l, best_c)
                st.since, st.rate = (st.at, st.spent), None  # the pace again: the turn-aware steps are slower
            n = CHUNK
            if timed:  # a first small chunk, then chunks of at most half the time left at the measured pace
                n = FIRST_CHUNK if st.rate is None else int(min(CHUNK, max(MIN_CHUNK,
                                                                           0.5 * st.rate * deadline.remaining())))
            if fill and st.at > st.since[0]:  # the schedule stretched over the chain's share at its pace, to the cap
                left = chain_s - (time.perf_counter() - began)
                pace = (st.at - st.since[0]) / max(st.spent - st.since[1], 1e-9)
                st.steps = int(min(cap, max(st.at + 1, st.at + pace * left)))
            n = min(n, st.steps - st.at)
            if until < 1.0:  # a race's cut falls between chunks
                n = max(1, min(n, math.ceil(until * st.steps) - st.at))
            if staged and not st.phase.turns:  # the switch falls between chunks
                n = max(1, min(n, math.ceil(turns_from * st.steps) - st.at))
            # one draw per chunk: the uniforms a step sees do not depend on the chunks (row-major draws)
            U = rng.random((n, cols))
            begun = time.perf_counter()
            info["ruin_accepted"] += int(ruin_recreate(D, H, st.phase.T, st.phase.turns, K, near, cnear, hnear, st.t,
                                                       st.ln, st.c, st.o, st.phase.best_t, st.phase.best_l,
                                                       st.phase.best_c, U, temps(st.at, n, st.steps), qmin, qmax, st.phase.B,
                                                       charge, wv[0], budgeted, soft, tally, kmax, lmax, cbar,
                                                       strings, regret))
            took = time.perf_counter() - begun
            st.spent += took
            if st.rate is None:
                st.rate = n / max(took, 1e-9)
            info["ruin_steps"] += n
            st.at += n
            if soft:  # Vidal et al. 2012's penalty control: about SOFT_TARGET of the plans within the budgets
                wv[0] = min(max(wv[0] * (1.2 if tally[0] < SOFT_TARGET * n else 0.85), 1e-3), 1e3)
                tally[0] = 0

    def keep(st) -> None:
        """A chain's own best plan competes for the best (unstaged chains: every plan is priced alike)."""
        if not staged and st.phase.best_c[0] < best_c[0]:
            best_c[0] = st.phase.best_c[0]
            best_t[:, :], best_l[:] = st.phase.best_t, st.phase.best_l

    def race_key(st) -> float:
        """A racer's rank: its own best plan's cost, or, once its steps price the turn surcharges (a switch
        before ``race_at``: its best is then the stage's, shared), its current plan's."""
        if st.phase.best_c is not best_c:
            return float(st.phase.best_c[0])
        return float(_total(st.c, st.phase.B, charge, weight, budgeted))

    chains = max(1, int(chains))
    st = None
    for chain in range(chains):
        if info["ruin_chains"] and timed and deadline.expired():
            break
        info["ruin_chains"] += 1
        chain_began = time.perf_counter()
        left = deadline.remaining() / (chains - chain) if fill else math.inf  # this chain's share of the time
        # the race: each racer's first race_at of a schedule stretched as if the survivor's whole chain,
        # (1 + (race - 1) race_at) schedules in all, fill the share; the racer with the cheapest plan goes on
        virtual = left / (1.0 + (race - 1) * race_at)
        racers = []
        for _ in range(race if race > 1 else 0):  # one chain alone is no race
            if racers and timed and deadline.expired():
                break
            st = chain_state()
            advance(st, race_at, virtual, time.perf_counter())
            keep(st)
            racers.append(st)
            info["ruin_raced"] = info.get("ruin_raced", 0) + 1
        began = time.perf_counter()
        if racers:  # the survivor's schedule goes on over what the racers left of the chain's share
            st = min(racers, key=race_key)
            chain_s = left - (began - chain_began)
        else:
            st = chain_state()
            chain_s = left
        advance(st, 1.0, chain_s, began)
        keep(st)
        if st.at < st.steps and not fill:
            break
    phase = st.phase if st is not None else _Phase(T, use_turns, B, best_t, best_l, best_c)
    if staged and not math.isfinite(best_c[0]):  # the clock ended every chain before its turn-aware steps
        best_t, best_l, best_c = phase.best_t, phase.best_l, phase.best_c
        if not math.isfinite(best_c[0]):
            best_t, best_l, best_c = tours, lens, np.array([start_cost])
    info["ruin_best_bound"] = float(best_c[0])
    return [tuple(sorted(t)) for t in _rows(best_t, best_l)], info


#: SISR's cap on a string's length (Christiaens and Vanden Berghe 2020's ``L_max``); below ``m_max`` it binds
SISR_LMAX = 10


def sisr_sizes(qmin: int, qmax: int, K: int, M: int) -> tuple[int, int, float, int, int]:
    """The string removal's sizes: ``(kmax, lmax, cbar, rcap, width)``; ``width >= qmax`` (a radial step's
    sensors are among them too). ``cbar``, the sensors a step removes on
    average (SISR's ``c-bar``), is the middle of ``[qmin, qmax]``; a string is at most ``lmax = min(SISR_LMAX,
    m_max)`` long (and at most the mean tour, per step); ``kmax = floor(2 cbar)`` strings at most (SISR's
    ``4 cbar / (1 + ls) - 1`` at ``ls = 1``, plus one); ``rcap = floor(4 cbar)`` sensors at most (``ks (ls + 1)``
    never exceeds ``4 cbar``); ``width``: the seed's nearest sensors walked, ``kmax`` tours' worth."""
    cbar = 0.5 * (qmin + qmax)
    lmax = max(1, min(SISR_LMAX, int(K)))
    kmax = max(1, int(2 * cbar))
    return kmax, lmax, cbar, max(1, min(int(4 * cbar), M)), max(1, min(M, kmax * max(int(K), 1) + 1))


def step_columns(qmin: int, qmax: int, K: int, M: int, strings: float, regret: float = 0.0) -> int:
    """The uniforms one step draws (a row of the kernel's ``U``): seed, ``q`` or the strings' count, acceptance,
    then with ``strings > 0`` the choice of removal and two per string, with ``regret > 0`` the choice of
    recreate, then one sort key per removed sensor (``rcap >= qmax``: :func:`sisr_sizes`)."""
    extra = 1 if regret > 0 else 0
    if strings > 0:
        kmax, _, _, rcap, _ = sisr_sizes(qmin, qmax, K, M)
        return 4 + 2 * kmax + extra + rcap
    return 3 + extra + qmax


def chunk_bytes(qmin: int, qmax: int, K: int, M: int, strings: float, regret: float = 0.0) -> int:
    """The most bytes a chain's uniforms and temperatures hold: two chunks of draws (the next is drawn while the
    last one is still held) of :data:`CHUNK` rows of :func:`step_columns`, and a chunk's temperatures; float64."""
    return 8 * CHUNK * (2 * step_columns(qmin, qmax, K, M, strings, regret) + 1)


def regret_bytes(qmin: int, qmax: int, K: int, M: int, N: int, strings: float, regret: float, granular: int) -> int:
    """The regret recreate's scratch rows in a kernel call (with ``regret > 0``): per removed sensor its robots,
    bids and positions (``granular`` near sensors' owners and their homes' robots, or every robot), 8 bytes
    each, and its count and flag."""
    if regret <= 0:
        return 0
    rows = max(sisr_sizes(qmin, qmax, K, M)[3] if strings > 0 else 0, min(qmax, M), 1)
    g, h = granular_widths(granular, K, N, M)
    return rows * (24 * (g + h if g > 0 else N) + 9)


def _priced(D, H, T, tours, lens) -> np.ndarray:
    """Each row's turn-aware tour cost as the kernel prices it (``T``: a turn table's kernel arguments)."""
    return np.array([_tour_cost(D, H, T, True, r, tours[r], lens[r]) for r in range(len(lens))])


def insertion_order(D, H, r: int, sensors, turns=None) -> list[int]:
    """A visiting order of ``sensors`` for robot ``r``: farthest from home first (ties by index), each
    inserted where it costs least on the bounds, with ``turns`` their turn surcharges (the kernel's
    rule); independent of the order ``sensors`` come in."""
    T, use_turns = _turn_args(turns)
    todo = sorted((int(x) for x in sensors), key=lambda x: (-H[r, x], x))
    tour = np.full(max(len(todo), 1), -1, dtype=np.int64)
    for n, s in enumerate(todo):
        _, p = _cheapest_insertion(D, H, T, use_turns, r, tour, n, s)
        tour[p + 1:n + 1] = tour[p:n].copy()
        tour[p] = s
    return [int(s) for s in tour[:len(todo)]]


def insertion_bounds(problem, D, H, sets, turns=None) -> tuple[list[list[int]], np.ndarray]:
    """Each robot's set (one per robot) in insertion order on the pair bounds, and that tour's bound,
    the stops at its sensors included (v2 dwell): ``(tours, (N,) bounds)``; with ``turns`` the order and
    the cost are the turn-aware ones (:func:`tour_costs`)."""
    tours = [insertion_order(D, H, r, list(t), turns) for r, t in enumerate(sets)]
    lens = np.array([len(t) for t in tours], dtype=np.int64)
    bound = tour_costs(D, H, problem.padded(tours), lens, turns)
    if problem.oracle.dwell_j is not None:
        bound = bound + np.array([problem.oracle.dwell_j[list(t)].sum() for t in tours])
    return tours, bound


def bound_ratio(problem, D, H, turns=None) -> float:
    """The ratio (at most 1) of the pair bounds' cost to the exact energy over the nearest-robot plan's tours in
    insertion order, stops counted in both: a statistic of the instance (0.86-0.96 on the library's
    families) by which budgets are scaled where plans are priced on the bounds. With ``turns``, the
    ratio of the turn-aware cost (not a bound: it may be a little above 1, and is not clipped)."""
    from mes_bench.problem import nearest_sets

    tours, bound = insertion_bounds(problem, D, H, nearest_sets(problem), turns)
    exact = problem.tour_energies(tours)
    if exact.sum() <= 0:
        return 1.0
    ratio = float(bound.sum() / exact.sum())
    return ratio if turns is not None else min(ratio, 1.0)


def temperature_scale(H) -> float:
    """The mean over sensors of the cheapest single-sensor tour's bound, ``min_r 2 H[r, s]``, J.

    A property of the instance (not of a start plan, nor of how its sensors are numbered):
    the unit of the annealing temperatures ``t0`` and ``t1``.
    """
    return float(np.mean(2.0 * np.min(H, axis=0))) if H.size else 1.0


def _rows(tours, lens):
    return [[int(s) for s in tours[r, :lens[r]]] for r in range(len(lens))]
