"""The gust against the Ornstein-Uhlenbeck formulas (issue 17 item 1, gusts).

Convention (the one `pvtol_design.model.environment` documents): d is an OU process with
E[d(t) d(t + s)] = sigma^2 exp(-|s| / T); its two-sided power spectral density in angular
frequency, S(omega) = int E[d(t) d(t + s)] e^{-i omega s} ds = 2 sigma^2 T / (1 + (omega T)^2),
integrates to the variance as int S(omega) d omega / (2 pi) = sigma^2. A two-sided density
per hertz P(f) (scipy.signal.welch with return_onesided=False) is the same function,
P(f) = S(2 pi f), since int P df = sigma^2. `Gust.psd` is S(0) = 2 sigma^2 T: the
intensity W of the white noise E[w(t) w(s)] = W delta(t - s) that a Kalman filter takes for
the gust, whose two-sided PSD is the constant W.

Every draw is from a seeded Generator, so the tests are deterministic; the tolerances are
from the estimators' sampling distributions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from pvtol_design.model.environment import Gust

K_SIGMA = 5.0  # a two-sided 5-sigma event: probability 5.7e-7


def ou_psd(f, sigma, tc):
    """Two-sided OU PSD per hertz at frequency f [Hz]: S(omega = 2 pi f)."""
    return 2 * sigma**2 * tc / (1 + (2 * math.pi * f * tc) ** 2)


@pytest.mark.parametrize("stationary", [True, False])
def test_the_start_distribution_and_the_variance_growth(stationary):
    """Stationary start: d(0) ~ N(0, sigma^2) per channel, so d(t) has variance sigma^2 at
    every t. Start at rest: d(0) = 0 exactly and Var d(k h) = sigma^2 (1 - a^{2k}),
    a = exp(-h / T) (the OU transition from 0). Over n = 20000 runs a sample variance
    s^2 of normal draws has sd Var sqrt(2 / n); the sample mean has sd sqrt(Var / n)."""
    sigma = np.array([0.3, 0.2, 0.05])
    tc, h, n = 0.8, 0.1, 20000
    path = Gust(tuple(sigma), tc, stationary_start=stationary).path(30, h, np.random.default_rng(17), n_runs=n)
    a = math.exp(-h / tc)
    if not stationary:
        assert np.all(path[0] == 0.0)
    for k in (0, 1, 5, 30):
        expected = sigma**2 * (1.0 if stationary else 1 - a ** (2 * k))
        if expected[0] == 0:
            continue
        var = np.mean(path[k] ** 2, axis=1)  # the mean is 0: about it
        assert np.all(np.abs(var - expected) <= K_SIGMA * expected * math.sqrt(2 / n)), (k, var / expected)
        assert np.all(np.abs(path[k].mean(axis=1)) <= K_SIGMA * np.sqrt(expected / n))


def test_the_one_step_transition_is_the_ou_law():
    """Given d_k, d_{k+1} = a d_k + sigma sqrt(1 - a^2) xi: regressing d_{k+1} on d_k over
    n pairs gives the slope a (sd sqrt((1 - a^2) / n)) and the residual variance
    sigma^2 (1 - a^2) (sd that times sqrt(2 / n)). A large step h = 0.3 T, so that an Euler
    scheme (slope 1 - h / T = 0.7 vs a = 0.741, residual variance 2 sigma^2 h / T = 0.6 vs
    0.451 sigma^2) fails."""
    sigma, tc, h = 0.4, 1.0, 0.3
    path = Gust((sigma, sigma, sigma), tc).path(200, h, np.random.default_rng(5), n_runs=400)[:, 0, :]
    before, after = path[:-1].ravel(), path[1:].ravel()
    n = before.size
    a = math.exp(-h / tc)
    slope = np.sum(before * after) / np.sum(before**2)
    resid = np.var(after - slope * before)
    assert abs(slope - a) <= K_SIGMA * math.sqrt((1 - a**2) / n)
    assert abs(resid - sigma**2 * (1 - a**2)) <= K_SIGMA * sigma**2 * (1 - a**2) * math.sqrt(2 / n)


def test_the_psd_is_the_ou_formula_with_its_factor():
    """Welch (Hann window, one segment per run of N = 4096 steps of h = 0.05 s, two-sided,
    per hertz) averaged over R = 3 x 400 independent paths (three channels of the same
    intensity, 400 runs), positive frequencies, against 2 sigma^2 T / (1 + (2 pi f T)^2),
    in bands of M bins. Variance: each run's periodogram bin is S chi^2_2 / 2 (relative
    variance 1) and the runs are independent, so a bin's average has relative sd 1 / sqrt(R);
    the Hann window correlates the periodograms of bins 1 and 2 apart by (2/3)^2 and (1/6)^2,
    so the mean of the ratios over M adjacent bins has relative sd
    sqrt((1 + 2 (4/9 + 1/36)) / (M R)). Bias: the sampled process's spectrum is the OU's
    aliased, S_d(f) = sum_n S(f + n / h); the window smooths over ~2 bins (1e-3 of the
    corner frequency 1 / (2 pi T)): both bounded below by the exact AR(1) spectrum's
    distance from S over the band (computed) plus 1e-3.
    """
    sigma, tc, h, n_steps = 0.6, 1.0, 0.05, 4096
    gust = Gust((sigma, sigma, sigma), tc)
    path = gust.path(n_steps - 1, h, np.random.default_rng(2024), n_runs=400).reshape(n_steps, -1)
    runs = path.shape[1]
    freqs, p = scipy.signal.welch(path, fs=1 / h, window="hann", nperseg=n_steps, noverlap=0,
                                  return_onesided=False, detrend=False, axis=0)
    p = p.mean(axis=1)
    a = math.exp(-h / tc)
    exact_discrete = h * sigma**2 * (1 - a**2) / np.abs(1 - a * np.exp(-2j * math.pi * freqs * h)) ** 2
    correlation = 1 + 2 * (4 / 9 + 1 / 36)
    for low, high in ((0.005, 0.03), (0.1, 0.2), (0.3, 0.6)):
        band = (freqs >= low) & (freqs <= high)
        m = int(band.sum())
        ratio = p[band] / ou_psd(freqs[band], sigma, tc)
        bias = float(np.max(np.abs(exact_discrete[band] / ou_psd(freqs[band], sigma, tc) - 1))) + 1e-3
        assert bias < 0.01
        tol = K_SIGMA * math.sqrt(correlation / (m * runs)) + bias
        assert abs(ratio.mean() - 1) <= tol, (low, high, ratio.mean(), tol)
    # the low-frequency level is Gust.psd(): 2 sigma^2 T, the white-noise intensity
    low = (freqs >= 0.005) & (freqs <= 0.03)
    level = np.mean(p[low] * (1 + (2 * math.pi * freqs[low] * tc) ** 2))
    np.testing.assert_allclose(gust.psd(), 2 * sigma**2 * tc * np.eye(3), rtol=1e-15)
    assert abs(level / gust.psd()[0, 0] - 1) <= K_SIGMA * math.sqrt(correlation / (int(low.sum()) * runs)) + 0.01
    # The PSD integrates to the variance sigma^2 (two-sided, per hertz; aliasing moves power
    # but keeps the total). The integral is each run's Hann-weighted mean square: for an AR(1)
    # its relative variance is 2 (1 + a^2) / ((1 - a^2) n_eff), n_eff = (sum w^2)^2 / sum w^4
    # the window's effective length, and the R runs average it.
    w = scipy.signal.get_window("hann", n_steps)
    n_eff = np.sum(w**2) ** 2 / np.sum(w**4)
    sd = math.sqrt(2 * (1 + a**2) / ((1 - a**2) * n_eff * runs))
    assert abs(np.sum(p) * (freqs[1] - freqs[0]) / sigma**2 - 1) <= K_SIGMA * sd


def test_one_intensity_means_both_forces_and_no_torque():
    gust = Gust(0.3, 2.0)
    assert gust.intensity == (0.3, 0.3, 0.0)
    np.testing.assert_allclose(gust.psd(), np.diag([2 * 0.09 * 2.0, 2 * 0.09 * 2.0, 0.0]), rtol=1e-15)
