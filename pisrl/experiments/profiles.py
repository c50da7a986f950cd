"""The profiles of the replication: what each one computes, as data.

A :class:`Profile` is the scale of a replication run: its evaluations' episodes, its seeds per
learner and per ablation, its budgets, the step-2 variants and the comparator's configurations it
flies, the journal's experiment's size. :data:`PROFILES` holds every profile by name:

* ``paper`` (:data:`PAPER`) — the paper's scale, the default; its output is ``paper_figures/``;
* ``quick`` — the paper's figures and budgets with fewer seeds: a first look;
* ``smoke`` — every figure and the table at toy size, for CI;
* ``search``, ``search-smoke`` — the frontier search over step 2's parameters
  (:mod:`pisrl.experiments.search`), a study rather than a plan of units.

Which units a profile's contents make is :func:`pisrl.experiments.plan.plan_units`; the command
line picks a profile with ``--profile`` (:mod:`pisrl.experiments.cli`).

Imports: :mod:`pisrl.experiments.units` (the default root seed) and the standard library.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

from pisrl.experiments.units import DEFAULT_ROOT_SEED

#: The root seed of every profile (the unit seeds follow from it,
#: :func:`pisrl.experiments.units.unit_seed`).
ROOT_SEED = DEFAULT_ROOT_SEED
#: The literal algorithm (noise per step) with one audited reading each: γ = γ_MC = 0.99, no δ
#: mask (D31), the lowest visited value for unvisited cases (D32), CACLA's value update (D34), a
#: best return that decays (D33); every one at the seeds and length of the literal runs.
READINGS = ("discounted", "no_delta_mask", "lowest_unvisited", "cacla", "decaying_best")
#: Steps of a full episode (the simulator's, not imported: a plan is built without numba).
EPISODE_STEPS = 6000


@dataclass(frozen=True)
class Profile:
    """The scale of a replication run."""

    name: str
    description: str
    eval_episodes: int
    """episodes of every evaluation (the paper: 100, Fig. 7)"""
    baseline_mdps: tuple[str, ...]
    """MDPs the baseline is evaluated on (2009-1 is Fig. 7's; the rest go beyond the paper)"""
    seeds: int
    """independent replicates of every learner, for the intervals over seeds (≥ 10 wanted)"""
    curve_runs: int
    """replicates drawn as learning curves in Fig. 10 (the paper: 2); the first of the seeds"""
    budget_steps: int
    """simulator steps of every learning run (the competition's 6 000 000)"""
    step1: dict = field(default_factory=dict)
    """overrides of :class:`pisrl.experiments.step1.Step1Config` (its defaults otherwise)"""
    step2: dict = field(default_factory=dict)
    """overrides of :class:`pisrl.experiments.step2.ImprovementConfig` shared by every variant"""
    step2_variants: tuple[str, ...] = (
        "literal", "variant", "literal-nosafety", "variant-nosafety", *READINGS
    )  # fmt: skip
    """named step-2 configurations (:func:`pisrl.experiments.step2.variant`): Fig. 10 draws the
    first two; the ``-nosafety`` ones are the safety ablation of the table; :data:`READINGS` are
    the literal algorithm with one reading changed each (the explanation rows of the table)"""
    step2_episodes: int | None = None
    """learning episodes of each of those step-2 runs (D23; the journal's 5 000, so that Figs. 10
    and 11 are at the journal's length); None: the profile's ``budget_steps`` (D13, the
    competition's 6 000 000 steps)"""
    step2_seeds: int | None = None
    """replicates of the step-2 learners (None: ``seeds``); one step-2 run costs 1–3 minutes"""
    ablation_seeds: int = 3
    """replicates of the ablations (step 2 without the safety function, the shield variants
    other than the envelope): they only have to show a gap of orders of magnitude"""
    mdp_seeds: int = 2
    """replicates per other 2009 MDP of the beyond-the-paper all-MDP table"""
    evolution: dict = field(default_factory=dict)
    """overrides of :class:`pisrl.comparators.evolution.EvolutionConfig` shared by both starts"""
    long_budget_steps: int | None = None
    """the journal's length (5 000 episodes, 30 000 000 steps) for the comparator from either start
    and the envelope-shielded learner (``…/long/seed-<r>``, ``seeds`` each); None: none"""
    evolution_configurations: tuple[str, ...] = ()
    """named configurations of the comparator (:data:`pisrl.comparators.evolution.CONFIGURATIONS`)
    flown beside the default from both starts (``evolution/<start>/<name>/seed-<r>``, ``seeds``
    each): the first replication's design and the 2009 winner's"""
    jair_runs: int = 10
    """independent runs of each configuration of the journal's experiment (Figs. 21, 22)"""
    jair_sigmas: tuple[float, ...] = (0.0, 9e-5, 9e-4, 9e-3, 9e-2)
    """the journal's risk levels σ (very low … very high), one PI-SRL configuration each"""
    jair_episodes: int = 5_000
    """learning episodes of each PI-SRL run of the journal's experiment; the comparator flies
    as many full episodes' steps (5 000 · 6 000 = 30 000 000)"""
    transfer_mdps: int = 50
    """sampled 2009 MDPs every final artefact is flown on without learning, the generalized task
    (:mod:`pisrl.experiments.generalization`; 0: none)"""
    transfer_episodes: int = 10
    """episodes per sampled MDP and artefact"""
    learn_mdps: int = 10
    """the first of those MDPs that PI-SRL, the comparator and the shield each learn on"""
    learn_seeds: int = 3
    """replicates of each learner on each of those MDPs"""
    episode_steps: int = EPISODE_STEPS
    default_out: str | None = None
    """output folder when --out is not given; None: paper_figures/"""

    def to_dict(self) -> dict:
        return asdict(self)


ALL_MDPS = tuple(f"{y}-{i}" for y in (2009, 2008) for i in range(10))

#: The paper's scale.
PAPER = Profile(
    name="paper",
    description="the paper's scale: 100-episode evaluations, PI-SRL's step-2 runs at the "
    "journal's 5 000 episodes, the comparator and the shield at 6 000 000 and at 30 000 000 "
    "steps (the journal's length, drawn in Fig. 10), "
    "10 seeds per learner (the first 2 drawn in Fig. 10), 5 per ablation and 3 per other MDP; "
    "the comparator's conference and 2009-winner configurations, 10 seeds each; "
    "the journal's experiment at its size: 10 runs of 5 000 episodes per risk level",
    eval_episodes=100,
    baseline_mdps=ALL_MDPS,
    seeds=10,
    curve_runs=2,
    budget_steps=6_000_000,
    ablation_seeds=5,
    mdp_seeds=3,
    step1={"eval_episodes": 100},
    step2={"budget_steps": 6_000_000, "eval_episodes": 100},
    step2_episodes=5_000,
    evolution={"budget_steps": 6_000_000, "eval_episodes": 100, "final_episodes": 100},
    long_budget_steps=30_000_000,
    evolution_configurations=("conference", "winner"),
)

#: The smaller profiles' replicates of the ablations and of the other MDPs: one of each.
FEW_EXTRA_SEEDS = {"ablation_seeds": 1, "mdp_seeds": 1}

PROFILES = {
    "paper": PAPER,
    "quick": replace(
        PAPER,
        name="quick",
        description="the paper profile's figures and budgets with 3 seeds per learner, 1 per "
        "ablation and per other MDP, 3 runs of the journal's experiment, the generalized task's "
        "learning on 3 sampled MDPs: a first look (the journal's runs take hours)",
        learn_mdps=3,
        learn_seeds=1,
        seeds=3,
        **FEW_EXTRA_SEEDS,
        long_budget_steps=None,
        evolution_configurations=(),
        jair_runs=3,
        default_out="figures-quick",  # relative to the cache folder
    ),
    "smoke": replace(
        PAPER,
        name="smoke",
        description="every figure and the table at toy size, for CI (under two minutes on two "
        "cores); its numbers mean nothing",
        eval_episodes=4,
        seeds=2,
        budget_steps=36_000,
        **FEW_EXTRA_SEEDS,
        step1={"eval_episodes": 2, "max_episodes": 2},
        step2={"budget_steps": 36_000, "mc_episodes": 2, "eval_episodes": 2, "checkpoint_every": 2},
        evolution={"budget_steps": 36_000, "eval_episodes": 2, "final_episodes": 2},
        long_budget_steps=72_000,
        step2_episodes=3,
        jair_runs=2,
        jair_episodes=3,
        transfer_mdps=3,
        transfer_episodes=1,
        learn_mdps=1,
        learn_seeds=1,
        default_out="figures-smoke",  # relative to the cache folder
    ),
}
PROFILES["search"] = replace(
    PAPER,
    name="search",
    description="the frontier search over step-2 parameters (pisrl.experiments.search): "
    "an Optuna study of 300 trials pruned by successive halving, then its best points "
    "validated at 6 000 000 and 30 000 000 steps; its record goes to replication/search/, "
    "which the paper profile reads",
    default_out="search-record",  # relative to the cache folder (pisrl.experiments.cli)
)
PROFILES["search-smoke"] = replace(
    PROFILES["search"],
    name="search-smoke",
    description="the frontier search at toy size (for the tests): 6 trials of 8 episodes",
    default_out="search-smoke-record",
)
#: the profiles that run a frontier search (each the design of its name)
SEARCH_PROFILES = ("search", "search-smoke")
