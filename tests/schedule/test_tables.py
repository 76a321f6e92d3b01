"""Hole filling: the nearest-designed-node search (both of its paths: every pair measured in
blocks, and the k-d tree of large grids, forced here by ``BRUTE_PAIRS = 0``) against a
brute-force oracle.

Oracle: for every hole, all designed nodes are scanned (squared grid-index distances, integers,
so exact) and the lowest C-order index among the nearest is taken, the rule the lookup documents.
Exact equality is required: the answer is an index.
"""

import numpy as np
import pytest

from schedgen.schedule import tables
from schedgen.schedule.tables import nearest_source


def brute_force(designed: np.ndarray) -> np.ndarray:
    shape = designed.shape
    idx = np.indices(shape).reshape(len(shape), -1).T
    flat = designed.ravel()
    good = np.flatnonzero(flat)
    if good.size == 0:
        return np.full(shape, -1, dtype=np.intp)
    src = np.arange(flat.size)
    for k in np.flatnonzero(~flat):
        d2 = ((idx[good] - idx[k]) ** 2).sum(axis=1)
        src[k] = good[d2 == d2.min()].min()
    return src.reshape(shape)


@pytest.fixture(params=["pairs", "kdtree"], autouse=True)
def path(request, monkeypatch):
    if request.param == "kdtree":
        monkeypatch.setattr(tables, "BRUTE_PAIRS", 0)
    return request.param


@pytest.mark.parametrize("shape", [(1, 1), (5, 7), (30, 1), (17, 23), (3, 4, 5), (4, 3, 2, 3), (60, 60)])  # 60 x 60: several blocks
@pytest.mark.parametrize("fraction", [0.0, 0.03, 0.3, 0.8, 1.0])
def test_nearest_source_matches_brute_force(shape, fraction):
    rng = np.random.default_rng(hash((shape, fraction)) % 2**32)
    designed = rng.random(shape) < fraction
    assert np.array_equal(nearest_source(designed), brute_force(designed))


def test_ties_beyond_the_first_candidates_go_to_the_lowest_index():
    # a hole equidistant from many designed nodes (a ring of radius 5: 12 lattice points at
    # squared distance 25), more than the search's first candidates
    designed = np.zeros((21, 21), bool)
    c = 10
    for i in range(21):
        for j in range(21):
            if (i - c) ** 2 + (j - c) ** 2 == 25:
                designed[i, j] = True
    assert designed.sum() == 12
    src = nearest_source(designed)
    assert src[c, c] == np.flatnonzero(designed.ravel())[0]
    assert np.array_equal(src, brute_force(designed))
