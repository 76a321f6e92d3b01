"""Batched CasADi evaluation through a FunctionBuffer (envelope.trim._Batched) against CasADi's
own call with DM conversion: the same function, so the numbers must agree bit for bit (values,
NaN, signed zeros, structural zeros of a sparse Jacobian) in the same ``(rows, n * cols)`` layout."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from schedgen import models
from schedgen.envelope.trim import _Batched, functions


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))


@pytest.mark.parametrize("name", ["evaluate", "residual", "build", "outputs"])
def test_trim_functions_bit_identical(name):
    b = getattr(functions(models.load("f16")), name)
    rng = np.random.default_rng(1)
    for n in (1, 5, 64):
        args = [rng.normal(size=(n, b.fn.size1_in(i))) for i in range(b.fn.n_in())]
        args[0][0, 0] = np.nan  # a NaN input propagates identically
        new, old = b(*args), b._call_dm(n, tuple(args))
        assert len(new) == len(old)
        assert all(_same(x, y) and x.flags.c_contiguous for x, y in zip(new, old))


def test_sparse_output_and_non_contiguous_input():
    x = ca.SX.sym("x", 3)
    y = ca.SX.sym("y", 2)
    f = ca.Function("f", [x, y], [ca.vertcat(x[0] * y[1], -x[2]), ca.jacobian(ca.vertcat(x[0] ** 2, x[1] * y[0], 0 * x[2]), x)])
    assert not f.sparsity_out(1).is_dense()
    b = _Batched(f)
    X = np.asfortranarray(np.arange(12.0).reshape(4, 3) - 5.0)  # not C-ordered
    Y = np.array([[1.0, -0.0], [2.0, 3.0], [0.0, 1.0], [-1.0, 2.0]])
    new, old = b(X, Y), b._call_dm(4, (X, Y))
    assert all(_same(p, q) for p, q in zip(new, old))
    assert new[1].shape == (3, 12)


def test_pieces_match_one_map_and_either_call_order():
    """A batch padded up to a cached map size evaluates each column as one
    map of the whole batch evaluates it, bit for bit, whichever call comes first."""
    b = functions(models.load("f16")).evaluate
    rng = np.random.default_rng(2)
    for n in (3, 100, 127):
        args = [rng.normal(size=(n, b.fn.size1_in(i))) for i in range(b.fn.n_in())]
        old = b._call_dm(n, tuple(args))  # a map of size n first, then the pieces
        new = b(*args)
        assert all(_same(x, y) for x, y in zip(new, old))
    assert 104 in b._maps and 100 not in b._maps  # 100 rows: a map of 104 (three significant bits)


def test_results_are_fresh_arrays_though_the_buffers_are_reused():
    """Each size's input and output buffers are reused: a result must not change when the same
    function is called again (n = 1 included, where a transposed (1, k) block is contiguous)."""
    b = functions(models.load("f16")).residual
    rng = np.random.default_rng(4)
    for n in (1, 7):
        args = [rng.normal(size=(n, b.fn.size1_in(i))) for i in range(b.fn.n_in())]
        first = b(*args)
        kept = [a.copy() for a in first]
        b(*[a + 1.0 for a in args])
        assert all(_same(a, k) for a, k in zip(first, kept))
