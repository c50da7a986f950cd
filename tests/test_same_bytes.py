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
    "step1": "74bf14b3c1993d1a63c95ec8770ef777e214375a73023bb794d9c97eb520ee2d",
    "step2-literal": "3bd0b6efc68f56f8b4cc4cb139e5e44e1b5e6e8e9e65c8ce785ca562c911f8e3",
    "step2-variant-nosafety": "7d43338c76903ad82119a52c24ef39f412f0f32531ca4ef0a3f9aef1dc041cca",
    "mc": "c8927d58fa9baee9985408ed431e993d80664fa178c00a41f0c7062a922ec8c5",
    "shield-envelope": "bad114973f564cef7c51c99241ce86085a1eb3b1c879ca975e3615d77cee073d",
    # the envelope before D29 (the tilt itself at 75 % of its limit): that default's bytes
    "shield-envelope-narrow": "73381d46cfe3036df3cb272e3501ba0dc5ae105f44c732f8495f42bfd7026e2c",
    # (D29 changed only its configuration dict: the safety shield reads no envelope limit)
    "shield-safety": "31bf1523ceb40821b1a216c26c27d06f07ae0a54b161cda2d9d30a8434759228",
    "evolution": "fcd2280a11316a3c2633bf88a437f77e26a74d7f781b4c5b07679073fdb737ef",
    "evolution-conference": "cee0d92dca0a6e8494e8ec137ab336fd48150bc326d9ea4eca7b9ec27832d78e",
    "evolution-winner": "ef80a787d9e3b7f7087510cbcbfe8290eff9ea61e023a36d26859e7b3e525fcf",
}
