"""The case base's storage and its compiled operations (the layer the kernels of Figs. 3–6 call).

:class:`CaseBaseData` is one case base as a NamedTuple of numpy arrays: the cases ⟨s, a, V⟩, their
ids and last uses (D2), the free-slot stack, the least-recently-used queue, the kd-tree index
(:mod:`pisrl.algorithm.casebase_index`) and, for the read-only phases, the θ-cell lists
(:mod:`pisrl.algorithm.casebase_cells`). Every operation on it is a module-level ``numba.njit``
function (nearest, nearest within θ, add, replace, mark used, delete, least recently used, the
brute force of Eq. 1); :func:`check_data` checks a :class:`CaseBaseData` before a kernel reads it.
What a case, a slot and an id are, and how the index answers exactly, is in
:mod:`pisrl.algorithm.casebase`, whose :class:`~pisrl.algorithm.casebase.CaseBase` wraps one
:class:`CaseBaseData` for Python code and re-exports every public name of this module.

Imports: numpy, numba and the index modules (casebase_index, casebase_cells).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from pisrl.algorithm import casebase_cells as cells
from pisrl.algorithm import casebase_index as index

# --------------------------------------------------------------------------------------------
# Storage
# --------------------------------------------------------------------------------------------
# Counters kept in CaseBaseData.meta (int64), by index.
M_LIVE = 0  # number of live cases |CB|
M_NEXT_ID = 1  # the id the next added case receives
M_HIGH = 2  # slots [0, M_HIGH) have held a case at some time
M_FREE = 3  # number of entries on the free-slot stack
M_USED_LB = 4  # a lower bound of the smallest last_used among the live cases
M_LRU_KEY = 5  # least-recently-used queue: the last_used its cases share,
M_LRU_HEAD = 6  # its first entry not yet known to be stale,
M_LRU_N = 7  # and its length (0: empty or invalid)
N_META = 8

FORMAT = "pisrl.casebase"
FORMAT_VERSION = 1

DEFAULT_LEAF_SIZE = 32
DEFAULT_MIN_BUFFER = 64
DEFAULT_BUFFER_RATIO = 2

_I64_MAX = np.iinfo(np.int64).max
_I64_MIN = np.iinfo(np.int64).min

#: The helicopter's contract: a case's state is the 12 observations, its action the 4 actions
#: (:mod:`pisrl.sim.helicopter`). Every function that flies a case base checks it
#: (:func:`check_helicopter_case_base`), and :meth:`CaseBase.load` expects it by default.
HELICOPTER_STATE_SIZE = 12
HELICOPTER_ACTION_SIZE = 4


class CaseBaseData(NamedTuple):
    """The arrays of one case base (``C`` = capacity in slots, ``n``/``m`` = state/action size).

    Cases: ``states`` (C, n) float64, ``actions`` (C, m) float64, ``values`` (C,) float64,
    ``last_used`` (C,) int64 (episode), ``ids`` (C,) int64 (−1 = free slot). Free-slot stack
    ``free`` (C,). Counters ``meta`` (:data:`N_META`,) int64 (the ``M_*`` indices). The kd-tree:
    ``tree_meta`` and the ``tree_*``, ``leaf_count``, ``slot_*``, ``node_*``, ``work``,
    ``scratch`` and ``stack_*`` arrays (:mod:`pisrl.algorithm.casebase_index` describes them).
    The least-recently-used queue ``lru_slot`` / ``lru_id`` (C,) (:func:`least_recently_used`).
    ``uses`` (C,) int64 is the D18 use counter, or an empty array when it is off (its length is
    the switch, so the compiled functions need no extra argument). The ``cell_*`` fields hold
    the read-only θ-cell lists (:mod:`pisrl.algorithm.casebase_cells`) in the data that
    :meth:`CaseBase.fast_data` hands out, and are empty in :attr:`CaseBase.data`.
    """

    states: np.ndarray
    actions: np.ndarray
    values: np.ndarray
    last_used: np.ndarray
    ids: np.ndarray
    free: np.ndarray
    meta: np.ndarray
    tree_meta: np.ndarray
    tree_points: np.ndarray
    tree_slot: np.ndarray
    tree_id: np.ndarray
    leaf_count: np.ndarray
    slot_leaf: np.ndarray
    slot_pos: np.ndarray
    node_box: np.ndarray
    node_left: np.ndarray
    node_dim: np.ndarray
    node_split: np.ndarray
    node_depth: np.ndarray
    work: np.ndarray
    scratch: np.ndarray
    stack_node: np.ndarray
    stack_bound: np.ndarray
    lru_slot: np.ndarray
    lru_id: np.ndarray
    uses: np.ndarray
    cell_meta: np.ndarray
    cell_par: np.ndarray
    cell_range: np.ndarray
    cell_table: np.ndarray
    cell_class: np.ndarray
    cell_slot: np.ndarray
    cell_code: np.ndarray
    cell_acc: np.ndarray
    cell_query: np.ndarray


def allocate(capacity: int, n_state: int, n_action: int, tree: tuple, track_uses: bool):
    """An empty :class:`CaseBaseData` with room for ``capacity`` cases of ``n_state``-D states
    and ``n_action``-D actions, its index of ``tree`` = (leaf size, minimum buffer, buffer
    ratio), with the D18 use counter when ``track_uses``
    (:class:`~pisrl.algorithm.casebase.CaseBase` checks the arguments)."""
    leaf_size, min_buffer, buffer_ratio = tree
    capacity = max(1, int(capacity))
    meta = np.zeros(N_META, dtype=np.int64)
    meta[M_USED_LB] = _I64_MIN
    i64 = np.int64
    return CaseBaseData(
        states=np.zeros((capacity, n_state)),
        actions=np.zeros((capacity, n_action)),
        values=np.zeros(capacity),
        last_used=np.zeros(capacity, dtype=i64),
        ids=np.full(capacity, -1, dtype=i64),
        free=np.zeros(capacity, dtype=i64),
        meta=meta,
        **index.allocate(capacity, n_state, leaf_size, min_buffer, buffer_ratio),
        lru_slot=np.zeros(capacity, dtype=i64),
        lru_id=np.zeros(capacity, dtype=i64),
        uses=np.zeros(capacity if track_uses else 0, dtype=i64),
        **cells.empty(min(index.HEAD, n_state)),
    )


# --------------------------------------------------------------------------------------------
# Compiled operations
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def case_count(data):
    """``|CB|``, the number of live cases."""
    return data.meta[M_LIVE]


@numba.njit(cache=True)
def free_capacity(data):
    """How many cases can still be added without :meth:`CaseBase.reserve`."""
    return data.ids.shape[0] - data.meta[M_LIVE]


@numba.njit(cache=True)
def case_id(data, slot):
    """The id of the case in ``slot`` (−1 if the slot is free)."""
    return data.ids[slot]


@numba.njit(cache=True)
def is_live(data, slot, cid):
    """Whether the case identified by ``(slot, cid)`` is still in the case base."""
    return slot >= 0 and cid >= 0 and data.ids[slot] == cid


_sq_dist = index.sq_dist  # the squared Eq. 1 distance, summed over dimensions 0, 1, …


@numba.njit(cache=True)
def nearest(data, s):
    """The case nearest to ``s`` by Eq. 1: ``(slot, distance)``; ``(−1, inf)`` if CB is empty.

    Exact; among cases at the same distance the one with the smallest id. (The query remembers
    its answer as the next query's first bound; nothing else changes.)
    """
    if data.meta[M_LIVE] == 0:
        return -1, np.inf
    if cells.usable(data, 0.0):  # the lists answer when a case lies within their θ
        slot, sq = cells.search(data, s, data.cell_par[cells.P_BOUND])
        if slot >= 0:
            return slot, math.sqrt(sq)
    slot, sq = index.search(data, s, np.inf)
    return slot, math.sqrt(sq)


@numba.njit(cache=True)
def nearest_within(data, s, theta):
    """The safety test: ``(slot, distance)`` of the nearest case if its distance is < θ (the state
    is *known*), else ``(−1, inf)`` (*unknown*). Same answer as :func:`nearest` followed by the
    test ``distance < theta``, found faster because the search starts from the bound θ.
    """
    if data.meta[M_LIVE] == 0 or not theta > 0.0:
        return -1, np.inf
    # Search a little beyond θ² so that rounding cannot drop a case with √d < θ, then test √d < θ.
    bound = theta * theta * (1.0 + 1e-9)
    slot = -2
    if cells.usable(data, bound):
        slot, sq = cells.search(data, s, bound)
    if slot == -2:
        slot, sq = index.search(data, s, bound)
    if slot < 0:
        return -1, np.inf
    dist = math.sqrt(sq)
    if dist < theta:
        return slot, dist
    return -1, np.inf


@numba.njit(cache=True)
def rebuild_index(data):
    """Build the kd-tree over every live case."""
    index.build(data, data.meta[M_HIGH])


@numba.njit(cache=True)
def refresh_index(data):
    """Rebuild the kd-tree when the insertions and deletions since its last build exceed
    ``max(min_buffer, size at that build / buffer_ratio)`` (its boxes, widened by insertions and
    kept by deletions, are then tight again)."""
    if index.stale(data):
        rebuild_index(data)


@numba.njit(cache=True)
def settle_index(data):
    """:func:`refresh_index`, called after a batch of additions and deletions (Fig. 6 (d)) that no
    query interrupts and before the first query of an episode."""
    refresh_index(data)


@numba.njit(cache=True)
def add_case(data, s, a, v, episode):
    """Add the case ⟨s, a, v⟩ used in ``episode``; return its slot (its id is ``ids[slot]``).

    Needs free capacity (:func:`free_capacity`; call :meth:`CaseBase.reserve` before a compiled
    episode): raises ``ValueError`` when the arrays are full.
    """
    slot = append_case(data, s, a, v, episode)
    refresh_index(data)
    return slot


@numba.njit(cache=True)
def append_case(data, s, a, v, episode):
    """:func:`add_case` without the rebuild check: for a batch of additions with no query in
    between; call :func:`settle_index` (or :func:`refresh_index`) after the batch. The case
    enters the tree at once, so queries stay exact in between."""
    meta = data.meta
    if meta[M_FREE] > 0:
        meta[M_FREE] -= 1
        slot = data.free[meta[M_FREE]]
    elif meta[M_HIGH] < data.ids.shape[0]:
        slot = meta[M_HIGH]
        meta[M_HIGH] += 1
    else:
        raise ValueError("case base is full: call CaseBase.reserve(n) before the episode")
    cid = meta[M_NEXT_ID]
    meta[M_NEXT_ID] = cid + 1
    for i in range(s.shape[0]):
        data.states[slot, i] = s[i]
    for i in range(a.shape[0]):
        data.actions[slot, i] = a[i]
    data.values[slot] = v
    data.last_used[slot] = episode
    data.ids[slot] = cid
    if data.uses.shape[0] > 0:  # D18: its creation is its first use
        data.uses[slot] = 1
    meta[M_LIVE] += 1
    # A new case has the largest id: it joins the LRU order behind every case used no later.
    if episode < meta[M_USED_LB]:
        meta[M_USED_LB] = episode
    if episode < meta[M_LRU_KEY]:
        meta[M_LRU_N] = 0
    index.insert(data, slot, meta[M_HIGH])
    return slot


@numba.njit(cache=True)
def delete_slot(data, slot):
    """Delete the case in ``slot`` (its id is never handed out again)."""
    meta = data.meta
    if slot < 0 or slot >= data.ids.shape[0] or data.ids[slot] < 0:
        raise ValueError("delete_slot: the slot holds no case")
    data.ids[slot] = -1
    index.remove(data, slot)
    data.free[meta[M_FREE]] = slot
    meta[M_FREE] += 1
    meta[M_LIVE] -= 1
    if meta[M_LIVE] == 0:
        rebuild_index(data)


@numba.njit(cache=True, inline="always")
def _set_last_used(data, slot, episode):
    meta = data.meta
    if episode < data.last_used[slot]:  # an earlier episode: the LRU queue may be out of order
        meta[M_LRU_N] = 0
    if episode < meta[M_USED_LB]:
        meta[M_USED_LB] = episode
    if data.uses.shape[0] > 0 and data.last_used[slot] != episode:  # D18: once per episode
        data.uses[slot] += 1
    data.last_used[slot] = episode


@numba.njit(cache=True)
def mark_used(data, slot, episode):
    """D2: the case in ``slot`` was used in ``episode``."""
    _set_last_used(data, slot, episode)


@numba.njit(cache=True)
def replace_case(data, slot, a, v, episode):
    """Replace the action and value of the case in ``slot`` (its state and id stay; D2: used)."""
    if data.ids[slot] < 0:
        raise ValueError("replace_case: the slot holds no case")
    for i in range(a.shape[0]):
        data.actions[slot, i] = a[i]
    data.values[slot] = v
    _set_last_used(data, slot, episode)


@numba.njit(cache=True)
def least_recently_used(data):
    """The slot of the live case with the smallest (last_used, id): the least recently used
    case, ties to the oldest; −1 if the case base is empty. Amortised O(1): the cases sharing the
    smallest last_used are queued in id order by one scan and handed out until the queue runs
    dry (a queued case used again since is skipped; an earlier last_used empties the queue)."""
    meta = data.meta
    ids = data.ids
    last_used = data.last_used
    while True:
        key = meta[M_LRU_KEY]
        for j in range(meta[M_LRU_HEAD], meta[M_LRU_N]):
            slot = data.lru_slot[j]
            if ids[slot] == data.lru_id[j] and last_used[slot] == key:
                meta[M_LRU_HEAD] = j
                return slot
        if meta[M_LIVE] == 0:
            meta[M_LRU_N] = 0
            return -1
        # Refill: every live case with the smallest last_used, in id order.
        smallest = _I64_MAX
        for slot in range(meta[M_HIGH]):
            if ids[slot] >= 0 and last_used[slot] < smallest:
                smallest = last_used[slot]
        n = 0
        for slot in range(meta[M_HIGH]):
            if ids[slot] >= 0 and last_used[slot] == smallest:
                data.lru_slot[n] = slot
                n += 1
        order = np.argsort(ids[data.lru_slot[:n]], kind="mergesort")
        queued = data.lru_slot[:n][order]
        for j in range(n):
            data.lru_slot[j] = queued[j]
            data.lru_id[j] = ids[queued[j]]
        meta[M_LRU_KEY] = smallest
        meta[M_LRU_HEAD] = 0
        meta[M_LRU_N] = n
        meta[M_USED_LB] = smallest


@numba.njit(cache=True)
def brute_force_nearest(data, s):
    """Reference for the tests: Eq. 1 by scanning every slot (ties: smaller id)."""
    best = np.inf
    best_slot = -1
    best_id = _I64_MAX
    for slot in range(data.meta[M_HIGH]):
        cid = data.ids[slot]
        if cid < 0:
            continue
        d = _sq_dist(data.states, slot, s)
        if d < best or (d == best and cid < best_id):
            best = d
            best_slot = slot
            best_id = cid
    return best_slot, math.sqrt(best)


# --------------------------------------------------------------------------------------------
# The boundary check of every function that flies a case base
# --------------------------------------------------------------------------------------------
_FLOAT_FIELDS = ("states", "actions", "values", "tree_points", "node_box", "node_split",
                 "scratch", "stack_bound")  # fmt: skip
_DTYPES = {"cell_par": np.float64, "cell_class": np.int32, "cell_slot": np.int32,
           "cell_code": np.uint8, "cell_acc": np.uint16}  # fmt: skip
_PER_SLOT = ("values", "last_used", "ids", "free", "slot_leaf", "slot_pos", "work", "lru_slot",
             "lru_id")  # fmt: skip


def check_data(data, name: str = "case_base", *, deep: bool = True) -> CaseBaseData:
    """Check that ``data`` is a consistent :class:`CaseBaseData` before a kernel reads it.

    Every array must be C-contiguous, of its dtype and of the size the others imply (capacity
    C, state size n, action size m, leaves L of room B, nodes N) and the counters in ``meta`` and
    ``tree_meta`` must lie within the arrays (O(1)); with ``deep``, also the slots that the free
    list and the index name must exist, the tree's nodes must form a tree of bounded depth and
    the live cases be finite (O(C), vectorised: a few ms at 50 000 cases), so that no compiled
    operation reads or writes outside the arrays. ``ValueError`` naming ``name`` otherwise.
    """
    if not isinstance(data, CaseBaseData):
        raise TypeError(
            f"{name} must be a CaseBase (or its CaseBaseData), got {type(data).__name__}"
        )

    def bad(why: str) -> ValueError:
        return ValueError(f"{name} is not a consistent case base: {why}")

    for field in CaseBaseData._fields:
        arr = getattr(data, field)
        if not isinstance(arr, np.ndarray) or not arr.flags.c_contiguous:
            raise bad(f"{field} must be a C-contiguous numpy array")
        if not arr.flags.writeable:
            raise bad(f"{field} must be writeable")
    states, actions, points = data.states, data.actions, data.tree_points
    if states.ndim != 2 or actions.ndim != 2 or len(actions) != len(states):
        raise bad(f"states {states.shape} and actions {actions.shape} must be (C, n) and (C, m)")
    if points.ndim != 3 or data.node_box.ndim != 2:
        raise bad(f"tree_points {points.shape} and node_box {data.node_box.shape} must be "
                  f"(L, n, B) and (N, 2h)")  # fmt: skip
    cap, n_state = states.shape
    leaves, room = points.shape[0], points.shape[2]
    nodes, head = data.node_box.shape[0], min(index.HEAD, n_state)
    shapes = {
        "states": (cap, n_state), "actions": (cap, actions.shape[1]), "meta": (N_META,),
        "tree_meta": (index.N_TREE_META,), "tree_points": (leaves, n_state, room),
        "tree_slot": (leaves, room), "tree_id": (leaves, room), "leaf_count": (leaves,),
        "node_box": (nodes, 2 * head), "node_left": (nodes,),
        "node_dim": (nodes,), "node_split": (nodes,), "node_depth": (nodes,),
        "scratch": (room,), "stack_node": (index.STACK,), "stack_bound": (index.STACK,),
        "cell_meta": (cells.N_CELL_META,), "cell_par": (cells.N_CELL_PAR,),
        "cell_range": (3, head), "cell_table": (len(data.cell_table), 4),
        "cell_class": (len(data.cell_class), cells.NCLASS + 1),
        "cell_slot": (len(data.cell_slot),),
        "cell_code": (len(data.cell_slot) * head + cells.CHUNK,),
        "cell_acc": (len(data.cell_acc),), "cell_query": (head,),
        **{k: (cap,) for k in _PER_SLOT},
    }  # fmt: skip
    for field, shape in shapes.items():
        arr = getattr(data, field)
        dtype = _DTYPES.get(field, np.float64 if field in _FLOAT_FIELDS else np.int64)
        if arr.shape != shape or arr.dtype != dtype:
            raise bad(f"{field} must be a {np.dtype(dtype)} array of shape {shape}, got "
                      f"{arr.dtype} {arr.shape}")  # fmt: skip
    if cap < 1 or leaves < 1 or nodes < 1 or room < 1:
        raise bad(f"it has no room (capacity {cap}, {leaves} leaves of {room}, {nodes} nodes)")
    meta, tree = data.meta, data.tree_meta
    limits = {
        M_LIVE: (0, cap), M_HIGH: (0, cap), M_FREE: (0, cap), M_LRU_HEAD: (0, cap),
        M_LRU_N: (0, cap), M_NEXT_ID: (0, _I64_MAX),
    }  # fmt: skip
    tree_limits = {
        index.T_N: (0, cap), index.T_NODES: (0, nodes), index.T_LEAVES: (0, leaves),
        index.T_LEAF: (1, _I64_MAX), index.T_MIN_CHANGES: (1, _I64_MAX),
        index.T_RATIO: (1, _I64_MAX), index.T_HINT_SLOT: (-1, cap - 1),
        index.T_DEPTH: (0, index.MAX_DEPTH),
    }  # fmt: skip
    for counters, which, table in ((meta, "meta", limits), (tree, "tree_meta", tree_limits)):
        for k, (lo, hi) in table.items():
            if not lo <= counters[k] <= hi:
                raise bad(f"counter {which}[{k}] = {counters[k]} is outside [{lo}, {hi}]")
    if meta[M_LIVE] > meta[M_HIGH] or meta[M_LIVE] + meta[M_FREE] != meta[M_HIGH]:
        raise bad("its live, free and used slot counts disagree")
    if tree[index.T_N] != meta[M_LIVE] or (meta[M_LIVE] > 0) != (tree[index.T_NODES] > 0):
        raise bad("its kd-tree does not hold its live cases")
    cm = data.cell_meta
    if cm[cells.C_ON]:
        rows = len(data.cell_table)
        if not (
            cm[cells.C_HEAD] == head
            and 1 <= cm[cells.C_K]
            and 1 <= cm[cells.C_R]
            and cm[cells.C_K] + 2 * cm[cells.C_R] <= 256
            and 0 < cm[cells.C_BITS] < 63
            and rows == 1 << cm[cells.C_BITS]
            and cm[cells.C_ENTRIES] == len(data.cell_slot)
            and cm[cells.C_CELLS] == len(data.cell_class)
            and 0 <= cm[cells.C_MAXLEN] <= len(data.cell_acc) - cells.CHUNK
            and np.isfinite(data.cell_par).all()
        ):
            raise bad("its θ-cell lists do not fit their arrays")
    if not deep:
        return data
    high, n_nodes, n_leaves = meta[M_HIGH], tree[index.T_NODES], tree[index.T_LEAVES]

    def slots_ok(slots) -> bool:
        return bool(np.all((slots >= 0) & (slots < high)))

    count = data.leaf_count[:n_leaves]
    used = np.arange(room) < count[:, None]
    if not (
        np.all((count >= 0) & (count <= room))
        and slots_ok(data.free[: meta[M_FREE]])
        and slots_ok(data.tree_slot[:n_leaves][used])
        and slots_ok(data.lru_slot[: meta[M_LRU_N]])
        and np.all((data.slot_leaf >= -1) & (data.slot_leaf < n_leaves))
        and np.all((data.slot_pos >= -1) & (data.slot_pos < room))
    ):
        raise bad("its free list or index names slots that do not exist")
    if np.count_nonzero(data.ids[:high] >= 0) != meta[M_LIVE] or np.any(data.ids[high:] >= 0):
        raise bad("its ids disagree with its count of live cases")
    if cm[cells.C_ON]:
        table = data.cell_table[data.cell_table[:, 0] >= 0]
        start, count, cell = table[:, 1], table[:, 2], table[:, 3]
        classes = data.cell_class
        if not (
            np.all((start >= 0) & (count >= 0) & (count <= cm[cells.C_MAXLEN]))
            and np.all(start + count <= len(data.cell_slot))
            and np.all((cell >= 0) & (cell < len(classes)))
            and np.all(np.diff(classes, axis=1) >= 0)
            and np.all(classes[:, 0] == 0)
            and np.all(classes[cell, -1] == count)
            and slots_ok(data.cell_slot)
        ):
            raise bad("its θ-cell lists name entries or slots that do not exist")
    if n_nodes:
        left, depth = data.node_left[:n_nodes], data.node_depth[:n_nodes]
        inner = np.flatnonzero(left >= 0)
        kids = left[inner]
        ok = (
            np.all((left >= 0) | (-1 - left < n_leaves))
            and np.all((kids > inner) & (kids + 1 < n_nodes))
            and np.all((data.node_dim[inner] >= 0) & (data.node_dim[inner] < head))
            and depth[0] == 0
            and np.all((depth >= 0) & (depth <= index.MAX_DEPTH))
            and np.all(depth[kids] == depth[inner] + 1)
            and np.all(depth[kids + 1] == depth[inner] + 1)
        )
        if ok:  # every node but the root is the child of exactly one node
            parents = np.zeros(n_nodes, dtype=np.int64)
            np.add.at(parents, kids, 1)
            np.add.at(parents, kids + 1, 1)
            ok = parents[0] == 0 and bool(np.all(parents[1:] == 1))
        if not ok:
            raise bad("its kd-tree nodes do not form a tree within the arrays")
    # Every slot ever used: a deleted case's row keeps its (finite) numbers.
    if not (np.isfinite(states[:high]).all() and np.isfinite(actions[:high]).all()):
        raise bad("states and actions must be finite")
    return data
