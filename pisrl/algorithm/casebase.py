"""The case base CB of PI-SRL: cases ⟨s, a, V⟩ with exact 1-nearest-neighbour retrieval (Eq. 1).

A *case* is a state s ∈ ℝⁿ (the 12 helicopter observations), an action a ∈ ℝᵐ (the 4 executed,
clipped actions) and a value V (0 in step 1; the Monte Carlo estimate of Fig. 5 in step 2). Every
case also carries

* a stable integer **id**, handed out in increasing order and never reused, and
* the episode in which it was **last used** (D2: the episode in which it was the nearest case
  within θ at some step, or in which it was created or replaced), which Fig. 4 reads, and
* optionally (:attr:`CaseBase.track_uses`) its **frequency of use** (D18): the number of distinct
  episodes in which it was used in the D2 sense, which the journal version's least-frequently-used
  management reads (:func:`pisrl.algorithm.fig4_management.manage_lfu`). The counter is off by
  default; a case base without it saves exactly the file it saved before the counter existed.

Retrieval is the paper's Eq. 1, the Euclidean distance on the raw state vector, exact, with ties
broken by the smaller id.

Two layers
----------
The per-step loops of Fig. 3 and Fig. 6 (b) are compiled, so the storage is a
:class:`CaseBaseData` (a NamedTuple of numpy arrays) and every operation on it is a module-level
``numba.njit`` function that a compiled kernel can call:

================================================ ==============================================
:func:`nearest(data, s) <nearest>`               ``(slot, distance)``; slot −1 when CB is empty
:func:`nearest_within(data, s, theta)`           ``(slot, distance)`` if distance < θ, else
                                                 ``(−1, inf)``: the safety test, faster
:func:`add_case(data, s, a, v, episode)`         new slot (needs capacity, see ``reserve``)
:func:`append_case`, :func:`settle_index`        the same for a batch: the rebuild check
                                                 once, after it
:func:`replace_case(data, slot, a, v, episode)`  new action and value; the state stays
:func:`mark_used(data, slot, episode)`           D2
:func:`delete_slot(data, slot)`                  remove a case
:func:`case_count`, :func:`case_id`,             size, id of a slot, whether ``(slot, id)``
:func:`is_live`, :func:`free_capacity`           still names a live case, adds left
================================================ ==============================================

:class:`CaseBase` wraps one :class:`CaseBaseData` for Python code (id-based add / replace /
delete, ``reserve``, ``copy``, ``save`` / ``load``, equality).

Slots and identity
------------------
A case lives in a *slot* (a row of the arrays). Slots are reused after a deletion, ids never are:
**the identity of a case is the pair (slot, id)**. A kernel that remembers a case across steps
(Fig. 6, D4) keeps both and tests :func:`is_live` before it touches the slot again. A slot does not
move while its case lives, and :meth:`CaseBase.reserve` keeps every slot where it was.

The index
---------
Exact search over a few hundred to ~80 000 cases, one query per simulator step, with cases added
and deleted online (Fig. 3 adds up to one per step, Fig. 6 (d) a batch after the episode): a
**kd-tree** (:mod:`pisrl.algorithm.casebase_index`) whose leaves hold up to ``leaf_size`` cases
after a build (median split on the head dimension of largest variance), stored dimension by
dimension so that a leaf is scanned as vectors, with a box over the first six dimensions per
node. A case is inserted into its leaf when it is added (a full leaf is split in two), and taken
out of it when it is deleted; the tree is rebuilt (tight boxes again) once the insertions and
deletions since its last build exceed ``max(min_buffer, size / buffer_ratio)``, checked by
:func:`refresh_index` after every add and management call and by :func:`settle_index` after a
batch and before an episode.

The query is a depth-first branch-and-bound that starts from the previous query's answer (the
*hint*: states along a trajectory are close, so its distance is often already a tight bound),
visits the nearer child first and prunes a node only when its box's lower bound is *strictly*
larger than the best distance so far, so that every case tied with the best is still seen and the
smallest id wins. The bound is exact in floating point: per dimension ``|q − box| ≤ |q − p|``
holds after rounding (rounding is monotonic) and the squared terms are summed in the same order
as the distances. The box bound sums only the first six dimensions (the helicopter's velocities
and positions, most of an Eq. 1 distance between visited states), a prefix of that same sum and
so still a lower bound; a case's distance is completed over the other six only when its head sum
is not above the best. The search is therefore exactly the brute force of Eq. 1
(``tests/test_casebase.py`` proves it with hypothesis). The index is never saved.

For the phases that fly a case base without adding or deleting cases (the evaluations of the
greedy case-base policy, Fig. 5, Fig. 8) :meth:`CaseBase.fast_data` attaches the read-only
θ-cell lists of :mod:`pisrl.algorithm.casebase_cells` (the same answers, ties by id included);
the kd-tree answers everywhere else and as soon as a case is added or deleted.

Measured (``tests/bench/test_bench_ratios.py``, two runs on a 2-core AMD EPYC (Zen 4) VM shared
with other work, as µs and as multiples of a simulator step of the same run; step-1 case bases
at θ = 0.141, queries the states the case-base policy visits): one safety-test query by the tree
≈ 2.9–4.3 / 4.2–6.6 / 5.5–6.2 µs (3.3–4.6 / 5.7–6.4 / 6.7–7.5 steps) at 10 000 / 40 000 /
80 000 cases, by the θ-cell lists ≈ 1.6–2.0 / 2.2–2.9 / 2.8–3.0 µs (3.0 / 2.7–4.0 / 4.3–4.8
steps), whose build takes ≈ 0.2 / 0.8–1.2 / 1.8–2.2 s and 25 / 78 / 130 MB (≈ 131 entries per
case); an insertion or a deletion ≈ 2–3 µs (3.4–3.8 steps). The tree's rebuild costs ≈ 23–28 ms
at 40 000 cases, about once per 20 000 changes.
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path
from typing import NamedTuple

import numba
import numpy as np

from pisrl import storage, validation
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


def allocate(
    capacity: int,
    n_state: int = 12,
    n_action: int = 4,
    *,
    leaf_size: int = DEFAULT_LEAF_SIZE,
    min_buffer: int = DEFAULT_MIN_BUFFER,
    buffer_ratio: int = DEFAULT_BUFFER_RATIO,
    track_uses: bool = False,
) -> CaseBaseData:
    """An empty :class:`CaseBaseData` with room for ``capacity`` cases (``track_uses``: with
    the D18 use counter)."""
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


@numba.njit(cache=True, inline="always")
def _sq_dist(points, row, s):
    """Squared Eq. 1 distance of ``points[row]`` to ``s``, summed over dimensions 0, 1, …"""
    acc = 0.0
    for i in range(s.shape[0]):
        d = points[row, i] - s[i]
        acc += d * d
    return acc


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
# Python wrapper
# --------------------------------------------------------------------------------------------
class Neighbour(NamedTuple):
    """A retrieved case: its ``id``, its ``slot`` and its Eq. 1 ``distance`` (−1, −1, inf: none)."""

    id: int
    slot: int
    distance: float


_ARRAYS = ("states", "actions", "values", "last_used", "ids")


class CaseBase:
    """A case base CB of cases ⟨s, a, V⟩ (see the module docstring).

    ``n_state`` and ``n_action`` are the sizes of s and a (12 and 4 for the helicopter);
    ``capacity`` the initial number of slots (it grows with :meth:`reserve`). The index
    parameters change speed, never answers: ``leaf_size`` (the cases of a leaf after a build) and
    ``min_buffer`` / ``buffer_ratio`` (the tree is rebuilt once the insertions and deletions since
    its last build exceed ``max(min_buffer, size / buffer_ratio)``).
    ``track_uses`` switches on the D18 use counter (:attr:`track_uses`).

    The properties ``states`` (n, 12), ``actions`` (n, 4), ``values`` (n,), ``last_used`` (n,)
    and ``ids`` (n,) are copies of the live cases ordered by id. Compiled kernels take
    :attr:`data`; fetch it again after :meth:`reserve`, which may reallocate.
    """

    def __init__(
        self,
        n_state: int = 12,
        n_action: int = 4,
        capacity: int = 1024,
        *,
        leaf_size: int = DEFAULT_LEAF_SIZE,
        min_buffer: int = DEFAULT_MIN_BUFFER,
        buffer_ratio: int = DEFAULT_BUFFER_RATIO,
        track_uses: bool = False,
    ):
        n_state = validation.integer(n_state, "n_state", 1)
        n_action = validation.integer(n_action, "n_action", 1)
        capacity = validation.integer(capacity, "capacity", 0)
        leaf_size = validation.integer(leaf_size, "leaf_size", 1)
        min_buffer = validation.integer(min_buffer, "min_buffer", 1)
        buffer_ratio = validation.integer(buffer_ratio, "buffer_ratio", 1)
        self._data = allocate(
            capacity,
            n_state,
            n_action,
            leaf_size=leaf_size,
            min_buffer=min_buffer,
            buffer_ratio=buffer_ratio,
            track_uses=bool(track_uses),
        )
        self._cells: dict | None = None  # the θ-cell lists of fast_data, while they hold

    # ---- shape and contents -------------------------------------------------------------
    @property
    def data(self) -> CaseBaseData:
        """The arrays, for compiled kernels (valid until the next :meth:`reserve`)."""
        return self._data

    @property
    def n_state(self) -> int:
        return self._data.states.shape[1]

    @property
    def n_action(self) -> int:
        return self._data.actions.shape[1]

    @property
    def capacity(self) -> int:
        return self._data.ids.shape[0]

    @property
    def next_id(self) -> int:
        """The id the next added case will receive."""
        return int(self._data.meta[M_NEXT_ID])

    def __len__(self) -> int:
        return int(self._data.meta[M_LIVE])

    def _live_slots(self) -> np.ndarray:
        ids = self._data.ids
        slots = np.flatnonzero(ids >= 0)
        return slots[np.argsort(ids[slots], kind="stable")]

    @property
    def slots(self) -> np.ndarray:
        """The slots of the live cases, ordered by id."""
        return self._live_slots()

    def _live(name: str, doc: str):  # a property factory, used in the class body only
        return property(lambda self: getattr(self._data, name)[self._live_slots()], doc=doc)

    states = _live("states", "The live cases' states (n, n_state), ordered by id.")
    actions = _live("actions", "The live cases' actions (n, n_action), ordered by id.")
    values = _live("values", "The live cases' values V (n,), ordered by id.")
    last_used = _live("last_used", "The episode of each live case's last use (n,), by id.")
    ids = _live("ids", "The live cases' ids (n,), increasing.")
    del _live

    @property
    def track_uses(self) -> bool:
        """Whether the D18 use counter runs. Switching it on starts every present case at 0
        uses (the count is of the uses since counting began); switching it off drops the counts.
        A case base that tracks uses saves them (``uses`` in :meth:`arrays`); one that does not
        saves the same file as before the counter existed."""
        return self._data.uses.shape[0] > 0

    @track_uses.setter
    def track_uses(self, on: bool) -> None:
        if not isinstance(on, bool | np.bool_):
            raise ValueError(f"track_uses must be True or False, got {on!r}")
        if bool(on) != self.track_uses:
            n = self.capacity if on else 0
            self._data = self._data._replace(uses=np.zeros(n, dtype=np.int64))

    @property
    def uses(self) -> np.ndarray:
        """D18: per live case (by id), the number of episodes in which it was used; ValueError
        when :attr:`track_uses` is off."""
        if not self.track_uses:
            raise ValueError("this case base does not count uses (track_uses is False)")
        return self._data.uses[self._live_slots()]

    def slot_of(self, case_id: int) -> int:
        """The slot of the live case ``case_id`` (KeyError if there is none)."""
        hit = np.flatnonzero(self._data.ids == case_id) if case_id >= 0 else ()
        if len(hit) != 1:
            raise KeyError(f"no live case with id {case_id}")
        return int(hit[0])

    def __contains__(self, case_id) -> bool:
        return case_id >= 0 and bool(np.any(self._data.ids == case_id))

    # ---- changes ------------------------------------------------------------------------
    def _vector(self, x, size: int, name: str) -> np.ndarray:
        arr = np.ascontiguousarray(x, dtype=np.float64)
        if arr.shape != (size,):
            raise ValueError(f"{name} must have shape ({size},), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite, got {arr}")
        return arr

    def add(self, state, action, value: float = 0.0, episode: int = 0) -> int:
        """Add the case ⟨state, action, value⟩ (used in ``episode``); return its id."""
        s = self._vector(state, self.n_state, "state")
        a = self._vector(action, self.n_action, "action")
        if not math.isfinite(value):
            raise ValueError(f"value must be finite, got {value}")
        self.reserve(1)
        slot = add_case(self._data, s, a, float(value), int(episode))
        return int(self._data.ids[slot])

    def replace(self, case_id: int, action, value: float, episode: int) -> None:
        """Give case ``case_id`` a new action and value (used in ``episode``)."""
        a = self._vector(action, self.n_action, "action")
        if not math.isfinite(value):
            raise ValueError(f"value must be finite, got {value}")
        replace_case(self._data, self.slot_of(case_id), a, float(value), int(episode))

    def mark_used(self, case_id: int, episode: int) -> None:
        mark_used(self._data, self.slot_of(case_id), int(episode))

    def delete(self, case_id: int) -> None:
        delete_slot(self._data, self.slot_of(case_id))
        refresh_index(self._data)

    def nearest(self, state) -> Neighbour:
        """The nearest case to ``state`` by Eq. 1 (ties: smaller id)."""
        slot, dist = nearest(self._data, self._vector(state, self.n_state, "state"))
        if slot < 0:
            return Neighbour(-1, -1, math.inf)
        return Neighbour(int(self._data.ids[slot]), int(slot), float(dist))

    def nearest_within(self, state, theta: float) -> Neighbour:
        """The nearest case if it is nearer than θ (a *known* state), else (−1, −1, inf)."""
        slot, dist = nearest_within(
            self._data, self._vector(state, self.n_state, "state"), float(theta)
        )
        if slot < 0:
            return Neighbour(-1, -1, math.inf)
        return Neighbour(int(self._data.ids[slot]), int(slot), float(dist))

    def reserve(self, n: int) -> None:
        """Make room for ``n`` more cases without reallocation (call before a compiled episode).

        Slots, ids and the index are kept; when the arrays grow, :attr:`data` is new.
        """
        if self._cells is not None and not self._cells_hold():
            self._cells = None  # the cases changed: the lists are of no more use
        d = self._data
        free = self.capacity - len(self)
        if free >= n:
            return
        new_cap = max(2 * self.capacity, len(self) + int(n))
        tree = d.tree_meta
        new = allocate(
            new_cap,
            self.n_state,
            self.n_action,
            leaf_size=int(tree[index.T_LEAF]),
            min_buffer=int(tree[index.T_MIN_CHANGES]),
            buffer_ratio=int(tree[index.T_RATIO]),
            track_uses=self.track_uses,
        )
        cap = self.capacity
        for name in _ARRAYS + ("free",) + (("uses",) if self.track_uses else ()):
            getattr(new, name)[:cap] = getattr(d, name)
        new.meta[:] = d.meta
        new.meta[M_LRU_N] = 0
        for k in (index.T_REBUILDS, index.T_GEOMETRY):
            new.tree_meta[k] = tree[k]
        rebuild_index(new)
        self._data = new

    def rebuild_index(self) -> None:
        """Rebuild the kd-tree over every case (answers never change; queries may get faster)."""
        rebuild_index(self._data)

    def _cells_hold(self, theta: float = 0.0) -> bool:
        c = self._cells
        return (
            c is not None
            and c["cell_meta"][cells.C_GEOMETRY] == self._data.tree_meta[index.T_GEOMETRY]
            and theta <= c["cell_par"][cells.P_THETA]
        )

    def fast_data(self, theta: float, *, build: bool = True) -> CaseBaseData:
        """:attr:`data` with the θ-cell lists for ``theta`` (:mod:`pisrl.algorithm.casebase_cells`),
        for a kernel that flies the case base without adding or deleting cases: the greedy
        policy's evaluations, Fig. 5, Fig. 8. Queries bounded by at most ``theta`` (and unbounded
        ones with a case within ``theta``) read the lists instead of the tree; the answers are
        the tree's. The lists are built on the first call and kept while the case base holds
        the same cases (a larger θ builds them again); once a kernel adds or deletes a case, its
        queries go back to the tree. The arrays of the cases are :attr:`data`'s own, so marks
        (D2) and values written through it are the case base's. ``build=False``: only lists
        already built; :attr:`data` itself when there are none."""
        theta = validation.real(theta, "theta", 0.0, lo_open=True)
        if not self._cells_hold(theta):
            if not build:
                return self._data
            self._cells = None  # free the old lists before the new ones are built
            alpha = cells.choose_alpha(self._data, theta)
            self._cells = cells.build(self._data, theta, alpha)
        return self._data._replace(**self._cells)

    def copy(self) -> CaseBase:
        """An independent copy (same slots, ids and index; not the θ-cell lists)."""
        out = CaseBase.__new__(CaseBase)
        out._data = CaseBaseData(*(x.copy() for x in self._data))
        out._cells = None
        return out

    # ---- equality and persistence ------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        """The canonical content: the live cases ordered by id, and the next id (and ``uses``,
        D18, only when the case base counts them)."""
        slots = self._live_slots()
        out = {name: getattr(self._data, name)[slots] for name in _ARRAYS}
        if self.track_uses:
            out["uses"] = self._data.uses[slots]
        out["next_id"] = np.array(self.next_id, dtype=np.int64)
        return out

    def __eq__(self, other) -> bool:
        if not isinstance(other, CaseBase):
            return NotImplemented
        a, b = self.arrays(), other.arrays()
        if a.keys() != b.keys():  # one counts uses (D18), the other does not
            return False
        return all(
            a[k].shape == b[k].shape
            and a[k].dtype == b[k].dtype
            and a[k].tobytes() == b[k].tobytes()
            for k in a
        )

    __hash__ = None

    def digest(self) -> str:
        """SHA-256 of the canonical content (equal case bases have equal digests)."""
        h = hashlib.sha256()
        for k, v in sorted(self.arrays().items()):
            h.update(k.encode())
            h.update(str(v.dtype).encode())
            h.update(str(v.shape).encode())
            h.update(np.ascontiguousarray(v).tobytes())
        return h.hexdigest()

    def __repr__(self) -> str:
        return f"CaseBase(cases={len(self)}, n_state={self.n_state}, n_action={self.n_action})"

    def to_npz_bytes(self) -> bytes:
        arrays = self.arrays()
        arrays["format"] = np.array(FORMAT)
        arrays["version"] = np.array(FORMAT_VERSION, dtype=np.int64)
        return storage.npz_bytes(arrays)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the case base to ``path`` (``.npz``, no pickle, atomic; same cases, same bytes)."""
        return storage.atomic_write_bytes(path, self.to_npz_bytes())

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        *,
        n_state: int | None = HELICOPTER_STATE_SIZE,
        n_action: int | None = HELICOPTER_ACTION_SIZE,
        **index_options,
    ) -> CaseBase:
        """Read a case base written by :meth:`save`; ``ValueError`` naming ``path`` if the file is
        not a case base or is damaged.

        By default the file must hold helicopter cases (12-D states, 4-D actions, the contract
        of every function that flies a case base); ``n_state`` / ``n_action`` expect other sizes,
        ``None`` accepts any.
        """
        path = Path(path)
        if n_state is not None:
            n_state = validation.integer(n_state, "n_state", 1)
        if n_action is not None:
            n_action = validation.integer(n_action, "n_action", 1)

        def bad(why: str) -> ValueError:
            return ValueError(f"{path} is not a valid case base: {why}")

        z = storage.load_npz(path, what="case base")
        if "format" not in z or "version" not in z:
            raise bad(f"it has no format tag (arrays: {sorted(z)})")
        if z["format"].shape != () or str(z["format"]) != FORMAT:
            raise bad(f"its format tag is {z['format']!r}, expected {FORMAT!r}")
        if z["version"].shape != () or int(z["version"]) != FORMAT_VERSION:
            raise bad(f"format version {z['version']!r}, this code reads {FORMAT_VERSION}")
        missing = [k for k in _ARRAYS + ("next_id",) if k not in z]
        if missing:
            raise bad(f"it lacks the arrays {missing}")
        states, actions = z["states"], z["actions"]
        values, last_used, ids = z["values"], z["last_used"], z["ids"]
        if states.ndim != 2 or states.dtype != np.float64 or states.shape[1] < 1:
            raise bad(f"states must be a 2-D float64 array, got {states.dtype} {states.shape}")
        n = states.shape[0]
        for name, arr, dtype, ndim in (
            ("actions", actions, np.float64, 2),
            ("values", values, np.float64, 1),
            ("last_used", last_used, np.int64, 1),
            ("ids", ids, np.int64, 1),
            ("next_id", z["next_id"], np.int64, 0),
        ):
            if arr.dtype != dtype or arr.ndim != ndim or (ndim and arr.shape[0] != n):
                raise bad(f"{name} has dtype {arr.dtype} and shape {arr.shape}, inconsistent")
        if actions.shape[1] < 1:
            raise bad("actions need at least one column")
        if n_state is not None and states.shape[1] != n_state:
            raise bad(f"states must be {n_state}-dimensional (n_state), got shape {states.shape}")
        if n_action is not None and actions.shape[1] != n_action:
            raise bad(
                f"actions must be {n_action}-dimensional (n_action), got shape {actions.shape}"
            )
        if not (np.all(np.isfinite(states)) and np.all(np.isfinite(actions))):
            raise bad("states and actions must be finite")
        if not np.all(np.isfinite(values)):
            raise bad("values must be finite")
        uses = z.get("uses")
        if uses is not None and (
            uses.dtype != np.int64 or uses.shape != (n,) or (n and uses.min() < 0)
        ):
            raise bad(f"uses (D18) must be {n} non-negative int64 counts, got {uses.dtype} "
                      f"{uses.shape}")  # fmt: skip
        next_id = int(z["next_id"])
        if next_id < 0 or (n and (ids[0] < 0 or np.any(np.diff(ids) <= 0) or ids[-1] >= next_id)):
            raise bad("ids must be non-negative, strictly increasing and below next_id")
        out = cls(
            states.shape[1],
            actions.shape[1],
            capacity=max(n, 1),
            track_uses=uses is not None,
            **index_options,
        )
        d = out._data
        d.states[:n] = states
        d.actions[:n] = actions
        d.values[:n] = values
        d.last_used[:n] = last_used
        d.ids[:n] = ids
        if uses is not None:
            d.uses[:n] = uses
        d.meta[M_LIVE] = n
        d.meta[M_HIGH] = n
        d.meta[M_NEXT_ID] = next_id
        rebuild_index(d)
        return out

    @classmethod
    def from_arrays(
        cls,
        states,
        actions,
        values=None,
        last_used=None,
        *,
        capacity: int | None = None,
        uses=None,
        **kw,
    ) -> CaseBase:
        """A case base holding the given cases with ids 0, 1, … in order (for tests and benches).

        ``states`` (n, d) and ``actions`` (n, m) finite, ``values`` (n,) finite (default 0),
        ``last_used`` (n,) integers (default 0); ``ValueError``/``TypeError`` naming the argument
        otherwise; ``uses`` given: it counts uses (D18), starting from these counts.
        """
        states = validation.array(states, "states", (None, None), what="one row per case")
        n = states.shape[0]
        actions = validation.array(actions, "actions", (n, None), what="one row per state")
        if states.shape[1] < 1 or actions.shape[1] < 1:
            raise ValueError(
                f"states and actions need at least one column, got {states.shape}, {actions.shape}"
            )
        values = (
            np.zeros(n)
            if values is None
            else validation.array(values, "values", (n,), what="one per state")
        )
        last_used = (
            np.zeros(n, dtype=np.int64)
            if last_used is None
            else validation.array(last_used, "last_used", (n,), dtype=np.int64)
        )
        if capacity is not None:
            capacity = validation.integer(capacity, "capacity", 0)
        if uses is not None:
            uses = validation.array(uses, "uses", (n,), dtype=np.int64)
        out = cls(
            states.shape[1],
            actions.shape[1],
            capacity=max(n, capacity or 1),
            track_uses=uses is not None,
            **kw,
        )
        d = out._data
        d.states[:n] = states
        d.actions[:n] = actions
        d.values[:n] = values
        d.last_used[:n] = last_used
        if uses is not None:
            d.uses[:n] = np.asarray(uses, dtype=np.int64)
        d.ids[:n] = np.arange(n)
        d.meta[M_LIVE] = n
        d.meta[M_HIGH] = n
        d.meta[M_NEXT_ID] = n
        rebuild_index(d)
        return out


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


def check_helicopter_case_base(
    case_base, name: str = "case_base", *, deep: bool = True
) -> CaseBase:
    """``case_base`` if it is a :class:`CaseBase` of helicopter cases, 12-D states and 4-D
    actions, whose arrays are consistent (:func:`check_data`, ``deep`` or not);
    ``TypeError``/``ValueError`` naming ``name`` otherwise. Every function that flies a case base
    calls it first (a function called once per episode, without ``deep``)."""
    if not isinstance(case_base, CaseBase):
        raise TypeError(f"{name} must be a CaseBase, got {type(case_base).__name__}")
    if (case_base.n_state, case_base.n_action) != (HELICOPTER_STATE_SIZE, HELICOPTER_ACTION_SIZE):
        raise ValueError(
            f"{name} must hold helicopter cases: {HELICOPTER_STATE_SIZE}-D states (the "
            f"observations) and {HELICOPTER_ACTION_SIZE}-D actions, got n_state="
            f"{case_base.n_state}, n_action={case_base.n_action}"
        )
    check_data(case_base.data, name, deep=deep)
    return case_base
