"""Robust factors, robust scales and maximum-likelihood noise levels (core.weighting) on small arrays."""

import numpy as np
import pytest

from flight_state_estimator.core.weighting import (
    DOWN_WEIGHTED,
    Reweighting,
    consistency,
    mad_scale,
    moving_mean,
    noise_variance_scale,
    robust_factor,
)


def test_huber_factor_is_one_inside_and_c_over_z_outside():
    z = np.array([0.0, 1.0, -1.345, 2.69, -13.45])
    assert robust_factor(z, 'huber', 1.345) == pytest.approx([1.0, 1.0, 1.0, 0.5, 0.1])


def test_tukey_factor_is_the_biweight_and_rejects_beyond_c():
    z = np.array([0.0, 2.0, -2.0, 4.685, 10.0])
    expected = (1.0 - (2.0 / 4.685) ** 2) ** 2
    assert robust_factor(z, 'tukey', 4.685) == pytest.approx([1.0, expected, expected, 0.0, 0.0])
    assert (robust_factor(z, 'none', 0.0) == 1.0).all()


def test_consistency_factor_matches_gaussian_samples():
    z = np.random.default_rng(0).standard_normal(400_000)
    for function, c in (('huber', 1.345), ('tukey', 4.685)):
        u = robust_factor(z, function, c)
        assert consistency(function, c) == pytest.approx(np.mean(u * z * z) / np.mean(u), rel=0.01)
        assert consistency(function, c) < 1.0
    assert consistency('none', 0.0) == 1.0


def test_mad_scale_of_gaussian_noise_is_its_sigma_even_with_outliers():
    rng = np.random.default_rng(1)
    e = 2.0 * rng.standard_normal((20_000, 2))
    e[:1000, 1] = 1e3  # 5 % wild points
    mask = np.ones_like(e, dtype=bool)
    mask[:, 0] = np.arange(e.shape[0]) % 2 == 0  # half the samples weighted
    s = mad_scale(e, mask)
    assert s[0] == pytest.approx(2.0, rel=0.03)
    assert s[1] == pytest.approx(2.0 * 1.07, rel=0.04)  # the median moves by ~0.06 sigma with 5 % outliers
    assert np.isnan(mad_scale(e, np.zeros_like(mask))).all()


def test_noise_variance_scale_is_the_mean_square_in_configured_sigmas():
    rng = np.random.default_rng(2)
    e = rng.standard_normal((50_000, 2)) * np.array([3.0, 0.5])
    mask = np.ones_like(e, dtype=bool)
    scale = noise_variance_scale(e, mask, np.ones_like(e), 1.0)
    assert scale == pytest.approx([9.0, 0.25], rel=0.02)
    assert noise_variance_scale(e, np.zeros_like(mask), np.ones_like(e), 1.0) == pytest.approx([1.0, 1.0])


def test_moving_mean_over_weighted_samples_only():
    e = np.arange(10.0)[:, None]
    mask = np.ones((10, 1), dtype=bool)
    mask[4] = False
    got = moving_mean(e, mask, 1)[:, 0]
    want = [np.mean([x for x in range(max(i - 1, 0), min(i + 2, 10)) if x != 4]) for i in range(10)]
    assert got == pytest.approx(want)


def _residuals(n=2000, outliers=40, seed=3):
    rng = np.random.default_rng(seed)
    r = 0.5 * rng.standard_normal((n, 3))  # configured sigma 0.5
    r[:outliers] += 20.0  # wild points
    base = np.full((n, 3), 1.0 / 0.25)
    base[n // 2:n // 2 + 100, 2] = 0.0  # a zero-weight window
    return r, base


def test_tukey_reweighting_rejects_the_wild_points_and_keeps_zero_weights():
    r, base = _residuals()
    rw = Reweighting([base], 'tukey')
    assert rw.active and rw.tuning == 4.685
    rw.update([r])
    src = rw.sources[0]
    assert (src.factor[:40] == 0.0).all()
    assert (src.factor[40:] > 0.0).mean() > 0.999  # Gaussian samples beyond 4.685 sigma: ~3e-6
    assert (src.rejected() == 40).all() and (src.down_weighted() >= 40).all()
    assert (rw.weights()[0][base == 0.0] == 0.0).all()
    assert src.scale == pytest.approx(1.03, abs=0.08)  # MAD in configured sigmas (2 % outliers: +2.5 %)
    assert rw.update([r]) == 0.0  # same residuals, same weights


def test_huber_only_down_weights():
    r, base = _residuals()
    rw = Reweighting([base], 'huber')
    rw.update([r])
    f = rw.sources[0].factor
    assert f.min() > 0.0 and (f[:40] < DOWN_WEIGHTED).all()
    # Gaussian samples beyond c = 1.345: 18 % get a factor below 1, few below 0.5 (beyond 2.7 sigma).
    assert 0.15 < (f[40:, 0] < 1.0).mean() < 0.21


def test_estimated_noise_follows_the_residuals_and_robust_weighting_keeps_it_unbiased():
    r, base = _residuals()
    plain = Reweighting([base], 'none', noise='estimated')
    plain.update([r])
    assert plain.sources[0].variance_scale[0] > 30.0  # the wild points dominate a plain mean square
    clean = Reweighting([base[40:]], 'none', noise='estimated')
    clean.update([r[40:]])
    assert clean.sources[0].variance_scale == pytest.approx(1.0, abs=0.1)
    robust = Reweighting([base], 'tukey', noise='estimated')
    robust.update([r])
    assert robust.sources[0].variance_scale == pytest.approx(1.0, abs=0.1)
    sigma_used = 1.0 / np.sqrt(robust.weights()[0][100, 0] / robust.sources[0].factor[100, 0])
    assert sigma_used == pytest.approx(0.5 * np.sqrt(robust.sources[0].variance_scale[0]))


def test_a_source_that_opts_out_keeps_its_configured_weight():
    r, base = _residuals()
    rw = Reweighting([base, base], 'tukey', robust=[True, False])
    rw.update([r, r])
    assert (rw.weights()[1] == base).all() and (rw.sources[0].factor[:40] == 0.0).all()
    assert not Reweighting([base], 'tukey', robust=[False]).active
    assert not Reweighting([base]).active


def test_sustained_deviation_is_caught_by_the_local_mean():
    rng = np.random.default_rng(4)
    r = rng.standard_normal((3000, 1))
    r[1000:1100] += 1.5  # 1.5 sigma for 100 samples: no single sample stands out
    base = np.ones((3000, 1))
    per_sample = Reweighting([base], 'tukey')
    per_sample.update([r])
    local = Reweighting([base], 'tukey', halves=[25])
    local.update([r])
    inside = slice(1025, 1075)
    assert per_sample.sources[0].factor[inside].mean() > 0.7
    assert local.sources[0].factor[inside].max() == 0.0
    assert local.sources[0].factor[2000:].mean() > 0.8


def test_unknown_modes_are_refused():
    with pytest.raises(ValueError, match='unknown reweighting'):
        Reweighting([np.ones((3, 1))], 'cauchy')
