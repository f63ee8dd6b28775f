"""The closed loop's Gaussian stream: Philox4x32-10 against Random123's known answers, its keys against
numpy's SeedSequence, and its normals against the statistics they must have (fixed seeds, stated bounds)."""

import math

import numpy as np
import pytest
from scipy import stats

from biotrack.noise import philox
from biotrack.noise.pcg64 import seed_words

U = np.uint64

# Random123's kat_vectors, "philox4x32 10": counter (4 words), key (2 words), the block (4 words)
KNOWN_ANSWERS = [
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    ((0xFFFFFFFF,) * 4, (0xFFFFFFFF,) * 2, (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
    ((0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344), (0xA4093822, 0x299F31D0), (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1)),
]


@pytest.mark.parametrize("counter, key, block", KNOWN_ANSWERS)
def test_philox4x32_10_gives_random123s_known_answers(counter, key, block):
    assert tuple(int(w) for w in philox.philox4x32(*(U(c) for c in counter), *(U(k) for k in key))) == block


@pytest.mark.parametrize("seed, run", [(0, 0), (2026, 5), (2**70 + 3, 2**33 + 1)])
def test_a_runs_key_is_its_seedsequence_childs_first_two_words(seed, run):
    key = philox.run_key(seed_words(seed), run)
    expected = np.random.SeedSequence(seed, spawn_key=(run,)).generate_state(2, np.uint32)
    assert [int(k) for k in key] == [int(e) for e in expected]


def test_a_run_draws_the_same_rows_alone_as_in_any_batch():
    batch = philox.normal_rows(11, np.arange(40), 50)
    for run in (0, 17, 39):
        np.testing.assert_array_equal(philox.normal_rows(11, [run], 50)[0], batch[run])
    np.testing.assert_array_equal(philox.normal_rows(11, [5], 80)[0, :50], batch[5])  # a row does not depend on how many follow


def _documented_row(key, k):
    """Row k as the module's docstring defines it, from the Philox blocks, in plain Python with libm."""
    words = []
    for b in (0, 1):
        words += [int(w) for w in philox.philox4x32(U(k & 0xFFFFFFFF), U(k >> 32), U(b), U(0), U(key[0]), U(key[1]))]
    radii = [((((words[2 * j] << 32) | words[2 * j + 1]) >> 11) + 0.5) * 2.0**-53 for j in range(3)]
    spare = ((words[1] & 0x7FF) << 21) | ((words[3] & 0x7FF) << 10) | ((words[5] & 0x7FF) >> 1)
    turns = [(s + 0.5) * 2.0**-32 for s in (words[6], words[7], spare)]
    row = []
    for u, t in zip(radii, turns):
        r = math.sqrt(-2.0 * math.log(u))
        row += [r * math.cos(2.0 * math.pi * t), r * math.sin(2.0 * math.pi * t)]
    return row


@pytest.mark.parametrize("seed, run", [(0, 0), (2026, 7), (2**70 + 3, 2**33 + 1)])
def test_a_row_is_box_muller_of_the_documented_words(seed, run):
    key = philox.run_key(seed_words(seed), run)
    rows = philox.normal_rows(seed, [run], 40)[0]
    for k in (0, 1, 39):
        # libm's sin and cos of 2 pi t (rounded) against vmath's of the exact turn: within a few ulp of r
        np.testing.assert_allclose(rows[k], _documented_row(key, k), rtol=1e-14, atol=1e-14)


N_RUNS, N_ROWS = 2000, 250
DRAWS = philox.normal_rows(2026, np.arange(N_RUNS), N_ROWS)  # 3e6 normals
FLAT = DRAWS.ravel()


def test_the_moments_are_those_of_a_standard_normal():
    n = FLAT.size
    assert abs(FLAT.mean()) < 5 / np.sqrt(n)
    assert abs(FLAT.var() - 1) < 5 * np.sqrt(2 / n)
    assert abs(stats.skew(FLAT)) < 5 * np.sqrt(6 / n)
    assert abs(stats.kurtosis(FLAT)) < 5 * np.sqrt(24 / n)


def test_the_draws_pass_normality_tests_and_have_normal_tails():
    sample = FLAT[:500_000]
    assert stats.kstest(sample, "norm").pvalue > 1e-3
    assert stats.anderson(sample, "norm", method="interpolate").pvalue > 0.01
    beyond = np.mean(np.abs(FLAT) > 4.0)  # 6.3e-5 expected: some 190 of 3e6
    assert abs(beyond - 2 * stats.norm.sf(4.0)) < 5 * np.sqrt(2 * stats.norm.sf(4.0) / FLAT.size)
    assert np.abs(FLAT).max() < 7.0


def test_the_draws_are_independent_across_components_steps_and_runs():
    bound = 5 / np.sqrt(N_RUNS * (N_ROWS - 1))
    corr = np.corrcoef(DRAWS.reshape(-1, 6).T)  # the six components of a row
    assert np.abs(corr - np.eye(6)).max() < 5 / np.sqrt(N_RUNS * N_ROWS)
    lag = np.mean(DRAWS[:, 1:, :] * DRAWS[:, :-1, :], axis=(0, 1))  # step k against step k + 1
    assert np.abs(lag).max() < bound
    neighbours = np.mean(DRAWS[1:] * DRAWS[:-1], axis=(0, 1))  # run i against run i + 1, same step
    assert np.abs(neighbours).max() < 5 / np.sqrt((N_RUNS - 1) * N_ROWS)
    seeds = philox.normal_rows(2027, np.arange(N_RUNS), N_ROWS)  # seed s against seed s + 1
    assert abs(np.mean(seeds * DRAWS)) < 5 / np.sqrt(FLAT.size)
