"""``dgform bench imitation``: behaviour cloning of the expert, evaluated closed loop beside it."""

from __future__ import annotations

import pytest

from dgform.cli.bench.imitation import BenchImitation
from dgform.core.errors import InputError


@pytest.mark.slow
def test_cloning_fits_the_experts_actions_and_dagger_adds_the_states_the_policy_visits(taichi_cpu):
    bench = BenchImitation(scenes=16, steps=(5, 60), dagger_rounds=1, dagger_steps=20, eval_scenes=2)
    data = bench.run().data
    first, last = data["fits"]
    steps_per_scene = 2 * 25  # quick: K = 2 horizons of 25 steps
    assert 0.9 * 16 * steps_per_scene <= first["pairs"] == last["pairs"] <= 16 * steps_per_scene
    assert last["unexplained_var"] < first["unexplained_var"]  # more steps fit the expert's actions better
    (round1,) = data["dagger"]
    # the states the policy visits are added to the old, at most one per scene and step
    assert first["pairs"] < round1["pairs"] <= first["pairs"] + 16 * steps_per_scene
    # five gradient steps leave the policy about untrained: far below the expert on the same scenes
    assert first["binary_iou"] < data["expert"]["binary_iou"]
    assert data["best_binary_iou"] == max(f["binary_iou"] for f in data["fits"] + data["dagger"])
    assert data["best_over_expert"] == pytest.approx(data["best_binary_iou"] / data["expert"]["binary_iou"])


@pytest.mark.parametrize("change, option", [({"steps": (100, 50)}, "--steps"), ({"steps": ()}, "--steps"),
                                            ({"scenes": 0}, "--scenes"), ({"dagger_rounds": -1}, "--dagger-rounds"),
                                            ({"learning_rate": 0.0}, "--learning-rate"),
                                            ({"manip_pool": "sum"}, "manip_pool")])
def test_bad_settings_are_refused_naming_the_option(change, option):
    with pytest.raises(InputError, match=option):
        BenchImitation(**change).run()
