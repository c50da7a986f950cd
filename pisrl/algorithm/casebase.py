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

The storage and its compiled operations are in :mod:`pisrl.algorithm.casebase_data`, whose
every public name this module re-exports; this module holds the Python wrapper
:class:`CaseBase` and the check of a helicopter case base.

Imports: numpy, :mod:`pisrl.storage`, :mod:`pisrl.validation` and the case base's own
modules (casebase_data, casebase_index, casebase_cells).
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from pisrl import storage, validation
from pisrl.algorithm import casebase_cells as cells
from pisrl.algorithm import casebase_index as index
from pisrl.algorithm.casebase_data import DEFAULT_BUFFER_RATIO as DEFAULT_BUFFER_RATIO
from pisrl.algorithm.casebase_data import DEFAULT_LEAF_SIZE as DEFAULT_LEAF_SIZE
from pisrl.algorithm.casebase_data import DEFAULT_MIN_BUFFER as DEFAULT_MIN_BUFFER
from pisrl.algorithm.casebase_data import FORMAT as FORMAT
from pisrl.algorithm.casebase_data import FORMAT_VERSION as FORMAT_VERSION
from pisrl.algorithm.casebase_data import HELICOPTER_ACTION_SIZE as HELICOPTER_ACTION_SIZE
from pisrl.algorithm.casebase_data import HELICOPTER_STATE_SIZE as HELICOPTER_STATE_SIZE
from pisrl.algorithm.casebase_data import M_FREE as M_FREE
from pisrl.algorithm.casebase_data import M_HIGH as M_HIGH
from pisrl.algorithm.casebase_data import M_LIVE as M_LIVE
from pisrl.algorithm.casebase_data import M_LRU_HEAD as M_LRU_HEAD
from pisrl.algorithm.casebase_data import M_LRU_KEY as M_LRU_KEY
from pisrl.algorithm.casebase_data import M_LRU_N as M_LRU_N
from pisrl.algorithm.casebase_data import M_NEXT_ID as M_NEXT_ID
from pisrl.algorithm.casebase_data import M_USED_LB as M_USED_LB
from pisrl.algorithm.casebase_data import N_META as N_META
from pisrl.algorithm.casebase_data import CaseBaseData as CaseBaseData
from pisrl.algorithm.casebase_data import add_case as add_case
from pisrl.algorithm.casebase_data import allocate as allocate
from pisrl.algorithm.casebase_data import append_case as append_case
from pisrl.algorithm.casebase_data import brute_force_nearest as brute_force_nearest
from pisrl.algorithm.casebase_data import case_count as case_count
from pisrl.algorithm.casebase_data import case_id as case_id
from pisrl.algorithm.casebase_data import check_data as check_data
from pisrl.algorithm.casebase_data import delete_slot as delete_slot
from pisrl.algorithm.casebase_data import free_capacity as free_capacity
from pisrl.algorithm.casebase_data import is_live as is_live
from pisrl.algorithm.casebase_data import least_recently_used as least_recently_used
from pisrl.algorithm.casebase_data import mark_used as mark_used
from pisrl.algorithm.casebase_data import nearest as nearest
from pisrl.algorithm.casebase_data import nearest_within as nearest_within
from pisrl.algorithm.casebase_data import rebuild_index as rebuild_index
from pisrl.algorithm.casebase_data import refresh_index as refresh_index
from pisrl.algorithm.casebase_data import replace_case as replace_case
from pisrl.algorithm.casebase_data import settle_index as settle_index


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
        tree = (
            validation.integer(leaf_size, "leaf_size", 1),
            validation.integer(min_buffer, "min_buffer", 1),
            validation.integer(buffer_ratio, "buffer_ratio", 1),
        )
        self._data = allocate(capacity, n_state, n_action, tree, bool(track_uses))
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
        shape = (int(tree[index.T_LEAF]), int(tree[index.T_MIN_CHANGES]), int(tree[index.T_RATIO]))
        new = allocate(new_cap, self.n_state, self.n_action, shape, self.track_uses)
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
        return cls._filled(
            states, actions, values, last_used, ids, next_id, uses, max(n, 1), index_options
        )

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
        return cls._filled(
            states, actions, values, last_used, np.arange(n), n, uses, max(n, capacity or 1), kw
        )

    @classmethod
    def _filled(
        cls, states, actions, values, last_used, ids, next_id, uses, capacity, options
    ) -> CaseBase:
        """A case base of the checked arrays' n cases in slots 0 … n − 1, its index built."""
        n = states.shape[0]
        out = cls(
            states.shape[1],
            actions.shape[1],
            capacity=capacity,
            track_uses=uses is not None,
            **options,
        )
        d = out._data
        d.states[:n] = states
        d.actions[:n] = actions
        d.values[:n] = values
        d.last_used[:n] = last_used
        d.ids[:n] = ids
        if uses is not None:
            d.uses[:n] = np.asarray(uses, dtype=np.int64)
        d.meta[M_LIVE] = n
        d.meta[M_HIGH] = n
        d.meta[M_NEXT_ID] = next_id
        rebuild_index(d)
        return out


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
