"""The run loop shared by the evolutionary learner and the shielded one pins their files.

The hashes below are of the files written by the code before the two learners shared one run
loop (:func:`pisrl.comparators.evolution.run_loop`): the same configuration and seed must keep
giving the same bytes. A change that alters the numbers on purpose (an algorithm change, a new
configuration field, which enters ``result.json``) updates them and says why in its commit.
"""

from __future__ import annotations

import hashlib

import pytest

from pisrl.comparators import evolution as ev
from pisrl.comparators import shield as sh

SMALL = {
    "budget_steps": 12_000,
    "episode_steps": 600,
    "eval_episodes": 2,
    "final_episodes": 4,
    "checkpoint_every": 5,
}
CONFIGS = {
    "evolution-random": ev.EvolutionConfig(start="random", **SMALL),
    "evolution-teacher-batched": ev.EvolutionConfig(start="teacher", batched=True, **SMALL),
    # the envelope pinned before D29 (the tilt itself at 75 %): the run loop's bytes
    "shield-envelope-handback": sh.ShieldConfig(
        start="random", handback_steps=3, attitude=0.75, tilt_horizon=0.0, **SMALL
    ),
    "shield-safety": sh.ShieldConfig(
        shield="safety",
        handback_steps=0,
        fitness="shielded",
        seed_episodes=2,
        attitude=0.75,
        tilt_horizon=0.0,
        **SMALL,
    ),
}
#: sha256 (first 16 hex digits) of every file of a finished run with seed 5
PINNED = {
    "evolution-random": {
        "best.npz": "8eb6c5c344171ab4",
        "curve.npz": "b6ca9651eeb595b1",
        "result.json": "cce952247878852b",
    },
    "evolution-teacher-batched": {
        "best.npz": "2ae9d824dc6b8e83",
        "curve.npz": "e2fcb125882af08b",
        "result.json": "fb7b810c3c0c0a88",
    },
    "shield-envelope-handback": {
        "best.npz": "2b8daee1feb9d29c",
        "curve.npz": "dad5678778ebdeb1",
        "result.json": "b60d07b3cad874c8",
    },
    "shield-safety": {
        "best.npz": "d47bebe6ab17469b",
        "cases.npz": "f70813bdf290ed12",  # the visited states, a case base
        "curve.npz": "40940c31d47e6c0e",
        "result.json": "582dd79d40a6e6cc",
    },
}


def _hashes(folder) -> dict[str, str]:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()[:16] for p in sorted(folder.iterdir())
    }


@pytest.mark.parametrize("name", list(CONFIGS))
def test_a_run_writes_the_pinned_bytes(name, tmp_path):
    config = CONFIGS[name]
    learner = sh if isinstance(config, sh.ShieldConfig) else ev
    learner.run(config, 5, tmp_path / name)
    assert _hashes(tmp_path / name) == PINNED[name]


@pytest.mark.parametrize("name", ["evolution-random", "shield-safety"])
def test_a_resumed_run_writes_the_pinned_bytes(name, tmp_path):
    """Stopped after a checkpoint (the safety shield's visited states saved beside it), resumed."""
    config = CONFIGS[name]
    learner = sh if isinstance(config, sh.ShieldConfig) else ev

    class Stop(Exception):
        pass

    def stop(episode, *_):
        if episode == config.lam + 1:  # the first episode after the first checkpoint
            raise Stop

    with pytest.raises(Stop):
        learner.run(config, 5, tmp_path / name, progress=stop)
    assert (tmp_path / name / ev.CHECKPOINT).exists()
    learner.run(config, 5, tmp_path / name)
    assert _hashes(tmp_path / name) == PINNED[name]
