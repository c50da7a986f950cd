"""The kd-tree of the case base: exact Eq. 1 retrieval, kept up to date case by case.

The compiled functions here work on the index fields of a
:class:`~pisrl.algorithm.casebase.CaseBaseData` (its ``tree_*`` and ``node_*`` arrays, its counters
``tree_meta``) and read its ``states`` and ``ids``; :mod:`pisrl.algorithm.casebase` calls them and
owns the storage. The index is not saved: :meth:`~pisrl.algorithm.casebase.CaseBase.load` builds it.

Layout
------
* **Leaves** of at most ``B`` cases (``B`` = the leaf size plus half of it, rounded up to 8):
  ``tree_points`` (L, n, B) holds leaf l's states dimension by dimension (``tree_points[l, i, j]``
  is coordinate i of its j-th case), so that a leaf is one block and each of its dimensions a
  contiguous row that the scan reads as a vector; ``tree_slot`` / ``tree_id`` (L, B) name the
  cases, ``leaf_count`` (L,) says how many there are. ``slot_leaf`` / ``slot_pos`` (C,) locate a
  slot's entry (−1: not in the tree).
* **Nodes**: ``node_left`` (−1 − l for a leaf holding leaf l; otherwise the first of the two
  children ``left``, ``left + 1``), the split ``node_dim`` / ``node_split`` (where an insertion
  goes), and a box ``node_box`` (N, 2h) over the first h = min(6, n) dimensions (the
  helicopter's velocities and positions, most of an Eq. 1 distance between visited states), its
  h lower ends then its h upper ends, that holds every case of the node.

Build and upkeep
----------------
:func:`build` splits a node of more than ``leaf_size`` cases at the median of the head dimension
in which its cases vary most (the variance split), breadth first, and bounds every node by the
tight box of its cases. After it, :func:`insert` walks down the splits to a leaf, widening the
boxes on the way, and splits a full leaf the same way (a local build of two leaves); :func:`remove`
moves the leaf's last entry into the hole (the boxes stay: looser, still bounds). Every insertion
and deletion counts as a change; :func:`stale` asks for a rebuild once the changes exceed
``max(min_changes, size at the last build / ratio)``, so that the boxes become tight again at an
amortised O(log n) per change. A rebuild is also forced when the pools of leaves or nodes run
out or a leaf split would pass :data:`MAX_DEPTH`.

Search
------
:func:`search` is a depth-first branch and bound from a bound (θ² for the safety test) and the
previous answer (the *hint*, whose distance is computed first): the nearer child first, a node
pruned only when its box's lower bound is *strictly* larger than the best squared distance so
far, so that every case tied with the best is still seen and the smaller id wins. A leaf is
scanned in two passes: the squared distances over the h head dimensions of all its cases (as
vectors), then, for the cases whose head sum is not above the best, the remaining dimensions.
Every sum runs over the dimensions in order, as Eq. 1's brute force does, and adds non-negative
terms, which rounding keeps monotonic: the box bound and the head sum are lower bounds of the
exact in-order sum, so the search is exactly the brute force, ties by id included.

Imports: numpy and numba only.
"""

from __future__ import annotations

import numba
import numpy as np

# Counters kept in tree_meta (int64), by index.
T_N = 0  # cases in the tree (= live cases)
T_NODES = 1  # nodes in use
T_LEAVES = 2  # leaves in use
T_LEAF = 3  # leaf size of a build
T_CHANGES = 4  # insertions and deletions since the last build
T_BUILT_N = 5  # cases at the last build
T_MIN_CHANGES = 6  # rebuild when T_CHANGES > max(T_MIN_CHANGES, T_BUILT_N // T_RATIO)
T_RATIO = 7
T_REBUILDS = 8  # builds so far (diagnostics)
T_DEPTH = 9  # depth of the deepest leaf (the root has depth 0)
T_HINT_SLOT = 10  # the previous answer (slot, id), the search's first bound
T_HINT_ID = 11
T_GEOMETRY = 12  # counts every insertion and deletion: the set of cases a read-only index saw
N_TREE_META = 13

