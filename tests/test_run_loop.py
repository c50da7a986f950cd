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
        "best.npz": "3b6ab90e44662a5a",
        "curve.npz": "a39f0bd18d16f78e",
        "result.json": "8f2f69b5a947d051",
    },
    "evolution-teacher-batched": {
        "best.npz": "2ca1791e960f638b",
        "curve.npz": "c4e33de08389a5c6",
        "result.json": "d5e99aec93831aab",
    },
    "shield-envelope-handback": {
        "best.npz": "8424589ee0c4b72f",
        "curve.npz": "69833d44be96c3d9",
        "result.json": "1ed6297a24fdf25e",
    },
    "shield-safety": {
        "best.npz": "bcb1057dd3f3e183",
        "cases.npz": "09974880c7c077a2",  # the visited states, a case base
        "curve.npz": "2dc453422e26083c",
        "result.json": "97dfaf4a98921cfb",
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
