"""Print, as JSON, what this process's CPU dispatch is and the digests of small runs of every
learner: run in a subprocess by ``tests/test_portable_bytes.py`` under simulated CPUs.

``python tests/portable_probe.py OUT_DIR`` prints ``{"probe": {...}, "digests": {...}}``:

* ``probe`` — what would differ between CPUs if the code used it: the OpenBLAS kernel set, a
  digest of numpy's float64 ``exp``/``tanh`` and of libm's ``sin``/``exp`` (through Python's
  ``math``), and the CPU that numba compiles for. A simulated CPU must change at least one.
* ``digests`` — SHA-256 of the result files of short runs of step 1, step 2 (literal and the
  per-episode variant), the Monte Carlo values, the comparator (separable CMA-ES, full CMA-ES and
  the 2009 winner's GA), the shield, the risk-sensitive comparator, an MDP drawn by the
  competition's sampler, the statistics of the verdict table, and the portable functions.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np
from digests import array_digest
from digests import folder_digest as full_digest


def folder_digest(folder: Path) -> str:
    return full_digest(folder)[:16]


def probe() -> dict:
    xs = np.linspace(-3.0, 3.0, 20_001)
    info = {
        "numpy_exp_tanh": hashlib.sha256(np.exp(xs).tobytes() + np.tanh(xs).tobytes()).hexdigest()[
            :12
        ],
        "libm_sin_exp": hashlib.sha256(
            np.array([math.sin(7 * x) + math.exp(x) for x in xs]).tobytes()
        ).hexdigest()[:12],
    }
    try:
        import threadpoolctl

        info["blas"] = [
            f"{i['internal_api']} {i.get('architecture')}" for i in threadpoolctl.threadpool_info()
        ]
    except ImportError:  # pragma: no cover - the test environment has it
        info["blas"] = None
    import numba

    info["numba_cpu"] = numba.config.CPU_NAME or "host"
    return info


def digests(out: Path) -> dict:
    from pisrl.algorithm import fig5_montecarlo as montecarlo
    from pisrl.algorithm.casebase import CaseBase
    from pisrl.comparators import evolution as ev
    from pisrl.comparators import risk_sensitive as rs
    from pisrl.comparators import shield as sh
    from pisrl.experiments import stats, step1, step2
    from pisrl.sim import helicopter, mdps

    d = {}
    step1.run(
        step1.Step1Config(theta=0.3, mu=2500, phi=1, max_episodes=3, eval_episodes=2), 5, out / "s1"
    )
    d["step1"] = folder_digest(out / "s1")
    initial = CaseBase.load(out / "s1" / "case_base.npz")
    for name in ("literal", "variant"):
        config = step2.variant(name).replace(
            theta=0.3, mu=len(initial) + 300, phi=1, mc_episodes=2, budget_steps=6000 * 5,
            checkpoint_every=2, eval_episodes=2,
        )  # fmt: skip
        step2.run(config, 6, out / f"s2-{name}", initial_case_base=initial)
        d[f"step2-{name}"] = folder_digest(out / f"s2-{name}")
    cb = CaseBase.load(out / "s1" / "case_base.npz")
    mc = montecarlo.monte_carlo_values(cb, theta=0.3, episodes=2, rng=np.random.default_rng(8))
    h = hashlib.sha256()
    for name, arr in mc._asdict().items():
        array_digest(h, name, np.asarray(arr))
    d["mc"] = h.hexdigest()[:16]
    small = {"budget_steps": 12_000, "episode_steps": 600, "eval_episodes": 2, "final_episodes": 4}
    for name, config in {
        "evolution-sep-cma": ev.EvolutionConfig(start="teacher", **small),
        "evolution-random": ev.EvolutionConfig(start="random", **small),
        "evolution-full-cma": ev.EvolutionConfig(start="teacher", search="cma", **small),
        "evolution-winner": ev.configuration("winner", "teacher", **small),
        "shield-envelope": sh.ShieldConfig(start="random", **small),
        "shield-safety": sh.ShieldConfig(shield="safety", seed_episodes=2, **small),
    }.items():
        learner = sh if isinstance(config, sh.ShieldConfig) else ev
        learner.run(config, 5, out / name)
        d[name] = folder_digest(out / name)
    risk = rs.RiskConfig(budget_episodes=2, mc_episodes=1, eta=len(initial) + 200)
    rs.run(risk, 7, out / "risk", initial_case_base=initial)
    d["risk-sensitive"] = folder_digest(out / "risk")
    wind = mdps.sample_mdp(np.random.default_rng(11), 2009)
    flight = helicopter.rollout_seeded("baseline", wind, np.random.default_rng(12), 3000)
    h = hashlib.sha256(np.asarray(wind.params).tobytes())
    array_digest(h, "rewards", flight.rewards)
    d["sampled-mdp"] = h.hexdigest()[:16]
    from pisrl import portable

    x = portable.standard_normal(np.random.default_rng(13), 500) * 3.0 + 1.0
    y = x + portable.standard_normal(np.random.default_rng(14), 500)
    values = [
        stats.mean_interval(x)["hi"], stats.spearman(x, y), stats.skewness(x),
        stats.excess_kurtosis(x), *stats.normal_test(x),
        *stats.bootstrap_ci(x, np.random.default_rng(15)),
    ]  # fmt: skip
    d["stats"] = hashlib.sha256(np.array(values).tobytes()).hexdigest()[:16]
    grid = np.linspace(-40.0, 40.0, 4001)
    funcs = [portable.sin, portable.cos, portable.exp, portable.tanh, portable.atan, portable.expm1]
    vals = [f(float(t)) for f in funcs for t in grid] + [portable.log(float(t)) for t in grid + 41]
    d["portable"] = hashlib.sha256(np.array(vals).tobytes()).hexdigest()[:16]
    return d


def main() -> None:
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    print(json.dumps({"probe": probe(), "digests": digests(out)}, sort_keys=True))


if __name__ == "__main__":
    main()
