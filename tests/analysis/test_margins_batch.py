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
from random_loops import loops

from schedgen.analysis.margins import Dynamics, MarginsSpec, compute_margins
from schedgen.analysis.margins.frequency import channel_response
from schedgen.analysis.margins.results import FIELDS


def test_channel_response_does_not_depend_on_the_batch_length():
    coef = np.array([[3600.0, 84.0, 1.0], [20.0, 1.0, 0.0]])
    tau = np.array([0.02, 0.03])
    w = np.geomspace(1e-2, 3e3, 20001)  # (20001, 2) complex: 640 KiB, above numpy's elision size
    whole = channel_response(coef, tau, w, True)
    parts = np.concatenate([channel_response(coef, tau, w[s : s + 7], True) for s in range(0, w.size, 7)])
    np.testing.assert_array_equal(whole, parts)


def test_delay_margins_of_a_batch_are_those_of_each_point_alone():
    N = 40  # ~240 frequencies a point: the batch's flat arrays exceed the elision size, one point's do not
    arrs = loops(N, seed=3, pitch=False)[0]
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
