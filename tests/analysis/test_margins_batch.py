"""A point's margins do not depend on the points that share its batch, delays included.

With ``[margins.delays]`` every response goes through the return difference (``_Loop.responses``
and ``channel_response``), evaluated on flat (point, frequency) arrays whose length grows with the
batch. numpy evaluates ``x * f()`` in ``f()``'s temporary buffer, as ``f() * x``, once that
temporary is 256 KiB or more (temporary elision), and a complex product can round differently
with its operands swapped: the same point's responses then differed in the last bit between a
large batch and a small one, and so did its disk margins (about 3e-16 relative). The oracle is
the point computed alone (a batch of one, whose arrays stay far below the elision threshold):
equal bit for bit, no tolerance.
"""

import numpy as np
import scipy.linalg as sla

from schedgen.analysis.margins import Dynamics, MarginsSpec, compute_margins
from schedgen.analysis.margins.frequency import channel_response
from schedgen.analysis.margins.results import FIELDS


def _lqr_pi(A, B, C):
    n, m = B.shape
    p = C.shape[0]
    At = np.block([[A, np.zeros((n, p))], [C, np.zeros((p, p))]])
    Bt = np.vstack([B, np.zeros((p, m))])
    P = sla.solve_continuous_are(At, Bt, np.diag(np.r_[np.ones(n), 10.0 * np.ones(p)]), np.eye(m))
    K = Bt.T @ P
    return K[:, n:], K[:, :n]


def _lateral(N, seed):
    """Random lateral-like loops (3 states, 2 inputs), as tests/analysis/test_margin_kernel.py."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(N):
        s = rng.uniform(0.5, 2.0)
        A = np.array([[-0.3 * s, 0.05, -1.0], [-8.0 * s, -2.0 * s, 0.6], [3.0 * s, -0.05, -0.4 * s]])
        A += 0.1 * rng.normal(size=A.shape)
        B = np.array([[0.0, 0.03], [-10.0 * s, 1.5], [-0.5, -4.0 * s]]) * rng.uniform(0.5, 2.0, (1, 2))
        C = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
        out.append((A, B, C, np.zeros((2, 2)), *_lqr_pi(A, B, C)))
    return [np.stack(x) for x in zip(*out)]


def test_channel_response_does_not_depend_on_the_batch_length():
    coef = np.array([[3600.0, 84.0, 1.0], [20.0, 1.0, 0.0]])
    tau = np.array([0.02, 0.03])
    w = np.geomspace(1e-2, 3e3, 20001)  # (20001, 2) complex: 640 KiB, above numpy's elision size
    whole = channel_response(coef, tau, w, True)
    parts = np.concatenate([channel_response(coef, tau, w[s : s + 7], True) for s in range(0, w.size, 7)])
    np.testing.assert_array_equal(whole, parts)


def test_delay_margins_of_a_batch_are_those_of_each_point_alone():
    N = 40  # ~240 frequencies a point: the batch's flat arrays exceed the elision size, one point's do not
    arrs = _lateral(N, seed=3)
    spec = MarginsSpec(actuators={"aileron": Dynamics("second_order", natural_frequency=40.0, damping=0.5),
                                  "rudder": Dynamics("first_order", time_constant=0.05)},
                       delays={"aileron": 0.02, "rudder": 0.02})
    names = (["aileron", "rudder"], ["beta", "p", "r"])
    whole = compute_margins(*arrs, *names, spec)
    assert whole.stable.sum() >= N // 2  # the comparison covers margins, not only unstable zeros
    for i in range(N):
        one = compute_margins(*(a[i : i + 1] for a in arrs), *names, spec)
        for field in (*FIELDS, "stable"):
            np.testing.assert_array_equal(np.asarray(getattr(one, field))[0], np.asarray(getattr(whole, field))[i],
                                          err_msg=f"point {i} {field}")
