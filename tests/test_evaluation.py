"""Evaluation: Wilson intervals, clean conditions by default, eval sets at a training difficulty."""

import math

import numpy as np
import pytest

import terrains
from taga.evaluation import clean_conditions, stage2_conditions, wilson_interval
from taga.tasks import get_task


def test_wilson_interval_matches_the_closed_form():
    # 0/10: upper bound z^2 / (n + z^2); 10/10 its mirror; 5/10 symmetric around 0.5
    z2 = 1.959963984540054 ** 2
    low, high = wilson_interval(0, 10)
    assert low == 0.0 and math.isclose(high, z2 / (10 + z2), rel_tol=1e-12)
    low, high = wilson_interval(10, 10)
    assert math.isclose(high, 1.0, rel_tol=1e-12) and math.isclose(low, 10 / (10 + z2), rel_tol=1e-12)
    low, high = wilson_interval(5, 10)
    assert math.isclose(low + high, 1.0, rel_tol=1e-12) and math.isclose(low, 0.2365931, abs_tol=1e-6)
    # narrower with more trials, always containing the point estimate
    for k, n in ((3, 7), (70, 100), (700, 1000)):
        lo, hi = wilson_interval(k, n)
        assert lo < k / n < hi
    assert wilson_interval(700, 1000)[1] - wilson_interval(700, 1000)[0] < wilson_interval(70, 100)[1] - wilson_interval(70, 100)[0]
    # the ends are exact: 0 successes give a lower bound of exactly 0, n of them an upper bound of exactly 1, and
    # every interval holds its estimate (a bound a rounding error across it broke the bar chart's error bars)
    for n in (10, 20, 50, 100):
        assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0
        assert all(wilson_interval(k, n)[0] <= k / n <= wilson_interval(k, n)[1] for k in range(n + 1))


def test_clean_conditions_turn_stage_two_off():
    task = get_task("g1_taga", stage=2)
    assert task.env.observations.noise and task.env.domain_rand.enabled and task.env.terrain.perturbation.enabled
    clean_conditions(task)
    assert not task.env.observations.noise and not task.env.domain_rand.enabled
    assert not task.env.terrain.perturbation.enabled
    assert task.env.stage == 2  # the stage-2 reward weights and the policy's inputs stay
    one = stage2_conditions(get_task("g1_mlp", stage=1))
    assert one.env.observations.noise and one.env.domain_rand.enabled and one.env.stage == 1


def test_eval_set_at_a_training_difficulty():
    fixed = terrains.eval_set_cfg("gaps")
    assert fixed.sub_terrain.gap_width == (1.2, 1.2)
    easy = terrains.eval_set_cfg("gaps", difficulty=0.0)
    train = terrains.default_sub_terrain_cfgs()["gaps"]
    assert easy.sub_terrain.gap_width == train.gap_width and easy.difficulty == 0.0
    assert easy.sub_terrain.size == fixed.sub_terrain.size
    m_easy = terrains.make_eval_set("gaps", difficulty=0.0)
    m_hard = terrains.make_eval_set("gaps", difficulty=1.0)
    # the pit (floor) area grows with the difficulty
    assert (m_easy.heights < -1.0).sum() < (m_hard.heights < -1.0).sum()
    # C1 and C2 stay fixed courses
    assert terrains.eval_set_cfg("c1", difficulty=0.2).difficulty == terrains.eval_set_cfg("c1").difficulty
    with pytest.raises(ValueError, match="difficulty"):
        terrains.eval_set_cfg("gaps", difficulty=1.5)


def test_scene_parses_eval_difficulty():
    from taga.envs.config import TerrainCfg
    from taga.envs.scene import _terrain_map

    m = _terrain_map(TerrainCfg(kind="eval:beam@0.5"))
    assert np.allclose(m.difficulty, 0.5)
    with pytest.raises(ValueError, match="difficulty"):
        _terrain_map(TerrainCfg(kind="eval:beam@hard"))
