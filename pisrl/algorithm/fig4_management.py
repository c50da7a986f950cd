"""Fig. 4 — case-base management: deletion of stored cases.

The paper's listing::

    1. Given the set of instances CB
    2. if ‖CB‖ ≤ caseBaseMaxSize return
    3. for all cⁱ ∈ CB
         compute t(cⁱ), telling how many episodes ago cⁱ has been visited
    4. delete instances with t(c) > φ

Here caseBaseMaxSize is μ, and t(c) = episode − last_used(c), with "used" as D2 defines it (the
case was the nearest case within θ at some step, or was created or replaced, in that episode).

* **The figure, not the prose.** The prose calls this "remove the least frequently used elements";
  the figure counts *episodes since visited*. We follow the figure: Fig. 4 reads no use counter
  (the journal version's least-frequently-used removal is the option D19 below).
* **D1, the hard cap.** The listing alone does not bound ‖CB‖ (when every case was used within the
  last φ episodes, step 4 deletes nothing). With ``hard_cap=True`` (the default), if ‖CB‖ is still
  above μ after step 4, the least recently used cases are deleted (ties: the oldest, i.e. the
  smallest id, first) until ‖CB‖ = μ. ``hard_cap=False`` is the literal listing.

:func:`manage` is compiled and works on :class:`~pisrl.algorithm.casebase.CaseBaseData`, so that
the kernels of Fig. 3 and Fig. 6 call it after every addition; :func:`manage_case_base` wraps it
for Python.

**The journal version** (an option; Fig. 4 with φ stays the default). The journal version of
PI-SRL replaces Fig. 4 by a size bound η and least-frequently-used removal, with no φ. Two
decisions make it precise:

* **D18, frequency of use.** The frequency of use of a case is the number of distinct episodes
  in which it was used in the D2 sense (it was the nearest case within θ at some step, or it was
  created or replaced in that episode); its creation counts as its first use. Episodes, not
  steps: the steps a case acts on measure how long the helicopter lingers near its state (a
  case at the hover point acts for thousands of steps of one quiet episode), not how often the
  policy needs it; an episode count is also Fig. 4's and D2's unit, so the two routines read
  the same events. The counter is kept by :mod:`pisrl.algorithm.casebase` only when a case
  base has :attr:`~pisrl.algorithm.casebase.CaseBase.track_uses` on (the LFU option switches it
  on), so a run without the option saves the same case-base file as before.
* **D19, least-frequently-used removal down to η.** When ‖CB‖ > η, the ‖CB‖ − η cases with the
  smallest (frequency of use, id) are deleted: the least used first, among equally used cases
  the older (smaller id) first, as D1 breaks its ties. So a new case (one use) survives while
  any older case has gone unused since its creation. The routine runs where the journal's
  listings call it: in step 1 once per episode, after the episode (Fig. 3's in-loop routine then
  does nothing, so ‖CB‖ may exceed η by up to one episode's additions until the episode ends),
  in step 2 after each addition of Fig. 6 (d). ``management="lfu"`` with ``eta`` in the step-1
  and step-2 configurations selects it; μ, φ and D1 are then unused.

:func:`manage_lfu` is the compiled routine; :func:`manage_lfu_case_base` wraps it for Python.

Imports: the case base's compiled helpers (:mod:`pisrl.algorithm.casebase`) only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from pisrl.algorithm.casebase import (
    M_HIGH,
    M_LIVE,
    M_USED_LB,
    CaseBase,
    delete_slot,
    least_recently_used,
    refresh_index,
)

_I64_MAX = np.iinfo(np.int64).max

#: The management routines a configuration names: Fig. 4 (the conference listing, the default)
#: or D19 (the journal's least-frequently-used removal down to η).
MANAGEMENTS = ("fig4", "lfu")
#: μ for Fig. 3's in-loop routine when D19 manages the case base after the episode instead.
NO_LIMIT = int(_I64_MAX)


@dataclass(frozen=True)
class Management:
    """Parameters of Fig. 4."""

    mu: int
    """μ, the maximum size of the case base (caseBaseMaxSize)."""
    phi: int
    """φ, delete a case not used for more than φ episodes (once ‖CB‖ > μ)."""
    hard_cap: bool = True
    """D1: if still above μ, delete least recently used cases (ties: oldest first) down to μ."""

    def __post_init__(self):
        for name in ("mu", "phi"):
            x = getattr(self, name)
            if isinstance(x, bool) or not isinstance(x, int | np.integer) or x < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {x!r}")


@numba.njit(cache=True)
def manage(data, episode, mu, phi, hard_cap):
    """Fig. 4 on the case base ``data`` in ``episode``; returns the number of cases deleted.

    ``mu`` (μ) is the maximum size, ``phi`` (φ) the number of episodes a case may go unused,
    ``hard_cap`` switches on D1 (module docstring). The result depends on the cases' ids and
    last-used episodes only, never on their slots.
    """
    deleted = delete_unused(data, episode, mu, phi, hard_cap)
    refresh_index(data)
    return deleted


@numba.njit(cache=True)
def delete_unused(data, episode, mu, phi, hard_cap):
    """:func:`manage` without the index upkeep (the deleted cases stay as tombstones): for a batch
    of additions with no query in between, followed by
    :func:`~pisrl.algorithm.casebase.settle_index`. The same deletions as :func:`manage`."""
    meta = data.meta
    # Fig. 4 (2): if ‖CB‖ ≤ μ return
    if meta[M_LIVE] <= mu:
        return 0
    deleted = 0
    ids = data.ids
    last_used = data.last_used
    # Fig. 4 (3)-(4): t(c) = episode − last_used(c); delete the cases with t(c) > φ, i.e. with
    # last_used(c) < episode − φ. (Skipped when a lower bound of every last_used shows none.)
    oldest_allowed = episode - phi
    if meta[M_USED_LB] < oldest_allowed:
        smallest = _I64_MAX
        for slot in range(meta[M_HIGH]):
            if ids[slot] < 0:
                continue
            if last_used[slot] < oldest_allowed:
                delete_slot(data, slot)
                deleted += 1
            elif last_used[slot] < smallest:
                smallest = last_used[slot]
        meta[M_USED_LB] = smallest
    # D1: the hard cap, least recently used first, ties oldest (smallest id) first
    if hard_cap:
        while meta[M_LIVE] > mu:
            delete_slot(data, least_recently_used(data))
            deleted += 1
    return deleted


def manage_case_base(case_base: CaseBase, episode: int, management: Management) -> int:
    """Fig. 4 on a :class:`~pisrl.algorithm.casebase.CaseBase`; returns the number of cases
    deleted."""
    return int(
        manage(
            case_base.data,
            int(episode),
            int(management.mu),
            int(management.phi),
            bool(management.hard_cap),
        )
    )


@numba.njit(cache=True)
def manage_lfu(data, eta):
    """D19 on the case base ``data``: while ‖CB‖ > ``eta`` (η), delete the case with the smallest
    (frequency of use, id) (D18); returns the number of cases deleted. Needs the use counter
    (``ValueError`` otherwise). Like :func:`manage`, the result depends on the cases' ids and
    counts only, never on their slots."""
    deleted = delete_lfu(data, eta)
    refresh_index(data)
    return deleted


@numba.njit(cache=True)
def delete_lfu(data, eta):
    """:func:`manage_lfu` without the index upkeep (as :func:`delete_unused` for Fig. 4): the
    same deletions."""
    meta = data.meta
    excess = meta[M_LIVE] - eta
    if excess <= 0:
        return 0
    if data.uses.shape[0] == 0:
        raise ValueError("manage_lfu: the case base does not count uses (track_uses is False)")
    ids = data.ids
    uses = data.uses
    if excess == 1:  # after one addition (step 2): one scan
        best = -1
        for slot in range(meta[M_HIGH]):
            if ids[slot] < 0:
                continue
            if (
                best < 0
                or uses[slot] < uses[best]
                or (uses[slot] == uses[best] and ids[slot] < ids[best])
            ):
                best = slot
        delete_slot(data, best)
    else:  # after an episode (step 1): order every live case by (uses, id) once
        live = np.empty(meta[M_LIVE], dtype=np.int64)
        n = 0
        for slot in range(meta[M_HIGH]):
            if ids[slot] >= 0:
                live[n] = slot
                n += 1
        by_id = live[np.argsort(ids[live], kind="mergesort")]
        order = by_id[np.argsort(uses[by_id], kind="mergesort")]  # stable: ties stay in id order
        for j in range(excess):
            delete_slot(data, order[j])
    return excess


def manage_lfu_case_base(case_base: CaseBase, eta: int) -> int:
    """D19 on a :class:`~pisrl.algorithm.casebase.CaseBase` that counts uses
    (:attr:`~pisrl.algorithm.casebase.CaseBase.track_uses`); returns the number of cases deleted."""
    if isinstance(eta, bool) or not isinstance(eta, int | np.integer) or eta < 1:
        raise ValueError(f"eta must be an integer >= 1, got {eta!r}")
    if not case_base.track_uses:
        raise ValueError("manage_lfu_case_base: the case base does not count uses (track_uses)")
    return int(manage_lfu(case_base.data, int(eta)))
