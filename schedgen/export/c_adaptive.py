"""export-c: the adaptive augmentation of a loop in C (chapter 30.5; :mod:`schedgen.schedule.adaptive_law`).

For a loop with ``/design/<loop>/adaptive`` data the header also holds the law's scheduled
matrices as tables (``A``, ``B`` of the servo system 30.81; ``WB`` = ``P B`` or ``P_nu^-1 B``;
``L`` = 0 or ``L_nu``; ``theta_max``; ``e0``), their multilinear lookup
``<prefix>_<loop>_lookup_adaptive`` (same clamping and hole filling as the gains), the adaptive
state (``Theta`` is a state, never a table) and

.. code-block:: c

    typedef struct { double theta[N_phi * m], x_m[n]; int started; } <prefix>_<loop>_adaptive;
    static inline void <prefix>_<loop>_adaptive_init(<prefix>_<loop>_adaptive *a);
    static inline int <prefix>_<loop>_step_adaptive(<prefix>_<loop>_state *s, <prefix>_<loop>_adaptive *a, ...);

the baseline step with ``u = u_bl - Theta^T Phi`` before the limits and, in the same sample,
``Theta`` advanced by :func:`schedgen.design.adaptive.theta_step` (forward Euler of the projected,
dead-zoned, modified law, then the radial clip) and ``x_m`` by the controller-consistent sampled
reference model of :class:`schedgen.schedule.adaptive_law.AdaptiveAugmentation`: what the
Python augmentation computes, operation for operation.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from schedgen.export.c_text import comment_text

__all__ = ["AD_FIELDS", "adaptive_tables", "adaptive_hook"]

#: Tables of the adaptive law, in argument order of ``<prefix>_<loop>_lookup_adaptive``.
AD_FIELDS: tuple[str, ...] = ("A", "B", "WB", "L", "theta_max", "e0")


def _node_tables(tables: Any) -> dict[str, np.ndarray]:
    """The mode's law matrices per node, filled at holes (as the Python lookup's table)."""
    L = tables.loop
    mode = str(tables.attrs.get("mode", "mrac"))
    out = {"A": L.filled_nodes("A"), "B": L.filled_nodes("B"), "theta_max": L.filled_nodes("theta_max"),
           "e0": L.filled_nodes("e0")}
    out["WB"] = L.filled_nodes("PB" if mode == "mrac" else "Pnu_inv_B")
    out["L"] = np.zeros_like(L.filled_nodes("L_nu")) if mode == "mrac" else L.filled_nodes("L_nu")
    return out


def adaptive_tables(lp: str, tables: Any, n_nodes: int, num: Any) -> tuple[list[str], dict[str, int]]:
    """Designed mask and tables of the adaptive law (C lines) and the per-node widths."""
    vals = _node_tables(tables)
    widths = {k: int(np.prod(vals[k].shape[len(tables.loop.designed.shape):])) for k in AD_FIELDS}
    mask = ", ".join(str(int(v)) for v in tables.loop.designed.ravel())
    out = [f"/* adaptive law tables (mode {comment_text(tables.attrs.get('mode'))}): 1 where the node has adaptive design data */",
           f"static const unsigned char {lp}_ad_designed[{n_nodes}] = {{{mask}}};"]
    for k in AD_FIELDS:
        rows = vals[k].reshape(n_nodes, widths[k])
        out.append(f"static const double {lp}_ad_{k}[{n_nodes}][{widths[k]}] = {{")
        out.append(",\n".join("    {" + ", ".join(num(v) for v in row) + "}" for row in rows))
        out.append("};")
    return out, widths


def _zoh_helper(lp: str, qmax: int) -> list[str]:
    """``Phi = e^{A dt}``, ``Gam`` of ``(A, B)`` (na x na, na x nb), as schedgen.schedule.controller.zoh."""
    return [f"static inline void {lp}_ad_zoh(int na, int nb, const double *A, const double *B, double dt, double *Phi, double *Gam)",
            "{",
            f"    double M[{qmax}][{qmax}], X[{qmax}][{qmax}], E[{qmax}][{qmax}], W[{qmax}][{qmax}], norm = 0.0;",
            "    int q = na + nb, i, j, k, jt, sq = 0;",
            "    for (i = 0; i < q; ++i) for (j = 0; j < q; ++j) M[i][j] = 0.0;",
            "    for (i = 0; i < na; ++i) {",
            "        for (j = 0; j < na; ++j) M[i][j] = A[i * na + j] * dt;",
            "        for (j = 0; j < nb; ++j) M[i][na + j] = B[i * nb + j] * dt;",
            "    }",
            "    for (j = 0; j < q; ++j) { double c = 0.0; for (i = 0; i < q; ++i) c += fabs(M[i][j]); if (c > norm) norm = c; }",
            "    if (norm > 0.5) sq = (int)ceil(log2(norm / 0.5));",
            "    for (i = 0; i < q; ++i) for (j = 0; j < q; ++j) { X[i][j] = M[i][j] / pow(2.0, sq); E[i][j] = (i == j); }",
            "    for (jt = 16; jt >= 1; --jt) {",
            "        for (i = 0; i < q; ++i) for (j = 0; j < q; ++j) {",
            "            double v = 0.0; for (k = 0; k < q; ++k) v += X[i][k] * E[k][j]; W[i][j] = (i == j) + v / jt;",
            "        }",
            "        for (i = 0; i < q; ++i) for (j = 0; j < q; ++j) E[i][j] = W[i][j];",
            "    }",
            "    for (k = 0; k < sq; ++k) {",
            "        for (i = 0; i < q; ++i) for (j = 0; j < q; ++j) {",
            "            double v = 0.0; int l; for (l = 0; l < q; ++l) v += E[i][l] * E[l][j]; W[i][j] = v;",
            "        }",
            "        for (i = 0; i < q; ++i) for (j = 0; j < q; ++j) E[i][j] = W[i][j];",
            "    }",
            "    for (i = 0; i < na; ++i) {",
            "        for (j = 0; j < na; ++j) Phi[i * na + j] = E[i][j];",
            "        for (j = 0; j < nb; ++j) Gam[i * nb + j] = E[i][na + j];",
            "    }",
            "}", ""]


def adaptive_state(lp: str, tables: Any, L: Any) -> list[str]:
    """The adaptive state struct, its init and the ZOH helper."""
    m, p, n_p = len(L.inputs), len(L.outputs), len(L.states)
    n = p + n_p
    nphi = len(tables.regressor)
    return [f"/* adaptive state of loop '{comment_text(L.name)}': Theta (row-major, regressor entry x input) and the reference model */",
            "typedef struct {",
            f"    double theta[{nphi * m}];  /* Phi entries {comment_text(', '.join(tables.regressor))} x inputs {comment_text(', '.join(L.inputs))} */",
            f"    double x_m[{n}];",
            "    int started;",
            f"}} {lp}_adaptive;", "",
            f"static inline void {lp}_adaptive_init({lp}_adaptive *a)", "{",
            "    int k;",
            f"    for (k = 0; k < {nphi * m}; ++k) a->theta[k] = 0.0;  /* Theta(0) = 0: the baseline exactly */",
            f"    for (k = 0; k < {n}; ++k) a->x_m[k] = 0.0;",
            "    a->started = 0;", "}", ""] + _zoh_helper(lp, n + m)


def adaptive_hook(lp: str, tables: Any, L: Any, axes: list[str], num: Any) -> list[str]:
    """C lines inserted in the step after the baseline input ``ub`` is formed (before the limits)."""
    m, p, n_p = len(L.inputs), len(L.outputs), len(L.states)
    n = p + n_p
    a = tables.attrs
    mode = str(a.get("mode", "mrac"))
    mod, sg = str(a.get("modification", "none")), float(a.get("sigma", 0.0))
    sigma, e_sigma = (sg if mod == "sigma" else 0.0), (sg if mod == "e" else 0.0)
    delta, eps = float(a.get("deadzone_delta", 0.5)), float(a.get("projection_epsilon", 0.1))
    gamma = np.asarray(tables.gamma, float)
    nphi = gamma.size
    terms = [t for t in str(a["regressor"]).split(",") if t]
    ph: list[str] = []
    k = 0
    for t in terms:
        if t == "state":
            ph += [f"        ph[{k + i}] = x[{i}];" for i in range(n)]
            k += n
        elif t == "bias":
            ph.append(f"        ph[{k}] = 1.0;")
            k += 1
        elif t == "feedforward":
            ph += [f"        ph[{k + i}] = uff[{i}];" for i in range(m)]
            k += m
        else:  # abs(a)*b
            sa, sb = t[4:].split(")*")
            ia, ib = p + list(L.states).index(sa), p + list(L.states).index(sb)
            ph.append(f"        ph[{k}] = fabs(x[{ia}]) * x[{ib}];")
            k += 1
    assert k == nphi, (k, nphi)
    g = ", ".join(num(v) for v in gamma)
    o = ["    /* adaptive augmentation (schedgen.schedule.adaptive_law): u = u_bl - Theta^T Phi, then Theta, x_m advance */",
         "    {",
         f"        static const double gam[{nphi}] = {{{g}}};",
         f"        double aA[{n * n}], aB[{n * m}], aWB[{n * m}], aL[{n * n}], tmax[{m}], e0[1];",
         f"        double x[{n}], Ks[{m * n}], uff[{m}], ph[{nphi}], term[{m}], ee[{n}], ua[{m}], um[{m}], xmn[{n}];",
         f"        double Ap[{n_p * n_p}], Bp[{n_p * m}], Php[{n_p * n_p}], Gmp[{n_p * m}];",
         f"        double F[{n * n}], G[{n * m}], FL[{n * n}], GL[{n * m}], ewb[{m}], nwb = 0.0, en = 0.0, sig, mu;",
         "        int ai, aj, ak;",
         f"        {lp}_lookup_adaptive({', '.join(axes)}, aA, aB, aWB, aL, tmax, e0);",
         f"        for (ai = 0; ai < {p}; ++ai) x[ai] = s->e_yI[ai];",
         f"        for (ai = 0; ai < {n_p}; ++ai) x[{p} + ai] = x_p[ai] - x_trim[ai];",
         f"        for (ai = 0; ai < {m}; ++ai) for (aj = 0; aj < {n}; ++aj)",
         f"            Ks[ai * {n} + aj] = aj < {p} ? K_I[ai * {max(p, 1)} + aj] : K_Px[ai * {max(n_p, 1)} + aj - {p}];",
         f"        for (ai = 0; ai < {m}; ++ai) {{",
         "            double v = ub[ai] - u_trim[ai];",
         f"            for (aj = 0; aj < {n}; ++aj) v += Ks[ai * {n} + aj] * x[aj];",
         "            uff[ai] = v;",
         "        }",
         *ph,
         f"        if (!a->started) {{ for (ai = 0; ai < {n}; ++ai) a->x_m[ai] = x[ai]; a->started = 1; }}",
         f"        for (ai = 0; ai < {m}; ++ai) {{",
         "            double v = 0.0;",
         f"            for (ak = 0; ak < {nphi}; ++ak) v += a->theta[ak * {m} + ai] * ph[ak];",
         "            term[ai] = v;",
         "            ua[ai] = (ub[ai] - u_trim[ai]) - v;",
         "        }",
         f"        for (ai = 0; ai < {n}; ++ai) ee[ai] = x[ai] - a->x_m[ai];",
         "        /* controller-consistent sampled reference model: plant block ZOH, integrator as the law's */",
         f"        for (ai = 0; ai < {n_p}; ++ai) {{",
         f"            for (aj = 0; aj < {n_p}; ++aj) Ap[ai * {n_p} + aj] = aA[({p} + ai) * {n} + {p} + aj];",
         f"            for (aj = 0; aj < {m}; ++aj) Bp[ai * {m} + aj] = aB[({p} + ai) * {m} + aj];",
         "        }",
         f"        {lp}_ad_zoh({n_p}, {m}, Ap, Bp, dt, Php, Gmp);",
         f"        for (ai = 0; ai < {n * n}; ++ai) F[ai] = 0.0;",
         f"        for (ai = 0; ai < {n * m}; ++ai) G[ai] = 0.0;",
         f"        for (ai = 0; ai < {p}; ++ai) {{",
         f"            F[ai * {n} + ai] = 1.0;",
         f"            for (aj = 0; aj < {n_p}; ++aj) F[ai * {n} + {p} + aj] = dt * aA[ai * {n} + {p} + aj];",
         f"            for (aj = 0; aj < {m}; ++aj) G[ai * {m} + aj] = dt * aB[ai * {m} + aj];",
         "        }",
         f"        for (ai = 0; ai < {n_p}; ++ai) {{",
         f"            for (aj = 0; aj < {n_p}; ++aj) F[({p} + ai) * {n} + {p} + aj] = Php[ai * {n_p} + aj];",
         f"            for (aj = 0; aj < {m}; ++aj) G[({p} + ai) * {m} + aj] = Gmp[ai * {m} + aj];",
         "        }"]
    if mode == "mrac":
        o += [f"        for (ai = 0; ai < {n * n}; ++ai) FL[ai] = F[ai];",
              f"        for (ai = 0; ai < {n * m}; ++ai) GL[ai] = G[ai];",
              "        (void)aL;"]
    else:
        o += ["        {",
              f"            double AmL[{n * n}], E0[{n * n}], G0[{n * m}], E1[{n * n}], G1[{n * m}];",
              f"            for (ai = 0; ai < {n * n}; ++ai) AmL[ai] = aA[ai] - aL[ai];",
              f"            {lp}_ad_zoh({n}, {m}, aA, aB, dt, E0, G0);",
              f"            {lp}_ad_zoh({n}, {m}, AmL, aB, dt, E1, G1);",
              f"            for (ai = 0; ai < {n * n}; ++ai) FL[ai] = F[ai] + (E1[ai] - E0[ai]);",
              f"            for (ai = 0; ai < {n * m}; ++ai) GL[ai] = G[ai] + (G1[ai] - G0[ai]);",
              "        }"]
    o += [f"        for (ai = 0; ai < {m}; ++ai) {{",
          "            double v = uff[ai];",
          f"            for (aj = 0; aj < {n}; ++aj) v -= Ks[ai * {n} + aj] * a->x_m[aj];",
          "            um[ai] = v;",
          "        }",
          f"        for (ai = 0; ai < {n}; ++ai) {{",
          "            double v = 0.0;",
          f"            for (aj = 0; aj < {n}; ++aj) v += F[ai * {n} + aj] * x[aj] - FL[ai * {n} + aj] * (x[aj] - a->x_m[aj]);",
          f"            for (aj = 0; aj < {m}; ++aj) v += G[ai * {m} + aj] * ua[aj] - GL[ai * {m} + aj] * (ua[aj] - um[aj]);",
          f"            if (ai < {p}) v += -dt * y_ref[ai];",
          "            xmn[ai] = v;",
          "        }",
          "        /* Theta: forward Euler of mu(|e|) Proj(Theta, Gamma (Phi e^T W B - sig Theta)), then the radial clip */",
          f"        for (aj = 0; aj < {m}; ++aj) {{",
          "            double v = 0.0;",
          f"            for (ai = 0; ai < {n}; ++ai) v += ee[ai] * aWB[ai * {m} + aj];",
          "            ewb[aj] = v; nwb += v * v;",
          "        }",
          f"        for (ai = 0; ai < {n}; ++ai) en += ee[ai] * ee[ai];",
          f"        sig = {num(sigma)} + {num(e_sigma)} * sqrt(nwb);",
          f"        mu = e0[0] > 0.0 ? ((sqrt(en) - {num(delta)} * e0[0]) / ((1.0 - {num(delta)}) * e0[0])) : 1.0;",
          "        mu = mu < 0.0 ? 0.0 : (mu > 1.0 ? 1.0 : mu);",
          f"        for (aj = 0; aj < {m}; ++aj) {{",
          f"            double gy[{nphi}], th2 = 0.0, t2 = tmax[aj] * tmax[aj], f, c, od = 0.0, den = 0.0, nn = 0.0;",
          f"            for (ak = 0; ak < {nphi}; ++ak) {{",
          f"                double t = a->theta[ak * {m} + aj];",
          "                gy[ak] = gam[ak] * (ph[ak] * ewb[aj] - sig * t);",
          "                th2 += t * t;",
          "            }",
          f"            f = ((1.0 + {num(eps)}) * th2 - t2) / ({num(eps)} * t2);",
          f"            c = 2.0 * (1.0 + {num(eps)}) / ({num(eps)} * t2);",
          f"            for (ak = 0; ak < {nphi}; ++ak) {{",
          f"                double gr = c * a->theta[ak * {m} + aj];",
          "                od += gr * gy[ak]; den += gr * gam[ak] * gr;",
          "            }",
          f"            for (ak = 0; ak < {nphi}; ++ak) {{",
          f"                double rate = gy[ak], *t = &a->theta[ak * {m} + aj];",
          "                if (f > 0.0 && od > 0.0) rate = gy[ak] - gam[ak] * (c * *t) * (od * f / den);",
          "                *t = *t + dt * (mu * rate);",
          "                nn += *t * *t;",
          "            }",
          "            nn = sqrt(nn);",
          f"            if (nn > tmax[aj]) for (ak = 0; ak < {nphi}; ++ak) a->theta[ak * {m} + aj] *= tmax[aj] / nn;",
          "        }",
          f"        for (ai = 0; ai < {n}; ++ai) a->x_m[ai] = xmn[ai];",
          f"        for (ai = 0; ai < {m}; ++ai) ub[ai] -= term[ai];",
          "    }"]
    return o
