"""Same configuration and seed, same bytes: short runs of step 1, step 2, the Fig. 5 values and
the comparators, compared with SHA-256 digests recorded from an earlier version of the code.

A change that alters any digest changes a result; such a change has to be a deliberate change
of the algorithm (then the digest below is updated in the same commit, with the reason in its
message), never a side effect of a speed-up or a refactoring.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest
from digests import array_digest as _array_digest
from digests import folder_digest

from pisrl.algorithm import fig5_montecarlo as montecarlo
from pisrl.algorithm.casebase import CaseBase
from pisrl.comparators import evolution as ev
from pisrl.comparators import shield as sh
from pisrl.experiments import step1 as imitation
from pisrl.experiments import step2 as improvement


def _check(key: str, digest: str) -> None:
    record = os.environ.get("PISRL_RECORD_DIGESTS")  # a file: append the digests, do not test
    if record:
        with open(record, "a") as f:
            f.write(json.dumps({key: digest}) + "\n")
        return
    assert digest == DIGESTS[key], f"{key}: the bytes changed"


STEP1 = imitation.Step1Config(theta=0.3, mu=2500, phi=1, max_episodes=3, eval_episodes=2)


@pytest.fixture(scope="module")
def step1_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("step1")
    imitation.run(STEP1, 5, out)
    return out


def test_a_step1_run_gives_the_recorded_bytes(step1_dir):
    _check("step1", folder_digest(step1_dir))


@pytest.mark.parametrize("name", ["literal", "variant-nosafety"])
def test_a_step2_run_gives_the_recorded_bytes(step1_dir, tmp_path, name):
    initial = CaseBase.load(step1_dir / "case_base.npz")
    config = improvement.variant(name).replace(
        theta=0.3,
        sigma=9e-3 if name == "literal" else (0.01, 0.02, 0.0, 0.01),
        Theta=3000.0,
        mu=len(initial) + 300,  # management and the hard cap run within a few episodes
        phi=1,
        mc_episodes=2,
        budget_steps=6000 * 7,
        checkpoint_every=2,
        eval_episodes=2,
    )
    improvement.run(config, 6, tmp_path, initial_case_base=initial)
    _check(f"step2-{name}", folder_digest(tmp_path))


def test_monte_carlo_values_give_the_recorded_bytes(step1_dir):
    cb = CaseBase.load(step1_dir / "case_base.npz")
    mc = montecarlo.monte_carlo_values(
        cb, theta=0.3, episodes=3, rng=np.random.default_rng(8), first_episode=3
    )
    h = hashlib.sha256()
    for name, arr in mc._asdict().items():
        _array_digest(h, name, np.asarray(arr))
    _array_digest(h, "values", cb.values)
    _array_digest(h, "last_used", cb.last_used)
    _check("mc", h.hexdigest())


@pytest.mark.parametrize("variant", ["envelope", "envelope-narrow", "safety"])
def test_a_shielded_run_gives_the_recorded_bytes(tmp_path, variant):
    config = sh.VARIANTS[variant]
    config = type(config)(
        **{**config.__dict__, "budget_steps": 60_000, "eval_episodes": 2, "seed_episodes": 2}
    )
    sh.run(config, 9, tmp_path)
    _check(f"shield-{variant}", folder_digest(tmp_path))


@pytest.mark.parametrize("name", ["default", "conference", "winner"])
def test_an_evolutionary_run_gives_the_recorded_bytes(tmp_path, name):
    config = ev.configuration(name, "teacher", budget_steps=60_000, eval_episodes=2)
    ev.run(config, 10, tmp_path)
    _check("evolution" if name == "default" else f"evolution-{name}", folder_digest(tmp_path))


DIGESTS = {
    "step1": "dd2a7fe9a253aff3dbbc94dd9aa623e4e27e0e0c8c9d82e6c655e1937079b971",
    "step2-literal": "15819362174fdfe5cb38182a0f2cef64ce97babdcfdd9d8ae28f3ce937577074",
    "step2-variant-nosafety": "6162b98f5ada440cb9194813fdba0cf85e70f36121dcfc1e3730f0a48358dee2",
    "mc": "31ce52583a2e2cdede48ae8db4610f0be654a0cbbc6f0da0c6c59be7a62ced2b",
    "shield-envelope": "fd06db9e60a6a55bc5c31e6cfb673d639bcdbf6794479700b2b8f4a4e91ff832",
    # the envelope before D29 (the tilt itself at 75 % of its limit): that default's bytes
    "shield-envelope-narrow": "6fe5cd32ba70074704143acd27f559bfcb58abdca0e60b75876bf9356e109c36",
    # (D29 changed only its configuration dict: the safety shield reads no envelope limit)
    "shield-safety": "b04423cf4f8beae429995d1d870318864fd7926ea3c49b41a4f3a553458233c8",
    "evolution": "e5210bfe5d1ee432704d580c7931a4a01fb269cd54bb32147eab445aaf876e66",
    "evolution-conference": "f7b55f133e5b1c3e92ca60416d32150049c68311d48a87528268ce01d6edbd52",
    "evolution-winner": "694d0277eb6329b6df2bdf836b99c126a951d7bd61d09221e75e7e7d9399d0f4",
}
