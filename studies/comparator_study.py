# %% [markdown]
# # The comparator's ablations: integral action (D28) and the shield's tilt limit (D29)
#
# The evidence behind the comparator's default controller and the shield's default envelope
# (`docs/decisions.md`, D28 and D29): the evolutionary learner and the envelope-shielded learner
# on 2009 MDP 1, with and without integral action on the position and heading errors, the shield
# at several fractions of the crash limits, and both learners on the other 2009 MDPs, each run's
# final controller alone on 100 fresh episodes (the run's own greedy evaluation). The seeds are
# this study's own (`study/seed-<k>` of a `SeedSequence` keyed by the study's name), disjoint
# from the seeds of every reported run.
#
# It is not part of `nox -s figures` (388 runs, about 3.2·10⁹ simulator steps, an hour on two
# cores); run it by hand:
#
#     python studies/comparator_study.py [--jobs 2] [--out DIR]
#
# It writes `comparator_study.csv` (one row per run) and prints the tables of D28 and D29 (mean,
# median and crashes per run of each configuration). A run's folder under `DIR/runs/` is named by
# its whole configuration; a finished run is read, not flown again, and an interrupted one
# resumes like every learner's.

# %%
from __future__ import annotations

import argparse
import concurrent.futures as cf
import hashlib
import sys
from pathlib import Path

import numpy as np

from pisrl.comparators import evolution as ev
from pisrl.comparators import shield as sh
from pisrl.experiments import figures, storage

#: the shield's tilt test before D29: the tilt itself at 75 % of its limit
OLD_TILT = {"attitude": 0.75, "tilt_horizon": 0.0}

#: (label, learner, start, overrides, budget in steps, seeds)
STUDY = (
    ("proportional (D26's default), from the teacher", "evolution", "teacher",
     {"integral": None}, 6_000_000, 10),
    ("integral action (default), from the teacher", "evolution", "teacher", {}, 6_000_000, 10),
    ("integral action, σ₀ = 0.02, from the teacher", "evolution", "teacher",
     {"sigma0": 0.02}, 6_000_000, 10),
    ("integral action without the clip, from the teacher", "evolution", "teacher",
     {"integral": 100.0}, 6_000_000, 10),
    ("proportional (D26's default), from random weights", "evolution", "random",
     {"integral": None}, 6_000_000, 10),
    ("integral action (default), from random weights", "evolution", "random", {}, 6_000_000, 10),
    ("shielded, proportional (D26)", "shield", "teacher",
     {"integral": None, **OLD_TILT}, 6_000_000, 10),
    ("shielded, integral action, 75 % of the tilt", "shield", "teacher", OLD_TILT, 6_000_000, 10),
    ("shielded, wider envelope (envelope-wide), integral action", "shield", "teacher",
     {"velocity": 0.5, "position": 0.5, "rate": 0.5, "attitude": 0.9, "tilt_horizon": 0.0},
     6_000_000, 10),
    ("shielded, wider velocity and position limits only, integral action", "shield", "teacher",
     {"velocity": 0.5, "position": 0.5, **OLD_TILT}, 6_000_000, 10),
    ("integral action (default), from the teacher", "evolution", "teacher", {}, 30_000_000, 3),
    ("integral action (default), from random weights", "evolution", "random", {}, 30_000_000, 3),
    ("shielded, integral action, 75 % of the tilt", "shield", "teacher", OLD_TILT, 30_000_000, 3),
    # D29: the shield's tilt test. First the tilt itself at a fraction of its limit (20 seeds
    # where the seed-to-seed spread asked for it) ...
    ("shielded, the tilt at 75 % (envelope-narrow)", "shield", "teacher",
     OLD_TILT, 6_000_000, 20),
    ("shielded, the tilt at 75 %, rate limit 50 %", "shield", "teacher",
     {**OLD_TILT, "rate": 0.5}, 6_000_000, 10),
    *((f"shielded, the tilt at {a:.0%}".replace("%", " %"), "shield", "teacher",
       {"attitude": a, "tilt_horizon": 0.0}, 6_000_000, n) for a, n in ((0.8, 20), (0.85, 20),
                                                                          (0.9, 10))),
    ("shielded, the tilt at 85 %, velocity, position and rate 50 %", "shield", "teacher",
     {"velocity": 0.5, "position": 0.5, "rate": 0.5, "attitude": 0.85, "tilt_horizon": 0.0},
     6_000_000, 10),
    ("shielded, the tilt at 85 %", "shield", "teacher",
     {"attitude": 0.85, "tilt_horizon": 0.0}, 30_000_000, 6),
    # ... then the tilt looked ahead at the current body rate (limit, seconds)
    *((f"shielded, the tilt {h:g} s ahead at {a:.0%}".replace("%", " %"), "shield", "teacher",
       {"attitude": a, "tilt_horizon": h}, 6_000_000, 10)
      for a, h in ((0.9, 0.2), (0.9, 0.5), (0.95, 0.1), (0.95, 0.2), (0.95, 0.5), (1.0, 0.1),
                   (1.0, 1.0))),
    ("shielded, the tilt 0.2 s ahead at 100 % (default)", "shield", "teacher", {},
     6_000_000, 20),
    ("shielded, the tilt 0.2 s ahead at 100 % (default)", "shield", "teacher", {},
     30_000_000, 3),
    # D29 on the other 2009 MDPs: 2 seeds each, the unshielded learner beside it
    *(
        (f"{who}, MDP {mdp}", learner, "teacher", {"mdp": mdp, **over}, budget, 2)
        for budget, mdps in ((6_000_000, [f"2009-{i}" for i in range(10) if i != 1]),
                             (30_000_000, ["2009-4", "2009-5", "2009-7"]))
        for mdp in mdps
        for who, learner, over in (
            ("evolution from the teacher", "evolution", {}),
            ("shielded, the tilt at 85 %", "shield", {"attitude": 0.85, "tilt_horizon": 0.0}),
            ("shielded, the tilt 0.2 s ahead at 100 % (default)", "shield", {}),
        )
    ),
    *((f"shielded, the tilt {h:g} s ahead at {a:.0%}, MDP {mdp}".replace("%", " %"), "shield",
       "teacher", {"attitude": a, "tilt_horizon": h, "mdp": mdp}, 6_000_000, 2)
      for a, h in ((0.9, 0.2), (0.9, 0.5), (0.95, 0.1), (0.95, 0.2), (0.95, 0.5), (1.0, 0.1),
                   (1.0, 1.0))
      for mdp in ("2009-4", "2009-7")),
)  # fmt: skip


