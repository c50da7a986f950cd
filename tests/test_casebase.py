"""The case base: exact Eq. 1 retrieval, stable identities, and faithful persistence."""

from __future__ import annotations

import math
import zipfile

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pisrl.algorithm import casebase as cbm
from pisrl.algorithm import casebase_cells as cells
from pisrl.algorithm import casebase_index as index
from pisrl.algorithm.casebase import CaseBase


def reference_nearest(states, ids, s):
    """Eq. 1 by brute force: (id, distance), ties to the smaller id.

    The squared differences are summed dimension by dimension in order (as a hand computation
    would), so the reference rounds exactly as any in-order evaluation of Eq. 1 does.
    """
    if len(ids) == 0:
        return -1, math.inf
    states = np.asarray(states, dtype=float)
    acc = np.zeros(len(states))
    for i, x in enumerate(np.asarray(s, dtype=float)):
        acc = acc + (states[:, i] - x) * (states[:, i] - x)
    best = acc.min()
    best_id = int(np.min(np.asarray(ids)[acc == best]))
    return best_id, math.sqrt(best)


# Small integer grids make exact ties common; wide floats exercise the tree's pruning.
def coordinates(dim):
    return st.one_of(
        st.lists(st.integers(-3, 3).map(float), min_size=dim, max_size=dim),
        st.lists(
            st.floats(-20, 20, allow_nan=False, allow_subnormal=False), min_size=dim, max_size=dim
        ),
    )


