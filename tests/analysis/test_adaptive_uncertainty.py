"""Scenario uncertainty: the inputs the aircraft sees and the sensor noise (independent hand computation)."""

import numpy as np

from schedgen.analysis.simulate.uncertainty import Uncertainty, input_map, noise_samples, parse_uncertainty
from schedgen.models import load


def test_input_map_scales_deviations_and_adds_matched_terms():
    model = load("f16")
    S, IN = list(model.states), list(model.inputs)
    driven = [IN.index("aileron"), IN.index("rudder")]
    unc = parse_uncertainty({"effectiveness": {"aileron": 0.3}, "matched": {"aileron": {"p": 2.5, "abs(beta)*p": 20.0},
                                                                            "rudder": {"beta": -4.0}}},
                            "u", model, ["aileron", "rudder"])
    f = input_map(model, driven, unc)
    rng = np.random.default_rng(1)
    x, u, uo = rng.normal(size=model.nx), rng.normal(size=model.nu), rng.normal(size=model.nu)
    got = np.asarray(f(x, u, uo)).ravel()
    want = u.copy()
    b, p = x[S.index("beta")], x[S.index("p")]
    ia, ir = IN.index("aileron"), IN.index("rudder")
    want[ia] = uo[ia] + 0.3 * (u[ia] - uo[ia] + 2.5 * p + 20.0 * abs(b) * p)
    want[ir] = uo[ir] + 1.0 * (u[ir] - uo[ir] - 4.0 * b)
    assert np.allclose(got, want, rtol=0, atol=1e-14)


def test_noise_is_bounded_seeded_and_only_where_asked():
    model = load("f16")
    unc = Uncertainty(noise={"p": 0.01, "beta": 0.002}, seed=7)
    nx, ny = noise_samples(unc, model, 3, 200)
    nx2, _ = noise_samples(unc, model, 3, 200)
    assert np.array_equal(nx, nx2)  # deterministic
    S = list(model.states)
    assert np.abs(nx[..., S.index("p")]).max() <= 0.01 and np.abs(nx[..., S.index("p")]).max() > 0.009
    others = [i for i, s in enumerate(S) if s not in ("p", "beta")]
    assert (nx[..., others] == 0).all()
    assert noise_samples(Uncertainty(), model, 3, 10) is None
