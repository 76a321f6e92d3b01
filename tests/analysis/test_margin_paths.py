"""The fast margin paths against independent computations.

* Modal closed-loop sensitivities (``MODAL``: one sum over closed-loop poles per entry) against
  the return-difference path ``(I - K H(jw))^-1`` on the bundled configs' loops: every margin
  within 1e-8 relative (measured 7e-10; both are exact formulas, they differ by round-off
  amplified through the crossing and peak refinements).
* The closed-form top singular pair of 3 x 3 matrices against LAPACK's SVD (1e-12).
* The mu polish (damped Newton on log D for 3 x 3) against a generic optimizer of the D-scaled
  bound (scipy's Nelder-Mead on log D with numpy's SVD): never below the structured singular
  value's lower bound, and within 1e-9 relative of the optimizer's optimum (Nelder-Mead's
  tolerance; measured 4e-13). With a threshold, a bound is either polished fully or left above
  the full polish's value and under its threshold.
"""

import numpy as np
import pytest
import scipy.optimize
from conftest import ROOT

from schedgen.analysis.margins import compute as margins_compute
from schedgen.analysis.margins.mu import mu_polish, top_pair
from schedgen.analysis.margins.results import FIELDS
from schedgen.run import pipeline


_DESIGNED: dict = {}


def _designed(name):
    """(config, designs, margins on the default path) of a bundled config, made once per module:
    the tests compare margin paths on the same designs."""
    if name not in _DESIGNED:
        cfg = pipeline.load_config(ROOT / "configs" / name)
        designs = pipeline.design_envelope(pipeline.trim_envelope(cfg), cfg.design)
        _DESIGNED[name] = cfg, designs, pipeline.margins_envelope(designs, cfg.margins)
    return _DESIGNED[name]


@pytest.mark.parametrize("name", ["f16.toml", "aerosonde.toml"])
def test_modal_sensitivities_match_return_difference(name, monkeypatch):
    assert margins_compute.MODAL  # the default path is the modal one
    cfg, designs, fast = _designed(name)
    monkeypatch.setattr(margins_compute, "MODAL", False)
    slow = pipeline.margins_envelope(designs, cfg.margins)
    for a, b in zip(fast, slow):
        np.testing.assert_array_equal(a.stable, b.stable)
        np.testing.assert_array_equal(a.meets_requirements, b.meets_requirements)
        for field in FIELDS:
            x, y = getattr(a, field), getattr(b, field)
            np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=field)
            fin = np.isfinite(y)
            np.testing.assert_array_equal(x[~fin], y[~fin], err_msg=field)
            np.testing.assert_allclose(x[fin], y[fin], rtol=1e-8, atol=1e-12, err_msg=field)


def test_top_pair_matches_svd():
    rng = np.random.default_rng(3)
    M = rng.normal(size=(500, 3, 3)) + 1j * rng.normal(size=(500, 3, 3))
    M[:50] *= np.logspace(-6, 6, 50)[:, None, None]  # widely scaled
    s, g = top_pair(M)
    U, sv, Vh = np.linalg.svd(M)
    np.testing.assert_allclose(s, sv[:, 0], rtol=1e-12)
    np.testing.assert_allclose(g, np.abs(U[:, :, 0]) ** 2 - np.abs(Vh[:, 0, :]) ** 2, atol=1e-10)


@pytest.mark.parametrize("q", [3, 4])
def test_capped_mu_polish_reaches_the_optimal_scaling(q):
    rng = np.random.default_rng(7)
    M = rng.normal(size=(40, q, q)) + 1j * rng.normal(size=(40, q, q))
    M[:, 0, :] *= 30.0  # badly balanced rows: the scaling matters
    ours = mu_polish(M)
    for k in range(len(M)):
        def bound(x, Mk=M[k]):
            d = np.exp(np.r_[0.0, x])
            return np.linalg.svd(d[:, None] * Mk / d[None, :], compute_uv=False)[0]
        best = min((scipy.optimize.minimize(bound, x0, method="Nelder-Mead",
                                            options={"xatol": 1e-10, "fatol": 1e-14, "maxiter": 8000})
                    for x0 in (np.zeros(q - 1), np.log(np.abs(M[k, 1:, 1:]).sum(1) / np.abs(M[k, 0]).sum()))),
                   key=lambda r: r.fun).fun
        rho = np.abs(np.linalg.eigvals(M[k])).max()  # mu >= spectral radius for this structure
        assert ours[k] >= rho * (1 - 1e-12)
        assert ours[k] <= best * (1 + 1e-9), (k, ours[k], best)


