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
  the figure counts *episodes since visited*. We follow the figure: there is no use counter.
* **D1, the hard cap.** The listing alone does not bound ‖CB‖ (when every case was used within the
  last φ episodes, step 4 deletes nothing). With ``hard_cap=True`` (the default), if ‖CB‖ is still
  above μ after step 4, the least recently used cases are deleted (ties: the oldest, i.e. the
  smallest id, first) until ‖CB‖ = μ. ``hard_cap=False`` is the literal listing.

:func:`manage` is compiled and works on :class:`~pisrl.algorithm.casebase.CaseBaseData`, so that
the kernels of Fig. 3 and Fig. 6 call it after every addition; :func:`manage_case_base` wraps it
for Python.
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
    refresh_index(data)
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
