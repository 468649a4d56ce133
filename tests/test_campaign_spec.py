"""Campaign specification and random draws: seeds, bounds, pairing, round trips, validation."""

from __future__ import annotations

import numpy as np
import pytest

from sqp_tube import scenarios
from sqp_tube.campaign.spec import (
    DEFAULT_INITIAL_ERROR_BOX,
    PERTURBED_PARAMETERS,
    CampaignSpec,
    RunSpec,
    draw_seed,
    plan,
)


def _spec(**kw) -> CampaignSpec:
    base = dict(runs=40, scenarios=tuple(scenarios.names()), controllers=("tube", "mpc1"), duration=2.0)
    base.update(kw)
    return CampaignSpec(**base)


def test_draw_seeds_come_from_seed_sequence_and_do_not_depend_on_the_run_count():
    expected = int(np.random.SeedSequence(7, spawn_key=(3,)).generate_state(1, np.uint64)[0] >> np.uint64(1))
    assert draw_seed(7, 3) == expected
    short, long = plan(_spec(runs=5, seed=7)), plan(_spec(runs=50, seed=7))
    assert long[: len(short)] == short
    assert len({r.seed for r in long}) == 50  # one seed per draw
    assert plan(_spec(runs=5, seed=8))[0].seed != short[0].seed


def test_run_ids_and_pairing_every_controller_sees_the_same_draw():
    runs = plan(_spec(runs=4, backends=("clarabel", "osqp")))
    assert [r.run_id for r in runs] == list(range(16))
    for draw in range(4):
        same = [r for r in runs if r.draw == draw]
        assert {(r.controller, r.backend) for r in same} == {
            ("tube", "clarabel"),
            ("tube", "osqp"),
            ("mpc1", "clarabel"),
            ("mpc1", "osqp"),
        }
        keys = {(r.seed, r.scenario, r.initial_error, r.mismatch, r.disturbance_seed) for r in same}
        assert len(keys) == 1


def test_draws_stay_inside_their_bounds():
    spec = _spec(runs=200, mismatch_percent=20.0, disturbance_scale=1.5)
    runs = plan(spec)
    x0 = np.array([r.initial_error for r in runs])
    assert np.all(np.abs(x0) <= np.array(DEFAULT_INITIAL_ERROR_BOX))
    assert np.all(np.linalg.norm(x0, axis=1) <= spec.feasible_radius)
    f = np.array([r.mismatch for r in runs])
    assert f.shape[1] == len(PERTURBED_PARAMETERS)
    assert np.all((f >= 0.8) & (f <= 1.2))
    assert f.min() < 0.82 and f.max() > 1.18  # the whole range is used
    for r in runs:
        omega_bar = scenarios.get(r.scenario).omega_bar
        np.testing.assert_allclose(r.disturbance_bound, 1.5 * omega_bar)
    # path choice: with 200 draws every scenario is picked
    assert {r.scenario for r in runs} == set(scenarios.names())


def test_no_mismatch_gives_unit_factors():
    assert all(f == 1.0 for r in plan(_spec(runs=3)) for f in r.mismatch)


def test_run_spec_row_round_trip():
    for r in plan(_spec(runs=2, qp_time_limit=0.05)):
        row = r.to_row()
        assert all(not isinstance(v, tuple | list | np.ndarray) for v in row.values())
        assert RunSpec.from_row({**row, "rms_position_m": 1.0}) == r


def test_spec_dict_round_trip():
    spec = _spec(runs=3, mismatch_percent=20.0)
    assert CampaignSpec.from_dict(spec.to_dict()) == spec
    assert spec.n_runs == 6


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"runs": 0}, "runs"),
        ({"runs": 2.5}, "runs"),
        ({"scenarios": ("nowhere",)}, "unknown scenario"),
        ({"controllers": ()}, "controllers"),
        ({"controllers": ("tube", "tube")}, "twice"),
        ({"mismatch_percent": 100.0}, "mismatch_percent"),
        ({"mismatch_percent": -1.0}, "mismatch_percent"),
        ({"duration": 0.0}, "duration"),
        ({"initial_error_box": (1.0, 1.0)}, "initial_error_box"),
        ({"norm_mode": "exact"}, "norm_mode"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_spec_is_rejected_naming_the_field(change, match):
    with pytest.raises((ValueError, TypeError), match=match):
        _spec(**change)


def test_an_initial_error_box_outside_the_feasible_set_is_rejected_when_drawn():
    spec = _spec(runs=1, initial_error_box=(100.0,) * 6)
    with pytest.raises(ValueError, match="feasible set"):
        plan(spec)