#: The search's boxes and first pass read the first ``HEAD`` dimensions.
HEAD = 6
#: Deepest leaf an insertion may create (a rebuild is balanced: depth ≈ log2(n / leaf)).
MAX_DEPTH = 96
STACK = MAX_DEPTH + 8

_I64_MAX = np.iinfo(np.int64).max


def leaf_capacity(leaf_size: int) -> int:
    """B, the room of a leaf: the build's ``leaf_size`` plus half of it for insertions, rounded
    up to a multiple of 8 (a vector of float64)."""
    return -(-(leaf_size + max(1, leaf_size // 2)) // 8) * 8


def pool_sizes(capacity: int, leaf_size: int) -> tuple[int, int]:
    """(leaves, nodes) allocated for ``capacity`` cases: a build fills leaves to more than half
    of ``leaf_size``; the rest of the pool takes the splits of insertions until a rebuild."""
    leaves = 5 * capacity // (2 * max(1, leaf_size)) + 8
    return leaves, 2 * leaves


def allocate(capacity: int, n_state: int, leaf_size: int, min_changes: int, ratio: int) -> dict:
    """The index arrays (the ``tree_*``, ``node_*`` and ``slot_*`` fields) of an empty tree."""
    leaves, nodes = pool_sizes(capacity, leaf_size)
    b = leaf_capacity(leaf_size)
    h = min(HEAD, n_state)
    meta = np.zeros(N_TREE_META, dtype=np.int64)
    meta[T_LEAF] = leaf_size
    meta[T_MIN_CHANGES] = min_changes
    meta[T_RATIO] = ratio
    meta[T_HINT_SLOT] = -1
    meta[T_HINT_ID] = -1
    i64 = np.int64
    return {
        "tree_meta": meta,
        "tree_points": np.zeros((leaves, n_state, b)),
        "tree_slot": np.full((leaves, b), -1, dtype=i64),
        "tree_id": np.full((leaves, b), -1, dtype=i64),
        "leaf_count": np.zeros(leaves, dtype=i64),
        "slot_leaf": np.full(capacity, -1, dtype=i64),
        "slot_pos": np.full(capacity, -1, dtype=i64),
        "node_box": np.zeros((nodes, 2 * h)),
        "node_left": np.full(nodes, -1, dtype=i64),
        "node_dim": np.zeros(nodes, dtype=i64),
        "node_split": np.zeros(nodes),
        "node_depth": np.zeros(nodes, dtype=i64),
        "work": np.zeros(capacity, dtype=i64),
        "scratch": np.zeros(b),
        "stack_node": np.zeros(STACK, dtype=i64),
        "stack_bound": np.zeros(STACK),
    }


# --------------------------------------------------------------------------------------------
# Search
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def sq_dist(points, row, s):
    """Squared Eq. 1 distance of ``points[row]`` to ``s``, summed over dimensions 0, 1, …"""
    acc = 0.0
    for i in range(s.shape[0]):
        d = points[row, i] - s[i]
        acc += d * d
    return acc


@numba.njit(cache=True, inline="always")
def _box_bound(box, node, s, h):
    """Squared distance from ``s`` to the head box of ``node`` (max(lo − x, x − hi, 0) per
    axis, summed in order): a lower bound of the squared distance of every case in the node."""
    acc = 0.0
    for i in range(h):
        x = s[i]
        d = max(max(box[node, i] - x, x - box[node, h + i]), 0.0)
        acc += d * d
    return acc


@numba.njit(cache=True)
def search(data, s, bound):
    """The case nearest to ``s`` among those with squared distance ≤ ``bound`` (ties: the
    smaller id): ``(slot, squared distance)``, or ``(−1, bound)`` when no case is that near."""
    meta = data.tree_meta
    states = data.states
    best = bound
    best_slot = -1
    best_id = _I64_MAX
    hint = meta[T_HINT_SLOT]
    if hint >= 0 and data.ids[hint] == meta[T_HINT_ID]:
        d = sq_dist(states, hint, s)
        if d <= best:
            best = d
            best_slot = hint
            best_id = meta[T_HINT_ID]
    if meta[T_NODES] > 0:
        box = data.node_box
        node_left = data.node_left
        points = data.tree_points
        tree_id = data.tree_id
        count = data.leaf_count
        acc = data.scratch
        stack_node = data.stack_node
        stack_bound = data.stack_bound
        n = s.shape[0]
        h = box.shape[1] // 2
        stack_node[0] = 0
        stack_bound[0] = _box_bound(box, 0, s, h)
        top = 1
        while top > 0:
            top -= 1
            node = stack_node[top]
            if stack_bound[top] > best:
                continue
            left = node_left[node]
            if left < 0:
                leaf = -1 - left
                m = count[leaf]
                # The head sums of all the leaf's cases, as vectors; then the rest of the sum
                # for those not already above the best.
                x = s[0]
                for j in range(m):
                    d = points[leaf, 0, j] - x
                    acc[j] = d * d
                for i in range(1, h):
                    x = s[i]
                    for j in range(m):
                        d = points[leaf, i, j] - x
                        acc[j] += d * d
                for j in range(m):
                    a = acc[j]
                    if a > best:
                        continue
                    for i in range(h, n):
                        d = points[leaf, i, j] - s[i]
                        a += d * d
                    cid = tree_id[leaf, j]
                    if a < best or (a == best and cid < best_id):
                        best = a
                        best_slot = data.tree_slot[leaf, j]
                        best_id = cid
                continue
            b_left = _box_bound(box, left, s, h)
            b_right = _box_bound(box, left + 1, s, h)
            # Push the farther child first so that the nearer one is searched first.
            if b_left <= b_right:
                near, b_near, far, b_far = left, b_left, left + 1, b_right
            else:
                near, b_near, far, b_far = left + 1, b_right, left, b_left
            if b_far <= best:
                stack_node[top] = far
                stack_bound[top] = b_far
                top += 1
            if b_near <= best:
                stack_node[top] = near
                stack_bound[top] = b_near
                top += 1
    if best_slot >= 0:
        meta[T_HINT_SLOT] = best_slot
        meta[T_HINT_ID] = best_id
    return best_slot, best


# --------------------------------------------------------------------------------------------
# Build
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _split_dim(states, rows, start, end, h):
    """The head dimension in which ``states[rows[start:end]]`` vary most (first of equals)."""
    best_dim = 0
    best_var = -1.0
    k = end - start
    for i in range(h):
        mean = 0.0
        for j in range(start, end):
            mean += states[rows[j], i]
        mean /= k
        var = 0.0
        for j in range(start, end):
            d = states[rows[j], i] - mean
            var += d * d
        if var > best_var:
            best_var = var
            best_dim = i
    return best_dim


@numba.njit(cache=True)
def _select(states, rows, dim, lo, hi, k):
    """Reorder ``rows[lo … hi]`` so that ``rows[k]`` holds the k-th smallest
    ``states[·, dim]``, smaller-or-equal keys before it and larger-or-equal after it (Hoare's
    FIND)."""
    while hi > lo:
        a = states[rows[lo], dim]
        b = states[rows[(lo + hi) // 2], dim]
        c = states[rows[hi], dim]
        if a > b:
            a, b = b, a
        if b > c:
            b = c
            if a > b:
                b = a
        pivot = b
        i = lo
        j = hi
        while i <= j:
            while states[rows[i], dim] < pivot:
                i += 1
            while states[rows[j], dim] > pivot:
                j -= 1
            if i <= j:
                t = rows[i]
                rows[i] = rows[j]
                rows[j] = t
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return


@numba.njit(cache=True)
def _fill_leaf(data, leaf, rows, start, end):
    """Leaf ``leaf`` ← the cases ``rows[start:end]`` (their states, slots and ids)."""
    states = data.states
    points = data.tree_points
    n = states.shape[1]
    for j in range(end - start):
        slot = rows[start + j]
        for i in range(n):
            points[leaf, i, j] = states[slot, i]
        data.tree_slot[leaf, j] = slot
        data.tree_id[leaf, j] = data.ids[slot]
        data.slot_leaf[slot] = leaf
        data.slot_pos[slot] = j
    data.leaf_count[leaf] = end - start


@numba.njit(cache=True)
def _leaf_box(data, node, leaf):
    """The box of ``node`` ← the tight head box of leaf ``leaf``'s cases (empty: a point)."""
    points = data.tree_points
    box = data.node_box
    h = box.shape[1] // 2
    m = data.leaf_count[leaf]
    for i in range(h):
        a = points[leaf, i, 0] if m > 0 else 0.0
        b = a
        for j in range(1, m):
            x = points[leaf, i, j]
            a = min(a, x)
            b = max(b, x)
        box[node, i] = a
        box[node, h + i] = b


@numba.njit(cache=True)
def build(data, high):
    """Build the tree over every live case of the slots below ``high``."""
    meta = data.tree_meta
    ids = data.ids
    states = data.states
    rows = data.work
    for j in range(data.slot_leaf.shape[0]):
        data.slot_leaf[j] = -1
        data.slot_pos[j] = -1
    n = 0
    for slot in range(high):
        if ids[slot] >= 0:
            rows[n] = slot
            n += 1
    meta[T_N] = n
    meta[T_BUILT_N] = n
    meta[T_CHANGES] = 0
    meta[T_REBUILDS] += 1
    meta[T_NODES] = 0
    meta[T_LEAVES] = 0
    meta[T_DEPTH] = 0
    if n == 0:
        return
    h = data.node_box.shape[1] // 2
    leaf_size = meta[T_LEAF]
    node_left = data.node_left
    # Top down, breadth first: the node's cases are rows[node_start : node_end] (kept in
    # node_dim / node_split until the node is split, scratch of the build).
    start_of = data.node_dim
    end_of = data.node_left
    start_of[0] = 0
    end_of[0] = n
    data.node_depth[0] = 0
    n_nodes = 1
    n_leaves = 0
    node = 0
    while node < n_nodes:
        start = start_of[node]
        end = end_of[node]
        if end - start > leaf_size:
            dim = _split_dim(states, rows, start, end, h)
            mid = (start + end) // 2
            _select(states, rows, dim, start, end - 1, mid)
            left = n_nodes
            n_nodes += 2
            start_of[left] = start
            end_of[left] = mid
            start_of[left + 1] = mid
            end_of[left + 1] = end
            data.node_depth[left] = data.node_depth[node] + 1
            data.node_depth[left + 1] = data.node_depth[node] + 1
            node_left[node] = left
            data.node_dim[node] = dim
            data.node_split[node] = states[rows[mid], dim]
        else:
            _fill_leaf(data, n_leaves, rows, start, end)
            node_left[node] = -1 - n_leaves
            meta[T_DEPTH] = max(meta[T_DEPTH], data.node_depth[node])
            n_leaves += 1
        node += 1
    meta[T_NODES] = n_nodes
    meta[T_LEAVES] = n_leaves
    # Bottom up: the tight box of each leaf, then of each node's two children.
    box = data.node_box
    for node in range(n_nodes - 1, -1, -1):
        left = node_left[node]
        if left < 0:
            _leaf_box(data, node, -1 - left)
        else:
            for i in range(h):
                box[node, i] = min(box[left, i], box[left + 1, i])
                box[node, h + i] = max(box[left, h + i], box[left + 1, h + i])


# --------------------------------------------------------------------------------------------
# Upkeep
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def stale(data):
    """Whether the changes since the last build call for a rebuild."""
    meta = data.tree_meta
    limit = max(meta[T_MIN_CHANGES], meta[T_BUILT_N] // meta[T_RATIO])
    return meta[T_CHANGES] > limit


@numba.njit(cache=True)
def _split_leaf(data, node):
    """Split the full leaf of ``node`` into two leaves (median of the head dimension of largest
    variance); False when the pools or :data:`MAX_DEPTH` forbid it."""
    meta = data.tree_meta
    if (
        meta[T_NODES] + 2 > data.node_left.shape[0]
        or meta[T_LEAVES] + 1 > data.leaf_count.shape[0]
        or data.node_depth[node] + 1 > MAX_DEPTH
    ):
        return False
    leaf = -1 - data.node_left[node]
    m = data.leaf_count[leaf]
    rows = data.work  # the build's scratch, free between builds
    for j in range(m):
        rows[j] = data.tree_slot[leaf, j]
    states = data.states
    dim = _split_dim(states, rows, 0, m, data.node_box.shape[1] // 2)
    mid = m // 2
    _select(states, rows, dim, 0, m - 1, mid)
    left = meta[T_NODES]
    new_leaf = meta[T_LEAVES]
    meta[T_NODES] = left + 2
    meta[T_LEAVES] = new_leaf + 1
    _fill_leaf(data, leaf, rows, 0, mid)
    _fill_leaf(data, new_leaf, rows, mid, m)
    data.node_left[left] = -1 - leaf
    data.node_left[left + 1] = -1 - new_leaf
    depth = data.node_depth[node] + 1
    data.node_depth[left] = depth
    data.node_depth[left + 1] = depth
    meta[T_DEPTH] = max(meta[T_DEPTH], depth)
    _leaf_box(data, left, leaf)
    _leaf_box(data, left + 1, new_leaf)
    data.node_left[node] = left
    data.node_dim[node] = dim
    data.node_split[node] = states[rows[mid], dim]
    return True


@numba.njit(cache=True)
def insert(data, slot, high):
    """Enter the live case in ``slot`` into the tree (a rebuild over the slots below ``high`` if
    its leaf is full and cannot be split)."""
    meta = data.tree_meta
    meta[T_GEOMETRY] += 1
    meta[T_CHANGES] += 1
    states = data.states
    box = data.node_box
    h = box.shape[1] // 2
    if meta[T_NODES] == 0:
        build(data, high)
        return
    node = 0
    while True:
        for i in range(h):
            x = states[slot, i]
            if x < box[node, i]:
                box[node, i] = x
            if x > box[node, h + i]:
                box[node, h + i] = x
        left = data.node_left[node]
        if left < 0:
            leaf = -1 - left
            if data.leaf_count[leaf] < data.tree_slot.shape[1]:
                break
            if not _split_leaf(data, node):
                build(data, high)
                return
            left = data.node_left[node]
        if states[slot, data.node_dim[node]] < data.node_split[node]:
            node = left
        else:
            node = left + 1
    j = data.leaf_count[leaf]
    points = data.tree_points
    for i in range(states.shape[1]):
        points[leaf, i, j] = states[slot, i]
    data.tree_slot[leaf, j] = slot
    data.tree_id[leaf, j] = data.ids[slot]
    data.slot_leaf[slot] = leaf
    data.slot_pos[slot] = j
    data.leaf_count[leaf] = j + 1
    meta[T_N] += 1


@numba.njit(cache=True)
def remove(data, slot):
    """Take the case in ``slot`` out of the tree (the leaf's last entry fills its place)."""
    leaf = data.slot_leaf[slot]
    if leaf < 0:
        return
    meta = data.tree_meta
    meta[T_GEOMETRY] += 1
    meta[T_CHANGES] += 1
    j = data.slot_pos[slot]
    last = data.leaf_count[leaf] - 1
    if j != last:
        points = data.tree_points
        for i in range(points.shape[1]):
            points[leaf, i, j] = points[leaf, i, last]
        moved = data.tree_slot[leaf, last]
        data.tree_slot[leaf, j] = moved
        data.tree_id[leaf, j] = data.tree_id[leaf, last]
        data.slot_pos[moved] = j
    data.tree_slot[leaf, last] = -1
    data.tree_id[leaf, last] = -1
    data.leaf_count[leaf] = last
    data.slot_leaf[slot] = -1
    data.slot_pos[slot] = -1
    meta[T_N] -= 1
