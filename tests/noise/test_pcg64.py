"""The compiled per-run streams are numpy's: SeedSequence(seed, spawn_key=(i,)) -> PCG64 -> standard_normal."""

import numpy as np
import pytest

from biotrack.noise import pcg64 as rng
from biotrack.noise.streams import run_generator


@pytest.mark.parametrize("seed", [0, 1, 12345, 2**32 - 1, 2**32 + 7, 2**70 + 3])
def test_generator_states_equal_numpy_seeding(seed):
    runs = [0, 1, 2, 999, 2**31 + 5, 2**32 + 1, 2**40]
    states = rng.run_states(seed, runs)
    for run, words in zip(runs, states):
        expected = np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(run,))).state["state"]
        assert (int(words[0]) << 64) | int(words[1]) == expected["state"]
        assert (int(words[2]) << 64) | int(words[3]) == expected["inc"]


def test_standard_normals_equal_numpy_bit_for_bit_tails_included():
    draws = rng.standard_normals(7, [0, 5, 2**33], 300_000)
    for row, run in zip(draws, [0, 5, 2**33]):
        assert np.array_equal(row, run_generator(7, run).standard_normal(300_000))
    # the ziggurat's rare branches ran: the tail beyond r = 3.654 and the wedges
    assert np.abs(draws).max() > 3.7


def test_bad_seeds_are_refused():
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="seed must be an integer >= 0"):
            rng.seed_words(bad)
