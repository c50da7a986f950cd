"""The θ-cell lists: a read-only index for the phases that fly a case base without changing its
cases (the greedy case-base policy of the evaluations, Fig. 5's Monte Carlo episodes, Fig. 8).

A hash grid over the first h = min(6, n) dimensions (the helicopter's velocities and positions)
whose every cell lists each case that may lie within θ of some point of the cell. A query reads
the one list of its cell instead of walking the kd-tree, which costs a fraction of a tree query
but makes every insertion or deletion touch dozens of lists: the lists are built once for a
phase in which the set of cases stays the same (marking cases used and averaging values do not
change it) and are used only while it does (:mod:`pisrl.algorithm.casebase` checks the tree's
count of insertions and deletions before every query and falls back to the tree otherwise).

Integer bins
------------
Coordinates are cut into bins of a power-of-two width w: ``g = floor(x / w)`` is exact (the
division by a power of two is), and for two points in bins g_p, g_q
``|x_p − x_q| ≥ (|g_p − g_q| − 1)·w`` holds exactly. A cell is K bins wide per dimension. For a
case p and a cell c, m_i is the number of bins between g_p and the cell's bins in dimension i
(0 inside); every point q of the cell then has ``|x_p − x_q| ≥ max(m_i − 1, 0)·w``, so when
``w² Σ max(m_i − 1, 0)² > θ²(1 + 1e-9)`` every q of the cell is farther from p than any bound the
safety test searches with, whatever the other dimensions: p is left out of c's list. Every case
that a search bounded by θ²(1 + 1e-9) could return is therefore in the list of the query's
cell.

Each list entry stores the case's slot and its bins relative to the cell (one byte per
dimension, ``g_p − (cell start − R)``, R the reach in bins), dimension by dimension within the
cell's block, the cell's entries ordered by their lower bound to the cell. A query computes for
every entry the integer ``M = Σ max(|code_p − code_q| − 1, 0)²`` (as vectors; ``w²·M`` is a lower
bound of the squared distance, exact in floating point up to a relative 1e-9 margin kept in the
comparison) and computes the exact Eq. 1 distance, in dimension order as the brute force does,
only for the entries whose M can still beat the best: the answer — slot, distance, ties by id —
is the brute force's over every case within the bound, which are all in the list.

Memory is about ``entries per case × 11`` bytes per case; the cell side (a multiple of w near
α·θ) is the knob: :func:`choose_alpha` takes the smallest α of :data:`ALPHAS` whose estimated
entries stay within :data:`MAX_ENTRIES` per case and :data:`MAX_BYTES` in all (at θ = 0.141:
α = 1.25, ≈ 131 entries per case, 130 MB at 80 000 cases).

Imports: numpy, numba and :mod:`pisrl.algorithm.casebase_index`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from pisrl.algorithm import casebase_index as index

# Counters kept in cell_meta (int64), by index.
C_ON = 0  # 1 when the lists are built
C_GEOMETRY = 1  # the tree's T_GEOMETRY when they were built
C_HEAD = 2  # h, the dimensions of the grid
C_K = 3  # bins per cell side
C_R = 4  # reach in bins
C_BITS = 5  # log2 of the hash table's rows
C_MAXLEN = 6  # the longest list
C_ENTRIES = 7  # entries of all lists
C_CELLS = 8  # cells with a list
C_LIMIT = 9  # the largest Σ max(m − 1, 0)² of a listed entry
N_CELL_META = 10

# Parameters kept in cell_par (float64), by index.
P_THETA = 0  # θ of the build
P_BOUND = 1  # θ²(1 + 1e-9), the largest squared bound the lists answer for
P_W = 2  # bin width w (a power of two)
P_INV_W = 3  # 1 / w
N_CELL_PAR = 4

#: Cell sides tried, in units of θ (smaller: shorter lists, more entries per case).
ALPHAS = (1.0, 1.25, 1.5, 2.0, 3.0)
#: Default bound on the entries per case, and on the bytes of all entries (a slot, h codes
#: and the cell's share of the table: ≈ 11 bytes each).
MAX_ENTRIES = 140
MAX_BYTES = 120_000_000
_ENTRY_BYTES = 11
#: Distance classes of a cell's entries (by their lower bound to the cell): a query stops at
#: the first class whose entries are all farther than its best.
NCLASS = 8
#: The lower bounds of a class are computed for a whole number of these entries (the lists'
#: arrays have that much room at their end).
CHUNK = 32

#: A flight of at least this many steps per case builds the lists (a build costs about as many
#: steps' worth of the time the lists save).
BUILD_STEPS_PER_CASE = 8

_MARGIN = 1e-9
_HASH = np.uint64(0x9E3779B97F4A7C15)
_BIN_LIMIT = 2.0**50  # |x / w| beyond this: no lists (the tree answers)
_I64_MAX = np.iinfo(np.int64).max


def empty(h: int) -> dict:
    """The cell fields of a case base without lists (the same types, no room)."""
    return {
        "cell_meta": np.zeros(N_CELL_META, dtype=np.int64),
        "cell_par": np.zeros(N_CELL_PAR),
        "cell_range": np.zeros((3, h), dtype=np.int64),
        "cell_table": np.zeros((0, 4), dtype=np.int64),
        "cell_class": np.zeros((0, NCLASS + 1), dtype=np.int32),
        "cell_slot": np.zeros(0, dtype=np.int32),
        "cell_code": np.zeros(CHUNK, dtype=np.uint8),
        "cell_acc": np.zeros(CHUNK, dtype=np.uint16),
        "cell_query": np.zeros(h, dtype=np.int64),
    }


# --------------------------------------------------------------------------------------------
# Build
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _grid(theta, alpha):
    """(w, K, R, L): bin width, bins per cell, reach in bins, the largest admissible
    Σ max(m − 1, 0)² of a listed entry."""
    bound = theta * theta * (1.0 + _MARGIN)
    # w: a power of two with (α + 2)·θ / w ≤ 250, so that a cell and its reach fit in a byte
    w = 2.0 ** math.ceil(math.log2((alpha + 2.0) * theta / 250.0))
    inv = 1.0 / w
    limit = bound * (1.0 + _MARGIN) * inv * inv
    reach = int(math.floor(math.sqrt(limit))) + 2
    k = max(1, int(math.floor(alpha * theta * inv)))
    while k + 2 * reach > 256 and k > 1:
        k -= 1
    return w, k, reach, int(math.floor(limit))


@numba.njit(cache=True)
def _bins(states, slots, inv, h):
    """``floor(x / w)`` of the first h coordinates of ``states[slots]``; ok = False when one is
    too large for exact integer bins."""
    g = np.empty((slots.shape[0], h), dtype=np.int64)
    for k in range(slots.shape[0]):
        for i in range(h):
            x = states[slots[k], i] * inv
            if not abs(x) < _BIN_LIMIT:
                return g, False
            g[k, i] = np.int64(math.floor(x))
    return g, True


@numba.njit(cache=True, inline="always")
def _slot_of(table, bits, key):
    """The table row of ``key``, or of the empty row where it would go."""
    mask = table.shape[0] - 1
    t = np.int64((np.uint64(key) * _HASH) >> np.uint64(64 - bits))
    while table[t, 0] >= 0 and table[t, 0] != key:
        t = (t + 1) & mask
    return t


@numba.njit(cache=True)
def _reachable(g, k, reach, limit, cmin, stride, cand, cost, ncand, out_key, out_cost, out_code):
    """The cells whose list holds the case of bins ``g``: their keys, the case's lower bound
    Σ max(m − 1, 0)² to each and its codes there; returns how many."""
    h = g.shape[0]
    for i in range(h):
        c0 = (g[i] - reach) // k
        c1 = (g[i] + reach) // k
        m = 0
        for c in range(c0, c1 + 1):
            first = c * k
            if g[i] < first:
                d = first - g[i] - 1
            elif g[i] > first + k - 1:
                d = g[i] - (first + k - 1) - 1
            else:
                d = 0
            cand[i, m] = c
            cost[i, m] = d * d if d > 0 else 0
            m += 1
        ncand[i] = m
    idx = np.zeros(h + 1, dtype=np.int64)
    part = np.zeros(h + 1, dtype=np.int64)
    n = 0
    depth = 0
    while depth >= 0:
        if idx[depth] >= ncand[depth]:
            depth -= 1
            if depth >= 0:
                idx[depth] += 1
            continue
        p = part[depth] + cost[depth, idx[depth]]
        if p > limit:
            idx[depth] += 1
            continue
        if depth < h - 1:
            part[depth + 1] = p
            depth += 1
            idx[depth] = 0
            continue
        key = 0
        for i in range(h):
            c = cand[i, idx[i]]
            key += (c - cmin[i]) * stride[i]
            out_code[n, i] = g[i] - (c * k - reach)
        out_key[n] = key
        out_cost[n] = p
        n += 1
        idx[depth] += 1
    return n


@numba.njit(cache=True, inline="always")
def _class_of(cost, limit):
    """The distance class of an entry, ⌊NCLASS·√(cost / limit)⌋ in integers."""
    c = 0
    while c < NCLASS - 1 and NCLASS * NCLASS * cost >= limit * (c + 1) * (c + 1):
        c += 1
    return c


@numba.njit(cache=True, inline="always")
def _class_floor(c, limit):
    """The smallest cost of an entry of class ``c``."""
    return (limit * c * c + NCLASS * NCLASS - 1) // (NCLASS * NCLASS)


@numba.njit(cache=True)
def _build(states, ids, high, theta, alpha, h):
    """The lists of the live cases below slot ``high`` for θ with cell side ≈ α·θ."""
    w, k, reach, limit = _grid(theta, alpha)
    inv = 1.0 / w
    n = 0
    for slot in range(high):
        if ids[slot] >= 0:
            n += 1
    live = np.empty(n, dtype=np.int64)
    n = 0
    for slot in range(high):
        if ids[slot] >= 0:
            live[n] = slot
            n += 1
    meta = np.zeros(N_CELL_META, dtype=np.int64)
    par = np.array([theta, theta * theta * (1.0 + _MARGIN), w, inv])
    rng = np.zeros((3, h), dtype=np.int64)
    none = (np.zeros((0, 4), np.int64), np.zeros((0, NCLASS + 1), np.int32))
    g, ok = _bins(states, live, inv, h)
    if not ok or n == 0:
        return meta, par, rng, none[0], none[1], np.zeros(0, np.int32), np.zeros(CHUNK, np.uint8)
    cmin = rng[0]
    span = rng[1]
    stride = rng[2]
    total = 1.0
    for i in range(h):
        lo = g[0, i]
        hi = g[0, i]
        for j in range(n):
            lo = min(lo, g[j, i])
            hi = max(hi, g[j, i])
        cmin[i] = (lo - reach) // k
        span[i] = (hi + reach) // k - cmin[i] + 1
        total *= span[i]
    if total >= 2.0**62:
        return meta, par, rng, none[0], none[1], np.zeros(0, np.int32), np.zeros(CHUNK, np.uint8)
    size = 1
    for i in range(h):
        stride[i] = size
        size *= span[i]
    # Cases in the order of their own cell, so that consecutive cases touch the same lists.
    home = np.empty(n, dtype=np.int64)
    for j in range(n):
        key = 0
        for i in range(h):
            key += (g[j, i] // k - cmin[i]) * stride[i]
        home[j] = key
    order = np.argsort(home, kind="mergesort")
    cand, cost, ncand, out_key, out_cost, out_code = _list_scratch(h, (2 * reach) // k + 2)
    # Count the entries of every cell and class. Table rows: key, start, count, cell number.
    bits = 10
    table = np.full((1 << bits, 4), -1, dtype=np.int64)
    counts = np.zeros((1024, NCLASS), dtype=np.int32)
    cells = 0
    entries = 0
    for j in order:
        m = _reachable(g[j], k, reach, limit, cmin, stride, cand, cost, ncand, out_key, out_cost,
                       out_code)  # fmt: skip
        entries += m
        for e in range(m):
            t = _slot_of(table, bits, out_key[e])
            if table[t, 0] < 0:
                table[t, 0] = out_key[e]
                table[t, 2] = 0
                table[t, 3] = cells
                cells += 1
                if cells > counts.shape[0]:
                    more = np.zeros((2 * counts.shape[0], NCLASS), dtype=np.int32)
                    more[: counts.shape[0]] = counts
                    counts = more
                if 2 * cells > table.shape[0]:
                    bits += 1
                    old = table
                    table = np.full((1 << bits, 4), -1, dtype=np.int64)
                    for r in range(old.shape[0]):
                        if old[r, 0] >= 0:
                            t2 = _slot_of(table, bits, old[r, 0])
                            for c in range(4):
                                table[t2, c] = old[r, c]
                    t = _slot_of(table, bits, out_key[e])
            table[t, 2] += 1
            counts[table[t, 3], _class_of(out_cost[e], limit)] += 1
    # Starts, in cell order; each cell's classes in order within it.
    start = np.zeros(cells + 1, dtype=np.int64)
    classes = np.zeros((cells, NCLASS + 1), dtype=np.int32)
    maxlen = 0
    for c in range(cells):
        m = 0
        for q in range(NCLASS):
            classes[c, q] = m
            m += counts[c, q]
            counts[c, q] = 0
        classes[c, NCLASS] = m
        start[c + 1] = start[c] + m
        maxlen = max(maxlen, m)
    for t in range(table.shape[0]):
        if table[t, 0] >= 0:
            table[t, 1] = start[table[t, 3]]
    # Fill: slot and codes of each entry, the codes dimension by dimension in the cell's block.
    cell_slot = np.empty(entries, dtype=np.int32)
    cell_code = np.zeros(entries * h + CHUNK, dtype=np.uint8)
    for j in order:
        m = _reachable(g[j], k, reach, limit, cmin, stride, cand, cost, ncand, out_key, out_cost,
                       out_code)  # fmt: skip
        for e in range(m):
            t = _slot_of(table, bits, out_key[e])
            c = table[t, 3]
            q = _class_of(out_cost[e], limit)
            r = classes[c, q] + counts[c, q]
            counts[c, q] += 1
            first = table[t, 1]
            size = table[t, 2]
            cell_slot[first + r] = live[j]
            for i in range(h):
                cell_code[first * h + i * size + r] = out_code[e, i]
    meta[C_ON] = 1
    meta[C_HEAD] = h
    meta[C_K] = k
    meta[C_R] = reach
    meta[C_LIMIT] = limit
    meta[C_BITS] = bits
    meta[C_MAXLEN] = maxlen
    meta[C_ENTRIES] = entries
    meta[C_CELLS] = cells
    return meta, par, rng, table, classes, cell_slot, cell_code


@numba.njit(cache=True)
def _list_scratch(h, width):
    """The work arrays of the cells a case lists into: per head dimension its ``width``
    candidate bins and their costs, and the up to width^h cells with their keys, costs, codes."""
    per = width**h
    cand = np.empty((h, width), dtype=np.int64)
    cost = np.empty_like(cand)
    ncand = np.empty(h, dtype=np.int64)
    out_key = np.empty(per, dtype=np.int64)
    out_cost = np.empty(per, dtype=np.int64)
    out_code = np.empty((per, h), dtype=np.int64)
    return cand, cost, ncand, out_key, out_cost, out_code


@numba.njit(cache=True)
def _estimate(states, ids, high, theta, alpha, h, every):
    """Mean entries per case of the lists for α, from every ``every``-th live case."""
    w, k, reach, limit = _grid(theta, alpha)
    inv = 1.0 / w
    cand, cost, ncand, out_key, out_cost, out_code = _list_scratch(h, (2 * reach) // k + 2)
    zero = np.zeros(h, dtype=np.int64)
    g = np.empty(h, dtype=np.int64)
    seen = 0
    total = 0
    j = 0
    for slot in range(high):
        if ids[slot] < 0:
            continue
        j += 1
        if j % every:
            continue
        for i in range(h):
            x = states[slot, i] * inv
            if not abs(x) < _BIN_LIMIT:
                return np.inf
            g[i] = np.int64(math.floor(x))
        total += _reachable(g, k, reach, limit, zero, zero, cand, cost, ncand, out_key,
                            out_cost, out_code)  # fmt: skip
        seen += 1
    return total / max(seen, 1)


def choose_alpha(data, theta: float, max_entries: float = MAX_ENTRIES) -> float:
    """The smallest α of :data:`ALPHAS` whose lists are estimated (from up to 2000 cases) to
    hold at most ``max_entries`` entries per case and :data:`MAX_BYTES` in all (the largest α
    otherwise)."""
    live = int(data.meta[0])
    every = max(1, live // 2000)
    h = min(index.HEAD, data.states.shape[1])
    high = int(data.meta[2])
    max_entries = min(max_entries, MAX_BYTES / (_ENTRY_BYTES * max(live, 1)))
    for alpha in ALPHAS:
        if _estimate(data.states, data.ids, high, float(theta), alpha, h, every) <= max_entries:
            return alpha
    return ALPHAS[-1]


def build(data, theta: float, alpha: float) -> dict:
    """The cell fields for ``data``'s live cases (``cell_meta[C_ON]`` = 0 when its coordinates
    are too large for integer bins: the tree then answers)."""
    h = min(index.HEAD, data.states.shape[1])
    meta, par, rng, table, classes, slots, codes = _build(
        data.states, data.ids, int(data.meta[2]), float(theta), float(alpha), h
    )
    meta[C_GEOMETRY] = data.tree_meta[index.T_GEOMETRY]
    return {
        "cell_meta": meta,
        "cell_par": par,
        "cell_range": rng,
        "cell_table": table,
        "cell_class": classes,
        "cell_slot": slots,
        "cell_code": codes,
        "cell_acc": np.zeros(int(meta[C_MAXLEN]) + CHUNK, dtype=np.uint16),
        "cell_query": np.zeros(h, dtype=np.int64),
    }


def nbytes(fields: dict) -> int:
    """Bytes of the lists."""
    return sum(a.nbytes for a in fields.values())


# --------------------------------------------------------------------------------------------
# Search
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def usable(data, bound):
    """Whether the lists are built for the case base's present cases and answer a search
    bounded by ``bound`` (squared)."""
    cm = data.cell_meta
    return (
        cm[C_ON] == 1
        and cm[C_GEOMETRY] == data.tree_meta[index.T_GEOMETRY]
        and bound <= data.cell_par[P_BOUND]
    )


@numba.njit(cache=True, inline="always")
def _term(code, q):
    """max(|code − q| − 1, 0)², at most 100² (one byte and sixteen bits, so that a vector holds
    many entries): never above the true term, so a sum of them is still a lower bound, and
    exact for every entry that a bound of at most 100² keeps."""
    d = np.uint8(max(code, q) - min(code, q))
    d = np.uint8(d - np.uint8(1)) if d > 0 else np.uint8(0)
    d = min(d, np.uint8(100))
    return np.uint16(np.uint16(d) * np.uint16(d))


@numba.njit(cache=True, inline="always")
def _lower_bounds(codes, base, m, lo, hi, q, h, acc):
    """``acc[j]`` ← M of the cell's entry lo + j for j < hi − lo (the cell's block starts at
    ``base`` and holds ``m`` entries per dimension; ``q`` the query's codes), each term at most
    100² (:func:`_term`). The pass runs over whole vectors of :data:`CHUNK` entries; what it
    computes past hi − lo is not read."""
    n = (hi - lo + CHUNK - 1) // CHUNK * CHUNK
    if h == 6:  # the helicopter's head, one pass
        r0 = codes[base + lo : base + lo + n]
        r1 = codes[base + m + lo : base + m + lo + n]
        r2 = codes[base + 2 * m + lo : base + 2 * m + lo + n]
        r3 = codes[base + 3 * m + lo : base + 3 * m + lo + n]
        r4 = codes[base + 4 * m + lo : base + 4 * m + lo + n]
        r5 = codes[base + 5 * m + lo : base + 5 * m + lo + n]
        q0, q1, q2 = np.uint8(q[0]), np.uint8(q[1]), np.uint8(q[2])
        q3, q4, q5 = np.uint8(q[3]), np.uint8(q[4]), np.uint8(q[5])
        for j in range(n):
            a = np.uint16(_term(r0[j], q0) + _term(r1[j], q1))
            a = np.uint16(a + _term(r2[j], q2))
            a = np.uint16(a + _term(r3[j], q3))
            a = np.uint16(a + _term(r4[j], q4))
            acc[j] = np.uint16(a + _term(r5[j], q5))
    else:
        for j in range(n):
            acc[j] = 0
        for i in range(h):
            row = codes[base + i * m + lo : base + i * m + lo + n]
            qi = np.uint8(q[i])
            for j in range(n):
                acc[j] = np.uint16(acc[j] + _term(row[j], qi))


@numba.njit(cache=True)
def search(data, s, bound):
    """:func:`pisrl.algorithm.casebase_index.search` from the lists (see :func:`usable`): the
    case nearest to ``s`` among those with squared distance ≤ ``bound`` (ties: smaller id),
    ``(slot, squared distance)`` or ``(−1, bound)``; ``(−2, bound)`` when ``s`` is too far out
    for integer bins (the tree answers then)."""
    cm = data.cell_meta
    h = cm[C_HEAD]
    k = cm[C_K]
    reach = cm[C_R]
    inv = data.cell_par[P_INV_W]
    cmin = data.cell_range[0]
    span = data.cell_range[1]
    stride = data.cell_range[2]
    q = data.cell_query
    inv_k = 1.0 / k
    key = 0
    for i in range(h):
        x = s[i] * inv
        if not abs(x) < _BIN_LIMIT:
            return -2, bound  # not for the lists: the tree answers
        gq = np.int64(math.floor(x))
        c = np.int64(math.floor(gq * inv_k))  # gq // k, then made exact
        if c * k > gq:
            c -= 1
        elif (c + 1) * k <= gq:
            c += 1
        r = c - cmin[i]
        if r < 0 or r >= span[i]:
            return -1, bound  # no case within the bound
        key += r * stride[i]
        q[i] = gq - (c * k - reach)
    table = data.cell_table
    t = _slot_of(table, cm[C_BITS], key)
    if table[t, 0] != key:
        return -1, bound
    first = table[t, 1]
    m = table[t, 2]
    classes = data.cell_class[table[t, 3]]
    tree = data.tree_meta
    states = data.states
    ids = data.ids
    n = s.shape[0]
    best = bound
    best_slot = -1
    best_id = _I64_MAX
    hint = tree[index.T_HINT_SLOT]
    if hint >= 0 and ids[hint] == tree[index.T_HINT_ID]:
        d = index.sq_dist(states, hint, s)
        if d <= best:
            best = d
            best_slot = hint
            best_id = ids[hint]
    w2 = inv * inv
    limit = np.int64(math.floor(best * (1.0 + _MARGIN) * w2))
    acc = data.cell_acc
    slots = data.cell_slot
    codes = data.cell_code
    cell_limit = cm[C_LIMIT]
    for c in range(NCLASS):
        lo = classes[c]
        hi = classes[c + 1]
        if lo == hi:
            continue
        if _class_floor(c, cell_limit) > limit:
            break  # every entry left is farther than the best
        _lower_bounds(codes, first * h, m, lo, hi, q, h, acc)
        for j in range(hi - lo):
            if acc[j] > limit:
                continue
            slot = np.int64(slots[first + lo + j])
            a = 0.0
            for i in range(h):
                d = states[slot, i] - s[i]
                a += d * d
            if a > best:
                continue
            for i in range(h, n):
                d = states[slot, i] - s[i]
                a += d * d
            if a < best or (a == best and ids[slot] < best_id):
                best = a
                best_slot = slot
                best_id = ids[slot]
                limit = np.int64(math.floor(best * (1.0 + _MARGIN) * w2))
    if best_slot >= 0:
        tree[index.T_HINT_SLOT] = best_slot
        tree[index.T_HINT_ID] = best_id
    return best_slot, best