def test_mu_polish_below_a_threshold_stops_under_it():
    rng = np.random.default_rng(11)
    M = rng.normal(size=(200, 3, 3)) + 1j * rng.normal(size=(200, 3, 3))
    M[:, 0, :] *= 30.0
    full = mu_polish(M)
    bar = full * rng.uniform(0.98, 1.02, size=full.size)
    part = mu_polish(M, below=bar)
    assert (part >= full * (1 - 1e-12)).all()  # an upper bound, never below the optimum
    stopped = part < bar
    np.testing.assert_allclose(part[~stopped], full[~stopped], rtol=1e-12)
    assert stopped.any() and (~stopped).any()


def test_points_with_ill_conditioned_modes_take_the_return_difference(monkeypatch):
    """Mixed batches: every other point flagged as ill-conditioned (as a defective closed loop
    would be) is evaluated by the return difference inside the modal path; same margins."""
    cfg, designs, plain = _designed("f16.toml")
    init = margins_compute._ClosedLoop.__init__

    def flagged(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self.good[::2] = False

    monkeypatch.setattr(margins_compute._ClosedLoop, "__init__", flagged)
    mixed = pipeline.margins_envelope(designs, cfg.margins)
    for a, b in zip(plain, mixed):
        for field in FIELDS:
            x, y = getattr(a, field), getattr(b, field)
            fin = np.isfinite(x)
            np.testing.assert_array_equal(np.isfinite(y), fin, err_msg=field)
            np.testing.assert_allclose(y[fin], x[fin], rtol=1e-8, atol=1e-12, err_msg=field)


def _with_singular_values(rng, s, complex_=True):
    """A (len(s) x len(s)) matrix U diag(s) W^H with Haar-like unitary U, W (from QR)."""
    k = len(s)
    def unitary():
        Z = rng.normal(size=(k, k)) + (1j * rng.normal(size=(k, k)) if complex_ else 0.0)
        return np.linalg.qr(Z)[0]
    return unitary() @ np.diag(s) @ unitary().conj().T


def test_modal_condition_test_matches_the_svd():
    """compute._well_conditioned against numpy's SVD condition number (the oracle): the same
    good/bad split for condition numbers from 1 to 1e9, straddling the limit within 0.1 %
    (where only the SVD can decide) and an exactly singular matrix in the batch; and the
    inverse of each good matrix bit for bit, the identity elsewhere."""
    rng = np.random.default_rng(3)
    nz, limit = 7, 1e6
    conds = np.r_[np.geomspace(1.0, 1e9, 40), limit * np.array([0.999, 1.001, 0.5, 2.0, 14.0, 0.49])]
    V = np.stack([_with_singular_values(rng, np.geomspace(1.0, 1.0 / c, nz)) for c in conds])
    good, Vi = margins_compute._well_conditioned(V, limit)
    expected = np.linalg.cond(V) < limit
    np.testing.assert_array_equal(good, expected)
    assert expected.any() and (~expected).any()
    np.testing.assert_array_equal(Vi[good], np.linalg.inv(V[good]))
    np.testing.assert_array_equal(Vi[~good], np.broadcast_to(np.eye(nz), Vi[~good].shape))
    # an exactly singular matrix makes the batched inverse fail: the SVD decides everywhere
    Vs = V.copy()
    Vs[0] = 0.0
    good_s, Vi_s = margins_compute._well_conditioned(Vs, limit)
    np.testing.assert_array_equal(good_s, np.linalg.cond(Vs) < limit)
    np.testing.assert_array_equal(Vi_s[good_s], np.linalg.inv(Vs[good_s]))
