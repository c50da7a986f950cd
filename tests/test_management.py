"""Fig. 4 with D1: the case base never exceeds μ, and only stale cases go unless the cap acts."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    Bundle,
    RuleBasedStateMachine,
    consumes,
    initialize,
    invariant,
    precondition,
    rule,
)

from pisrl.algorithm.casebase import CaseBase
from pisrl.algorithm.fig4_management import Management, manage_case_base


def reference_management(cases: dict, episode: int, mu: int, phi: int, hard_cap: bool) -> set:
    """Fig. 4 + D1 on a model {id: last_used}; returns the ids that survive."""
    if len(cases) <= mu:  # Fig. 4 (2)
        return set(cases)
    kept = {cid for cid, used in cases.items() if episode - used <= phi}  # Fig. 4 (3)-(4)
    if hard_cap and len(kept) > mu:  # D1: least recently used first, ties oldest (smallest id)
        order = sorted(kept, key=lambda cid: (cases[cid], cid))
        kept = set(order[len(kept) - mu :])
    return kept


def make(last_used) -> CaseBase:
    base = CaseBase(2, 1, capacity=4)
    for k, used in enumerate(last_used):
        base.add([k, 0.0], [0.0], episode=int(used))
    return base


def test_nothing_is_deleted_while_the_case_base_is_within_mu():
    base = make([0, 0, 0, 0])
    assert manage_case_base(base, 1000, Management(mu=4, phi=0)) == 0
    assert len(base) == 4


def test_above_mu_every_case_unused_for_more_than_phi_episodes_goes():
    base = make([0, 5, 6, 9, 10, 10])
    deleted = manage_case_base(base, 10, Management(mu=5, phi=4, hard_cap=False))
    assert deleted == 2
    assert base.ids.tolist() == [2, 3, 4, 5]  # t = 10 and 5 deleted; t = 4 kept (not > φ)


def test_the_literal_listing_does_not_bound_the_size():
    base = make([10] * 8)
    assert manage_case_base(base, 10, Management(mu=3, phi=2, hard_cap=False)) == 0
    assert len(base) == 8


def test_the_hard_cap_deletes_least_recently_used_then_oldest_first():
    base = make([7, 9, 8, 9, 9, 7])
    manage_case_base(base, 9, Management(mu=3, phi=5))
    # Nothing is stale (t ≤ 2 ≤ φ); cap: drop used-in-7 (ids 0, 5), then used-in-8 (id 2).
    assert base.ids.tolist() == [1, 3, 4]
    base = make([4, 4, 4, 4])
    manage_case_base(base, 4, Management(mu=3, phi=5))
    assert base.ids.tolist() == [1, 2, 3]  # one over μ: the oldest of the tied cases goes


@settings(max_examples=max(100, settings.default.max_examples), deadline=None)
@given(
    st.lists(st.integers(0, 12), max_size=40),
    st.integers(0, 15),
    st.integers(0, 45),
    st.integers(0, 6),
    st.booleans(),
    st.lists(st.integers(0, 39), max_size=10),
)
def test_management_is_fig4_with_d1(last_used, episode, mu, phi, hard_cap, deletions):
    base = make(last_used)
    for k in deletions:  # holes in the slots
        if k in base:
            base.delete(k)
    model = dict(zip(base.ids.tolist(), base.last_used.tolist(), strict=True))
    episode = max(episode, max(model.values(), default=0))
    manage_case_base(base, episode, Management(mu=mu, phi=phi, hard_cap=hard_cap))
    assert set(base.ids.tolist()) == reference_management(model, episode, mu, phi, hard_cap)
    if hard_cap:
        assert len(base) <= max(mu, 0)


def test_management_parameters_are_checked():
    with pytest.raises(ValueError, match="mu"):
        Management(mu=-1, phi=3)
    with pytest.raises(ValueError, match="phi"):
        Management(mu=10, phi=1.5)


# --------------------------------------------------------------------------------------------
# The stateful test: random adds, replacements, deletions, uses and management calls
# --------------------------------------------------------------------------------------------
DIM = 3
coordinate = st.one_of(st.integers(-4, 4).map(float), st.floats(-10, 10, allow_subnormal=False))
state_vectors = st.lists(coordinate, min_size=DIM, max_size=DIM)


def brute_force(model: dict, s) -> tuple[int, float]:
    best, best_id = math.inf, -1
    for cid in sorted(model):
        acc = 0.0
        for x, y in zip(model[cid]["state"], s, strict=True):
            acc += (x - y) * (x - y)  # a product, not ** (pow need not round like x·x)
        if acc < best:
            best, best_id = acc, cid
    return best_id, math.sqrt(best)


class CaseBaseMachine(RuleBasedStateMachine):
    """The case base against a plain dict model of it."""

    cases = Bundle("cases")

    def __init__(self):
        super().__init__()
        self.model: dict[int, dict] = {}
        self.episode = 0
        self.next_id = 0

    @initialize(
        mu=st.integers(1, 25),
        phi=st.integers(0, 4),
        leaf=st.sampled_from([1, 3, 8]),
        min_buffer=st.sampled_from([1, 2, 16]),
    )
    def setup(self, mu, phi, leaf, min_buffer):
        self.management = Management(mu=mu, phi=phi)
        self.base = CaseBase(
            DIM, 2, capacity=2, leaf_size=leaf, min_buffer=min_buffer, buffer_ratio=2
        )

    @rule(target=cases, s=state_vectors, a=st.floats(-1, 1), v=st.floats(-100, 0))
    def add(self, s, a, v):
        cid = self.base.add(s, [a, -a], value=v, episode=self.episode)
        assert cid == self.next_id  # ids are monotonic and never reused
        self.next_id += 1
        self.model[cid] = {"state": s, "action": [a, -a], "value": v, "used": self.episode}
        return cid

    @rule(cid=cases, a=st.floats(-1, 1), v=st.floats(-100, 0))
    def replace(self, cid, a, v):
        if cid in self.model:
            self.base.replace(cid, [a, a], value=v, episode=self.episode)
            self.model[cid].update(action=[a, a], value=v, used=self.episode)

    @rule(cid=consumes(cases))
    def delete(self, cid):
        if cid in self.model:
            self.base.delete(cid)
            del self.model[cid]

    @rule(s=state_vectors)
    def use_nearest(self, s):
        """A step of Fig. 3: the nearest case is used (D2)."""
        hit = self.base.nearest(s)
        if hit.id >= 0:
            self.base.mark_used(hit.id, self.episode)
            self.model[hit.id]["used"] = self.episode

    @rule(steps=st.integers(1, 3))
    def next_episode(self, steps):
        self.episode += steps

    @rule()
    def manage(self):
        before = {cid: c["used"] for cid, c in self.model.items()}
        m = self.management
        manage_case_base(self.base, self.episode, m)
        survivors = set(self.base.ids.tolist())
        assert survivors == reference_management(before, self.episode, m.mu, m.phi, m.hard_cap)
        # Its size never exceeds μ after the management routine.
        assert len(self.base) <= m.mu
        # Only cases unused for more than φ episodes go, unless the cap had to act.
        stale = {cid for cid, used in before.items() if self.episode - used > m.phi}
        gone = set(before) - survivors
        if len(before) - len(stale) <= m.mu:
            assert gone <= stale
        else:  # the cap acted: every stale case went, then the least recently used
            fresh_gone = gone - stale
            fresh_kept = survivors
            assert stale <= gone
            if fresh_gone and fresh_kept:
                assert max((before[c], c) for c in fresh_gone) < min(
                    (before[c], c) for c in fresh_kept
                )
        for cid in gone:
            del self.model[cid]

    @precondition(lambda self: len(self.model) > 0)
    @rule()
    def save_and_load(self):
        with tempfile.TemporaryDirectory() as tmp:
            path = self.base.save(Path(tmp) / "cb.npz")
            back = CaseBase.load(path, n_state=DIM, n_action=2)
            assert back == self.base
            assert back.digest() == self.base.digest()
            assert back.next_id == self.base.next_id
        self.base = back  # continue on the reloaded copy (slots repacked, ids kept)

    @invariant()
    def matches_the_model(self):
        if not hasattr(self, "base"):
            return
        assert len(self.base) == len(self.model)
        ids = sorted(self.model)
        assert self.base.ids.tolist() == ids
        np.testing.assert_array_equal(
            self.base.states, np.array([self.model[c]["state"] for c in ids]).reshape(-1, DIM)
        )
        assert self.base.last_used.tolist() == [self.model[c]["used"] for c in ids]
        assert self.base.values.tolist() == [self.model[c]["value"] for c in ids]

    @invariant()
    def nearest_is_brute_force(self):
        if not hasattr(self, "base"):
            return
        for q in ([0.0] * DIM, [1.0, -2.0, 3.0], [9.5, 9.5, -9.5]):
            hit = self.base.nearest(q)
            assert (hit.id, hit.distance) == brute_force(self.model, q)


CaseBaseMachine.TestCase.settings = settings(
    max_examples=max(50, settings.default.max_examples), stateful_step_count=40, deadline=None
)
TestCaseBaseMachine = CaseBaseMachine.TestCase


def test_the_lru_order_survives_uses_out_of_order_and_late_additions():
    """The cap's order is (last_used, id) whatever the history of marks: earlier episodes
    marked after later ones, additions with old episodes, and cases used again after queueing."""
    base = make([3, 3, 3, 5, 5])
    manage_case_base(base, 5, Management(mu=4, phi=10))  # queues ids 0-2, deletes id 0
    assert base.ids.tolist() == [1, 2, 3, 4]
    base.mark_used(1, 6)  # a queued case used again: no longer least recently used
    manage_case_base(base, 6, Management(mu=3, phi=10))
    assert base.ids.tolist() == [1, 3, 4]  # id 2 (used in 3) went, not id 1
    base.mark_used(4, 1)  # an earlier episode: id 4 is now the least recently used
    manage_case_base(base, 6, Management(mu=2, phi=10))
    assert base.ids.tolist() == [1, 3]
    base.add([9.0, 9.0], [0.0], episode=0)  # a late addition with an old episode (id 5)
    manage_case_base(base, 6, Management(mu=2, phi=10))
    assert base.ids.tolist() == [1, 3]
