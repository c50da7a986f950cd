"""The plans of the profiles hold a unit of every learner (none silently missing)."""

import pytest

from pisrl.experiments import replicate


@pytest.mark.parametrize("profile", sorted(replicate.PROFILES))
def test_every_learner_has_units_in_every_profile(profile):
    units = replicate.plan_units(replicate.PROFILES[profile], replicate.ROOT_SEED)
    kinds = {u.kind for u in units}
    assert {"baseline", "step1", "step2", "evolution", "shield"} <= kinds
    step2 = [u for u in units if u.kind == "step2"]
    assert all(u.inputs and u.inputs[0].startswith("step1/") for u in step2)
