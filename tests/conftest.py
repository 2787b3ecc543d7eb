"""Shared test helpers, and the hypothesis profile.

Property tests draw the same examples on every run (``derandomize``), so that CI
passes or fails on the code, not on the draw; ``HYPOTHESIS_PROFILE=explore``
draws fresh examples (and more of them) to hunt for new failures.
"""

import os

import numpy as np
from hypothesis import settings

settings.register_profile("repeatable", derandomize=True)
settings.register_profile("explore", max_examples=500)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))


def assert_same_contacts(found, expected, label=""):
    """Pairs, offsets and distances identical to the bit."""
    assert found.pairs.dtype == np.int64 and found.pairs.ndim == 2 and found.pairs.shape[1] == 2
    assert found.pairs.shape == expected.pairs.shape, (
        f"{label}: {len(found)} pairs found, {len(expected)} expected")
    np.testing.assert_array_equal(found.pairs, expected.pairs, err_msg=label)
    np.testing.assert_array_equal(found.offsets, expected.offsets, err_msg=label)
    np.testing.assert_array_equal(found.distances, expected.distances, err_msg=label)