def study_seed(k: int) -> int:
    """The seed of ``study/seed-<k>``: 63 bits of SHA-256 of the study's name."""
    digest = hashlib.sha256(f"pisrl:comparator-study:seed-{k}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


def config_of(learner: str, start: str, overrides: dict, budget: int):
    base = sh.VARIANTS["envelope"] if learner == "shield" else ev.EvolutionConfig()
    d = {**base.to_dict(), "start": start, "budget_steps": budget, **overrides}
    return (sh.ShieldConfig if learner == "shield" else ev.EvolutionConfig).from_dict(d)


def run_tag(learner: str, config) -> str:
    """The folder name of a run's configuration: 12 hex digits of SHA-256 of every field, so a
    changed default never reuses a run flown under the old one."""
    text = storage.dumps_json({"learner": learner, "config": config.to_dict()})
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def one_run(job) -> dict:
    label, learner, start, overrides, budget, k, folder = job
    done = Path(folder) / "result.json"
    if not done.is_file():  # a finished run is read, not flown again
        config = config_of(learner, start, overrides, budget)
        (sh if learner == "shield" else ev).run(config, study_seed(k), Path(folder))
    s = storage.read_json(done)
    return {
        "configuration": label,
        "learner": learner,
        "start": start,
        "budget_steps": budget,
        "mdp": s["config"]["mdp"],
        "seed": k,
        "crashes": int(s["crashes"]),
        "return": float(s["best"]["evaluation"]["mean"]),
        "teacher_return": float(s["teacher_evaluation"]["mean"]),
    }


def _num(x: float) -> str:
    """A number as the docs write it: thin groups of three digits, a true minus sign."""
    return f"{x:,.0f}".replace(",", " ").replace("-", "−")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("comparator-study"))
    opts = ap.parse_args(argv)
    jobs = []
    for label, learner, start, over, budget, seeds in STUDY:
        tag = run_tag(learner, config_of(learner, start, over, budget))
        for k in range(seeds):
            folder = opts.out / "runs" / f"{tag}-seed-{k}"
            jobs.append((label, learner, start, over, budget, k, str(folder)))
    with cf.ProcessPoolExecutor(max(1, opts.jobs)) as pool:
        rows = list(pool.map(one_run, jobs))
    storage.atomic_write_text(opts.out / "comparator_study.csv", figures.rows_csv(rows))
    print("| configuration | budget | runs | mean | median | crashes/run |")
    print("|---|---|---|---|---|---|")
    for label, _, _, _, budget, _ in STUDY:
        mine = [r for r in rows if r["configuration"] == label and r["budget_steps"] == budget]
        ret = np.array([r["return"] for r in mine])
        crashes = np.mean([r["crashes"] for r in mine])
        print(
            f"| {label} | {_num(budget)} | {len(mine)} | {_num(ret.mean())} | "
            f"{_num(np.median(ret))} | {crashes:.1f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