@st.composite
def case_bases_and_queries(draw):
    dim = draw(st.sampled_from([1, 2, 3, 12]))
    n = draw(st.integers(0, 120))
    points = draw(st.lists(coordinates(dim), min_size=n, max_size=n))
    deletions = draw(st.lists(st.integers(0, max(n - 1, 0)), max_size=n // 2))
    queries = draw(st.lists(coordinates(dim), min_size=1, max_size=8))
    leaf = draw(st.sampled_from([1, 2, 5, 12]))
    min_buffer = draw(st.sampled_from([1, 4, 64]))
    return dim, points, deletions, queries, leaf, min_buffer


def build(dim, points, deletions, leaf, min_buffer):
    base = CaseBase(dim, 2, capacity=4, leaf_size=leaf, min_buffer=min_buffer, buffer_ratio=4)
    ids = [base.add(p, [0.0, 0.0], episode=0) for p in points]
    for k in deletions:
        if ids[k] in base:
            base.delete(ids[k])
    return base


@settings(max_examples=max(100, settings.default.max_examples), deadline=None)
@given(case_bases_and_queries())
def test_nearest_is_the_brute_force_of_eq1(example):
    dim, points, deletions, queries, leaf, min_buffer = example
    base = build(dim, points, deletions, leaf, min_buffer)
    for q in queries:
        got = base.nearest(q)
        want_id, want_d = reference_nearest(base.states, base.ids, q)
        assert got.id == want_id
        assert got.distance == want_d
        if got.id >= 0:
            assert base.data.ids[got.slot] == got.id
        slot, dist = cbm.brute_force_nearest(base.data, np.asarray(q, dtype=float))
        assert (slot, dist) == (got.slot, got.distance) or (slot == -1 and got.slot == -1)


@settings(max_examples=max(100, settings.default.max_examples), deadline=None)
@given(case_bases_and_queries(), st.floats(0.0, 30.0, allow_nan=False))
def test_the_safety_test_is_nearest_then_distance_below_theta(example, theta):
    dim, points, deletions, queries, leaf, min_buffer = example
    base = build(dim, points, deletions, leaf, min_buffer)
    for q in queries:
        full = base.nearest(q)
        within = base.nearest_within(q, theta)
        if full.id >= 0 and full.distance < theta:
            assert within == full
        else:
            assert within.id == -1 and within.distance == math.inf


@settings(max_examples=max(100, settings.default.max_examples), deadline=None)
@given(
    case_bases_and_queries(),
    st.floats(0.01, 30.0, allow_nan=False),
    st.sampled_from(cells.ALPHAS),
    st.floats(0.0, 1.0, allow_nan=False),
)
def test_the_cell_lists_answer_as_the_brute_force(example, theta, alpha, jitter):
    """The θ-cell lists (a read-only index) give the brute force's answers: the nearest case
    within θ or any smaller bound, and the nearest case at all, ties by id, the same distance."""
    dim, points, deletions, queries, leaf, min_buffer = example
    base = build(dim, points, deletions, leaf, min_buffer)
    fast = base.data._replace(**cells.build(base.data, theta, alpha))
    # Queries at and near the cases, where the lists decide, and the drawn ones.
    near = [np.asarray(p, dtype=float) + jitter * theta * np.sign(np.sin(np.arange(dim) + k))
            for k, p in enumerate(points[:6])]  # fmt: skip
    for q in [np.asarray(q, dtype=float) for q in queries] + near:
        want_id, want_d = reference_nearest(base.states, base.ids, q)
        slot, dist = cbm.nearest(fast, q)
        assert (base.data.ids[slot] if slot >= 0 else -1, dist) == (want_id, want_d)
        for bound in (theta, theta / 3):
            slot, dist = cbm.nearest_within(fast, q, bound)
            if want_id >= 0 and want_d < bound:
                assert (base.data.ids[slot], dist) == (want_id, want_d)
            else:
                assert (slot, dist) == (-1, math.inf)


def test_the_cell_lists_give_way_to_the_tree_once_the_cases_change():
    rng = np.random.default_rng(4)
    base = CaseBase.from_arrays(rng.normal(size=(400, 12)) * 0.2, np.zeros((400, 4)))
    base.reserve(10)
    fast = base.fast_data(0.3)
    assert cells.usable(fast, 0.09) and not cells.usable(fast, 0.1)  # θ = 0.3 and below
    q = rng.normal(size=12) * 0.2
    cbm.add_case(fast, q, np.zeros(4), 0.0, 0)  # a kernel adds a case: the lists no longer hold
    assert not cells.usable(fast, 0.09)
    assert cbm.nearest_within(fast, q, 0.3)[1] == 0.0
    assert base.fast_data(0.3) is not fast and cells.usable(base.fast_data(0.3), 0.09)
    assert base.copy()._cells is None


@numba.njit
def _append_all(data, points, deletions):
    for k in range(points.shape[0]):
        cbm.append_case(data, points[k], np.zeros(2), 0.0, 0)
    for slot in deletions:
        if data.ids[slot] >= 0:
            cbm.delete_slot(data, slot)


@settings(max_examples=max(50, settings.default.max_examples // 2), deadline=None)
@given(case_bases_and_queries())
def test_a_batch_appended_without_index_upkeep_is_searched_exactly(example):
    """Fig. 6 (d)'s path: additions and deletions with no rebuild check (any number of changes
    since the last build), then one settle; the answers equal the brute force before and after
    it."""
    dim, points, deletions, queries, leaf, min_buffer = example
    start = len(points) // 3
    base = build(dim, points[:start], [], leaf, min_buffer)
    rest = np.array(points[start:], dtype=float).reshape(-1, dim)
    base.reserve(len(rest))
    _append_all(base.data, rest, np.array(deletions, dtype=np.int64))
    for settle in (False, True):
        if settle:
            cbm.settle_index(base.data)
            assert not index.stale(base.data)
        for q in queries:
            got = base.nearest(q)
            want_id, want_d = reference_nearest(base.states, base.ids, q)
            assert (got.id, got.distance) == (want_id, want_d)


def test_the_empty_case_base_has_no_nearest_case():
    base = CaseBase()
    assert len(base) == 0
    assert base.nearest(np.zeros(12)) == (-1, -1, math.inf)
    assert base.nearest_within(np.zeros(12), 1.0).id == -1


def test_ids_are_monotonic_and_never_reused_while_slots_are():
    base = CaseBase(2, 1, capacity=2)
    a = base.add([0, 0], [1])
    b = base.add([1, 0], [2])
    slot_a = base.slot_of(a)
    base.delete(a)
    c = base.add([5, 5], [3])
    assert (a, b, c) == (0, 1, 2)
    assert base.slot_of(c) == slot_a  # the slot is reused …
    assert not cbm.is_live(base.data, slot_a, a)  # … so identity is the pair (slot, id)
    assert cbm.is_live(base.data, slot_a, c)
    assert list(base.ids) == [1, 2]
    assert a not in base and c in base


def test_properties_are_the_live_cases_ordered_by_id():
    base = CaseBase(2, 1, capacity=8)
    for k in range(5):
        base.add([k, -k], [10 * k], value=float(k), episode=k)
    base.delete(1)
    base.delete(3)
    base.add([9, 9], [90], value=9.0, episode=7)  # reuses a freed slot, gets id 5
    np.testing.assert_array_equal(base.ids, [0, 2, 4, 5])
    np.testing.assert_array_equal(base.states, [[0, 0], [2, -2], [4, -4], [9, 9]])
    np.testing.assert_array_equal(base.actions[:, 0], [0, 20, 40, 90])
    np.testing.assert_array_equal(base.values, [0, 2, 4, 9])
    np.testing.assert_array_equal(base.last_used, [0, 2, 4, 7])


def test_replace_keeps_the_state_and_the_id_and_marks_the_case_used():
    base = CaseBase(2, 2, capacity=4)
    cid = base.add([1, 2], [0.1, 0.2], value=-5.0, episode=0)
    base.replace(cid, [0.3, 0.4], value=-1.0, episode=3)
    assert base.ids.tolist() == [cid]
    np.testing.assert_array_equal(base.states, [[1, 2]])
    np.testing.assert_array_equal(base.actions, [[0.3, 0.4]])
    assert base.values.tolist() == [-1.0] and base.last_used.tolist() == [3]
    assert base.nearest([1, 2]).id == cid


def test_reserve_keeps_every_slot_and_id():
    rng = np.random.default_rng(3)
    base = CaseBase(3, 1, capacity=4)
    for _ in range(20):
        base.add(rng.normal(size=3), [0.0])
    for cid in (2, 5, 11):
        base.delete(cid)
    before = {int(c): base.slot_of(int(c)) for c in base.ids}
    old_data = base.data
    base.reserve(1000)
    assert base.capacity >= len(base) + 1000
    assert base.data is not old_data
    assert {int(c): base.slot_of(int(c)) for c in base.ids} == before
    q = rng.normal(size=3)
    assert base.nearest(q).id == reference_nearest(base.states, base.ids, q)[0]


def test_a_full_case_base_refuses_to_add_inside_a_kernel():
    base = CaseBase(1, 1, capacity=1)
    cbm.add_case(base.data, np.zeros(1), np.zeros(1), 0.0, 0)
    with pytest.raises(ValueError, match="reserve"):
        cbm.add_case(base.data, np.ones(1), np.zeros(1), 0.0, 0)


@numba.njit
def _kernel_adds_and_queries(data, points):
    """A compiled loop in the style of Fig. 3: query, then add when far."""
    found = np.empty(points.shape[0], dtype=np.int64)
    a = np.zeros(1)
    for k in range(points.shape[0]):
        slot, dist = cbm.nearest_within(data, points[k], 0.5)
        if slot < 0:
            slot = cbm.add_case(data, points[k], a, 0.0, k)
        else:
            cbm.mark_used(data, slot, k)
        found[k] = cbm.case_id(data, slot)
    return found


def test_compiled_kernels_can_query_and_add_online():
    rng = np.random.default_rng(0)
    points = np.cumsum(rng.normal(scale=0.3, size=(3000, 4)), axis=0)
    base = CaseBase(4, 1, capacity=8, min_buffer=16, buffer_ratio=8)
    base.reserve(len(points))
    found = _kernel_adds_and_queries(base.data, points)
    assert len(base) == len(set(found.tolist()))
    assert base.data.tree_meta[index.T_REBUILDS] > 1  # the changes added up to rebuilds
    # Each step's case is the nearest within θ at that step, or the one it created.
    check = CaseBase(4, 1, capacity=8)
    for k, p in enumerate(points):
        hit = check.nearest_within(p, 0.5)
        cid = hit.id if hit.id >= 0 else check.add(p, [0.0], episode=k)
        assert cid == found[k]


def check_tree(base: CaseBase) -> None:
    """The tree's invariants: every live case in exactly one leaf entry, where ``slot_leaf`` /
    ``slot_pos`` say; each node's head box holds every case below it; children after parents."""
    d = base.data
    n_nodes, n_leaves = int(d.tree_meta[index.T_NODES]), int(d.tree_meta[index.T_LEAVES])
    entries = []
    for leaf in range(n_leaves):
        for j in range(d.leaf_count[leaf]):
            slot = d.tree_slot[leaf, j]
            assert d.ids[slot] == d.tree_id[leaf, j] >= 0
            assert (d.slot_leaf[slot], d.slot_pos[slot]) == (leaf, j)
            np.testing.assert_array_equal(d.tree_points[leaf, :, j], d.states[slot])
            entries.append(int(slot))
    assert sorted(entries) == sorted(base.slots.tolist())
    head = d.node_box.shape[1] // 2

    def below(node):
        left = d.node_left[node]
        if left < 0:
            leaf = -1 - left
            return d.tree_points[leaf, :head, : d.leaf_count[leaf]].T
        assert left > node and left + 1 < n_nodes
        return np.concatenate([below(left), below(left + 1)])

    for node in range(n_nodes):
        pts = below(node)
        lo, hi = d.node_box[node, :head], d.node_box[node, head:]
        assert np.all(pts >= lo) and np.all(pts <= hi)
    cbm.check_data(d)


def test_the_kd_tree_boxes_hold_their_cases():
    rng = np.random.default_rng(1)
    base = CaseBase.from_arrays(rng.normal(size=(5000, 12)), np.zeros((5000, 4)), leaf_size=7)
    d = base.data
    check_tree(base)
    assert np.all(d.leaf_count[: d.tree_meta[index.T_LEAVES]] <= 7)  # a build fills to 7
    assert d.tree_meta[index.T_N] == 5000
    # Insertions split full leaves, deletions leave holes: the invariants hold throughout.
    base.reserve(3000)
    for k in range(3000):
        base.add(rng.normal(size=12) * 0.5, np.zeros(4))
        if k % 3 == 0:
            base.delete(int(rng.choice(base.ids)))
        if k % 500 == 0:
            check_tree(base)
    check_tree(base)
    q = rng.normal(size=12)
    assert base.nearest(q).id == reference_nearest(base.states, base.ids, q)[0]


# --------------------------------------------------------------------------------------------
# equality, copies and files
# --------------------------------------------------------------------------------------------
def random_case_base(seed, n=300):
    rng = np.random.default_rng(seed)
    base = CaseBase(capacity=16)
    for k in range(n):
        base.add(rng.normal(size=12), rng.uniform(-1, 1, 4), rng.normal(), episode=k // 50)
        if k % 7 == 3:
            base.delete(int(rng.choice(base.ids)))
    return base


def test_same_seed_same_case_base_bytes_included(tmp_path):
    a, b = random_case_base(5), random_case_base(5)
    assert a == b and a.digest() == b.digest()
    a.save(tmp_path / "a.npz")
    b.save(tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    assert random_case_base(6) != a


def test_save_and_load_round_trip_exactly(tmp_path):
    base = random_case_base(7)
    path = base.save(tmp_path / "cb.npz")
    back = CaseBase.load(path)
    assert back == base
    for name in ("states", "actions", "values", "last_used", "ids"):
        np.testing.assert_array_equal(getattr(back, name), getattr(base, name))
    assert back.next_id == base.next_id
    assert back.add(np.zeros(12), np.zeros(4)) == base.add(np.zeros(12), np.zeros(4))
    q = np.random.default_rng(0).normal(size=12)
    assert back.nearest(q).id == base.nearest(q).id


def test_copies_are_independent():
    base = random_case_base(8, n=50)
    twin = base.copy()
    assert twin == base
    twin.add(np.ones(12), np.zeros(4))
    assert twin != base and len(twin) == len(base) + 1


def test_a_file_that_is_not_a_case_base_is_refused_with_its_name(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not a zip file")
    with pytest.raises(ValueError, match="junk.npz"):
        CaseBase.load(junk)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.arange(3))
    with pytest.raises(ValueError, match="other.npz"):
        CaseBase.load(other)
    wrong_tag = tmp_path / "tag.npz"
    arrays = dict(random_case_base(1, n=5).arrays(), format=np.array("something"))
    np.savez(wrong_tag, **arrays, version=np.array(1))
    with pytest.raises(ValueError, match="tag.npz.*format tag"):
        CaseBase.load(wrong_tag)


def test_a_damaged_case_base_file_is_refused_with_its_name(tmp_path):
    path = random_case_base(2).save(tmp_path / "cb.npz")
    data = path.read_bytes()
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated.npz"):
        CaseBase.load(truncated)
    # Consistent zip, inconsistent content: ids out of order.
    arrays = random_case_base(2, n=10).arrays()
    arrays["ids"] = arrays["ids"][::-1].copy()
    bad = tmp_path / "bad_ids.npz"
    np.savez(bad, **arrays, format=np.array(cbm.FORMAT), version=np.array(cbm.FORMAT_VERSION))
    with pytest.raises(ValueError, match="bad_ids.npz.*ids"):
        CaseBase.load(bad)
    # A stored member replaced by garbage bytes (the zip's CRC then fails).
    garbled = tmp_path / "garbled.npz"
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(garbled, "w") as zout:
        for info in zin.infolist():
            raw = zin.read(info)
            zout.writestr(info, raw[:20] + b"\xff" * (len(raw) - 20))
    with pytest.raises(ValueError, match="garbled.npz"):
        CaseBase.load(garbled)


def test_invalid_input_is_refused():
    base = CaseBase(3, 1)
    with pytest.raises(ValueError, match="state"):
        base.add([0, 0], [0])
    with pytest.raises(ValueError, match="finite"):
        base.add([0, np.nan, 0], [0])
    with pytest.raises(KeyError):
        base.delete(42)
