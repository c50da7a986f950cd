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

from pisrl.algorithm import fig5_montecarlo as montecarlo
from pisrl.algorithm.casebase import CaseBase
from pisrl.comparators import evolution as ev
from pisrl.comparators import shield as sh
from pisrl.experiments import step1 as imitation
from pisrl.experiments import step2 as improvement

_SKIP_KEYS = ("wall", "time")  # timings are state, not results


def _array_digest(h, name: str, arr: np.ndarray) -> None:
    h.update(name.encode())
    h.update(str(arr.dtype).encode())
    h.update(str(arr.shape).encode())
    h.update(np.ascontiguousarray(arr).tobytes())


def _clean(x):
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items() if not any(s in k for s in _SKIP_KEYS)}
    if isinstance(x, list):
        return [_clean(v) for v in x]
    return x


def folder_digest(folder: Path) -> str:
    """SHA-256 over every array of every ``.npz`` and every ``result.json`` under ``folder``
    (timing fields left out), in path order; checkpoints and the pipeline's state excluded."""
    h = hashlib.sha256()
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder).as_posix()
        if "checkpoint" in rel or not path.is_file():
            continue
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                for k in sorted(z.files):
                    _array_digest(h, f"{rel}:{k}", z[k])
        elif path.name == "result.json":
            h.update(rel.encode())
            h.update(json.dumps(_clean(json.loads(path.read_text())), sort_keys=True).encode())
    return h.hexdigest()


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
    "step1": "4760da1a10ab49c93e0a69a9e1c679d1b1b1b73dd1478a761b4ed4481a92c18e",
    "step2-literal": "03444f4b3d206bc4a9febf44b04a6c76d32bb64fba51110bf896718e68511a20",
    "step2-variant-nosafety": "72d1d21899d45875f16bcdee436f7c56997f0eecca674323aaaa91bb1a640477",
    "mc": "174b67efef70aebdad1897d1d5f980681d19a0734d2502158c541d5009d91cfd",
    "shield-envelope": "732f900d6fb42c4ed6f8e5ec44c07006651d9b1f36baa0353785d9a25ce9718b",
    # the envelope before D29 (the tilt itself at 75 % of its limit): that default's bytes
    "shield-envelope-narrow": "47f613381b57527339e1d2314abd53c694ccdbc0419502d9298b5d6e61e282c6",
    # (D29 changed only its configuration dict: the safety shield reads no envelope limit)
    "shield-safety": "b4a2b5b1398d7af0bfe55c90badf3bc8dc5729dd2efacd6e3b16f28c6f8dc834",
    "evolution": "62cbfc999e2969d7f1d08ad55e227d6eac240b299427f50bd85f7dbf2ef9689a",
    "evolution-conference": "5a24e6a7f3dbdcaf0eb6c9230143880ca99cc42ec3b227c75446fbb536c830a8",
    "evolution-winner": "c1b8a2f2e22a4727f6ade5f1797cf42591c6c56c48b9a0963b8d95cf53b91d39",
}
