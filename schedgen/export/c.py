"""Export a schedule as a self-contained C99 header (tables plus ``static inline`` lookups).

For every exported loop the header holds the breakpoints, one table per quantity (``K_I``,
``K_Px``, ``K_Pxref``, ``x_trim``, ``u_trim``, ``y_trim``; node-major, C order over the grid axes,
each node's matrix row-major), the ``_designed`` mask, and

.. code-block:: c

    static inline int <prefix>_<loop>_lookup(double altitude, double airspeed, ...,
                                             double *K_I, double *K_Px, double *K_Pxref,
                                             double *x_trim, double *u_trim, double *y_trim);

a multilinear interpolation with clamping onto the grid (any output pointer may be NULL). It
returns a bit set: ``1`` if a node without a design contributed (its values were filled from the
nearest designed node, as :meth:`schedgen.schedule.lookup.Schedule.lookup` with ``holes="nearest"`` does),
``2`` if a query was outside the grid and was clamped. It computes what the Python lookup
computes with ``method="linear", holes="nearest"``: the tables are the Python lookup's own
filled tables, printed with 17 significant digits (which round-trips every double exactly).
A NaN or infinite query returns ``-1`` (``<PREFIX>_LOOKUP_BAD_QUERY``) and NaN in every output.

The discrete law of each loop (what :meth:`schedgen.schedule.controller.ScheduledLaw.step`
computes for one point, chapter 30.27 at period ``dt`` with ZOH) is there too:

.. code-block:: c

    typedef struct { double e_yI[p], x_ref[n_ref], u_applied[m], u_min[m], u_max[m], rate_max[m]; int started; }
        <prefix>_<loop>_state;
    static inline void <prefix>_<loop>_init(<prefix>_<loop>_state *s);
    static inline int <prefix>_<loop>_step(<prefix>_<loop>_state *s, double altitude, double airspeed, ...,
                                           const double *x_p, const double *y_p, const double *r, double dt, double *u);

with the reference model looked up by ``<prefix>_<loop>_lookup_ref`` and discretized by the same
scaling-and-squaring Taylor series as :func:`schedgen.schedule.controller.zoh`; limits default to
the model's input limits and the stored ``[rate_limits]``. It needs ``<math.h>`` (link ``-lm``).

A loop with adaptive design data (``/design/<loop>/adaptive``) also gets the adaptive law's tables,
``<prefix>_<loop>_lookup_adaptive``, the ``<prefix>_<loop>_adaptive`` state and
``<prefix>_<loop>_step_adaptive`` (:mod:`schedgen.export.c_adaptive`).
"""

from __future__ import annotations

import re
import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from schedgen import __version__
from schedgen.errors import LookupError_, SchedgenError
from schedgen.export.c_text import comment_text
from schedgen.safe_io import atomic_text, check_output, file_name
from schedgen.schedule.file import schedule_inputs
from schedgen.schedule.lookup import Schedule, ScheduleLoop, open_schedule
from schedgen.schedule.tables import NODE_SNAP

__all__ = ["C_FIELDS", "REF_FIELDS", "C_KEYWORDS", "check_prefix", "header_text", "export_c"]

#: The quantities exported per loop, in argument order of the lookup function.
C_FIELDS: tuple[str, ...] = ("K_I", "K_Px", "K_Pxref", "x_trim", "u_trim", "y_trim")
#: The reference model, looked up by ``<prefix>_<loop>_lookup_ref`` for the discrete law.
REF_FIELDS: tuple[str, ...] = ("A_ref", "B_ref", "C_ref", "D_ref")

_IDENT = re.compile(r"[^A-Za-z0-9_]")


def _ident(name: str) -> str:
    out = _IDENT.sub("_", name)
    return out if out and not out[0].isdigit() else f"_{out}"


#: Keywords of C99, C11 and C23 (a prefix is refused when it is one, even though it is always
#: followed by '_': a prefix should itself be a plain identifier).
C_KEYWORDS = frozenset("""auto break case char const continue default do double else enum extern float for goto if inline int
long register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while alignas
alignof bool constexpr false nullptr static_assert thread_local true typeof typeof_unqual""".split())
_PREFIX_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def check_prefix(prefix: object) -> str:
    """The ``--prefix`` of every C identifier, or :class:`LookupError_` naming what is wrong.

    It must be a C identifier that starts with a letter (``_x`` and any ``__`` are reserved for
    the C implementation), is not a C keyword and has at most 31 characters (the significant
    length C99 guarantees for external names); nothing is silently rewritten.
    """
    text = prefix if isinstance(prefix, str) else repr(prefix)
    why = ("not a string" if not isinstance(prefix, str) else "empty" if not prefix
           else "not a C identifier of ASCII letters, digits and '_' starting with a letter" if not _PREFIX_RE.match(prefix)
           else "a C keyword" if prefix in C_KEYWORDS
           else "reserved for the C implementation (it contains '__')" if "__" in prefix
           else "ending in '_' (every identifier would contain the reserved '__')" if prefix.endswith("_")
           else "longer than 31 characters" if len(prefix) > 31 else "")
    if why:
        raise LookupError_(f"export-c: --prefix {text!r} is {why}; expected a C identifier such as 'schedgen' or 'f16_gains'")
    return prefix


_DEFINED = re.compile(r"^(?:#define\s+(\w+)|static\s+(?:const\s+)?[\w ]*?\b(\w+)\s*[\[(]|\}\s*(\w+)\s*;)", re.M)


def _check_unique_identifiers(text: str) -> None:
    """Every name the header defines (macros, tables, functions, state types) is defined once:
    a loop, axis or prefix whose names run into another's (loop 'n' and the axis macros, an
    axis named 'axes' and ``<P>_N_AXES``) is refused instead of writing a header that does not compile."""
    seen: set[str] = set()
    for m in _DEFINED.finditer(text):
        name = next(g for g in m.groups() if g)
        if name in seen:
            raise LookupError_(f"export-c: the C identifier '{name}' would be defined twice (a loop, axis or --prefix "
                               "name runs into another's); export the loops separately (--loop), choose another "
                               "--prefix or rename one")
        seen.add(name)


def _num(x: float) -> str:
    return repr(float(x))  # shortest repr that round-trips; valid C double literal for finite x


def _array(values: np.ndarray, per_line: int = 6) -> str:
    items = [_num(v) for v in np.ravel(values)]
    lines = [", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line)]
    return "{\n    " + ",\n    ".join(lines) + "\n}"


def _comment(text: str, width: int = 100) -> str:
    text = comment_text(text)
    body = []
    for para in text.split("\n"):
        body += textwrap.wrap(para, width - 3) or [""]
    return "/*\n" + "\n".join((" * " + line).rstrip() for line in body) + "\n */"


def _field_doc(L: ScheduleLoop, name: str, width: int) -> str:
    rows, cols = L.labels(name)
    unit = {"K_I": "input unit / (output unit * s)", "K_Px": "input unit / state unit",
            "K_Pxref": "input unit / reference-state unit", "x_trim": "state units", "u_trim": "input units",
            "y_trim": "output units"}[name]
    if cols:
        return (f"{name}[i * {len(cols)} + j] ({width} values, {unit}): rows i = {', '.join(rows)}; "
                f"columns j = {', '.join(cols) or '(none)'}")
    return f"{name}[i] ({width} values): {', '.join(rows)}"


def _lookup_function(fname: str, lp: str, fields: Sequence[str], widths: dict[str, int], axes: list[str],
                     strides: list[int], D: int, P: str, prefix: str) -> list[str]:
    """A multilinear lookup of ``fields`` (clamped, NULL outputs allowed), as the Python lookup."""
    args = ", ".join(f"double {a}" for a in axes)
    outs = ", ".join(f"double *{k}" for k in fields)
    body = [f"static inline int {fname}({args}, {outs})", "{"]
    body.append(f"    static const int n_bp[{D}] = {{{', '.join(f'{P}_N_{a.upper()}' for a in axes)}}};")
    body.append(f"    static const int stride[{D}] = {{{', '.join(str(s) for s in strides)}}};")
    body.append(f"    const double *bp[{D}];")
    body.append(f"    double q[{D}], t[{D}];")
    body.append(f"    int i[{D}], d, c, k, clamped = 0, filled = 0;")
    for d, a in enumerate(axes):
        body.append(f"    bp[{d}] = {prefix}_bp_{a}; q[{d}] = {a};")
    # a NaN or infinite query: an error code, and NaN (q - q) in every output, never gains
    body.append(f"    for (d = 0; d < {D}; ++d) if (!((q[d] - q[d]) == 0.0)) {{  /* NaN or +-inf */")
    body.append("        double bad = q[d] - q[d];")
    for k in fields:
        if widths[k]:
            body.append(f"        if ({k}) for (k = 0; k < {widths[k]}; ++k) {k}[k] = bad;")
    body.append(f"        return {P}_LOOKUP_BAD_QUERY;")
    body.append("    }")
    body.append(f"    for (d = 0; d < {D}; ++d) {prefix}_find(bp[d], n_bp[d], q[d], &i[d], &t[d], &clamped);")
    for k in fields:
        if widths[k]:
            body.append(f"    if ({k}) for (k = 0; k < {widths[k]}; ++k) {k}[k] = 0.0;")
    body.append("    /* corners in the Python lookup's order: axis 0 is the most significant bit */")
    body.append(f"    for (c = 0; c < (1 << {D}); ++c) {{")
    body.append("        double w = 1.0;")
    body.append("        int node = 0, ok = 1;")
    body.append(f"        for (d = 0; d < {D}; ++d) {{")
    body.append(f"            int bit = (c >> ({D} - 1 - d)) & 1;")
    body.append("            if (n_bp[d] == 1) { if (bit) { ok = 0; break; } node += i[d] * stride[d]; continue; }")
    body.append("            w = (d == 0) ? (bit ? t[d] : 1.0 - t[d]) : w * (bit ? t[d] : 1.0 - t[d]);")
    body.append("            node += (i[d] + bit) * stride[d];")
    body.append("        }")
    body.append("        if (!ok || w == 0.0) continue; /* a zero weight does not use the node */")
    body.append(f"        if (!{lp}_designed[node]) filled = 1;")
    for k in fields:
        if widths[k]:
            body.append(f"        if ({k}) for (k = 0; k < {widths[k]}; ++k) {k}[k] += w * {lp}_{k}[node][k];")
    body.append("    }")
    for k in fields:
        if not widths[k]:
            body.append(f"    (void){k};")
    body.append("    return filled | (clamped << 1);")
    body.append("}")
    return body + [""]


def _step_function(lp: str, LP: str, L: ScheduleLoop, widths: dict[str, int], axes: list[str],
                   limits: dict[str, tuple[float, float, float]], hook: Sequence[str] | None = None,
                   scheduling: frozenset[str] = frozenset()) -> list[str]:
    """The discrete law of one loop (schedgen.schedule.controller.ScheduledLaw.step, N = 1).

    Loop states and outputs named in ``scheduling`` (the model's scheduling variables) are
    measured from their value at engagement, latched at the first good step, as the Python law does.

    With ``hook`` (C lines that may change ``ub``, the baseline input before limits): the
    ``<lp>_step_adaptive`` variant with an extra ``<lp>_adaptive *a`` argument (export/c_adaptive.py).
    """
    m, p, n, nr = len(L.inputs), len(L.outputs), len(L.states), len(L.ref_states)
    q = nr + p
    inf = "HUGE_VAL"
    eng_x = [j for j, x in enumerate(L.states) if x in scheduling]
    eng_y = [i for i, y in enumerate(L.outputs) if y in scheduling]
    n_eng = len(eng_x) + len(eng_y)
    engage = ([f"    /* {', '.join([L.states[j] for j in eng_x] + [L.outputs[i] for i in eng_y])}: scheduling variables, "
               "measured from engagement (the first good step), not from their trim at the measured condition */",
               "    if (!s->started) {"]
              + [f"        s->engage[{k}] = x_p[{j}];" for k, j in enumerate(eng_x)]
              + [f"        s->engage[{len(eng_x) + k}] = y_p[{i}];" for k, i in enumerate(eng_y)]
              + ["    }"]
              + [f"    x_trim[{j}] = s->engage[{k}];" for k, j in enumerate(eng_x)]
              + [f"    y_trim[{i}] = s->engage[{len(eng_x) + k}];" for k, i in enumerate(eng_y)]) if n_eng else []

    def lit(v: float) -> str:
        return _num(v) if np.isfinite(v) else (inf if v > 0 else f"-{inf}")

    lo = ", ".join(lit(limits.get(u, (-np.inf, np.inf, np.inf))[0]) for u in L.inputs)
    hi = ", ".join(lit(limits.get(u, (-np.inf, np.inf, np.inf))[1]) for u in L.inputs)
    rt = ", ".join(lit(limits.get(u, (-np.inf, np.inf, np.inf))[2]) for u in L.inputs)
    doc = _comment(
        f"Discrete law of loop '{L.name}' at period dt (ZOH), what schedgen simulate flies: lookup at the flight "
        "condition; y_ref = C_ref x_ref + D_ref r; e = (y_p - y_trim) - y_ref; u = u_trim - K_I e_yI - K_Px (x_p - x_trim) "
        "- K_Pxref x_ref; u clipped to [u_min, u_max] and slewed by at most rate_max * dt from the last command; "
        "anti-windup by conditional integration (e_yI += dt e unless that drives a limited input further into its limit); "
        "x_ref = Phi x_ref + Gamma r with [Phi Gamma] = expm([[A_ref B_ref] [0 0]] dt) (scaling and squaring of a "
        "16-term Taylor series). x_p, y_p absolute (model units), r a deviation from trim. Limits default to the "
        "model's position limits and the config's [rate_limits]; change them in the state after _init. "
        "Returns the lookup's flags (1 filled hole, 2 clamped), or _LOOKUP_BAD_QUERY (< 0) for a NaN or infinite "
        "flight condition, x_p, y_p, r or dt (or dt < 0): then the state is untouched (no NaN enters e_yI, x_ref or "
        "the adaptive state) and u holds the last applied command (NaN before the first good step). "
        f"Inputs {list(L.inputs)}, states {list(L.states)}, outputs {list(L.outputs)}."
        + (f" Scheduling variables {[L.states[j] for j in eng_x] + [L.outputs[i] for i in eng_y]} (the flight condition "
           "the gains are looked up at) are measured from their value at the first good step (engagement, s->engage), "
           "not from their trim; their command is a change from that value." if n_eng else ""))
    A = max(nr, 1)
    if hook is not None:
        o = [_comment(f"Loop '{L.name}' with its adaptive augmentation: as {lp}_step, with u = u_bl - Theta^T Phi "
                      "before the limits and Theta, x_m of *a advanced in the same sample (schedgen.schedule.adaptive_law). "
                      f"Initialise *a with {lp}_adaptive_init.")]
    else:
        o = [doc, "typedef struct {",
         f"    double e_yI[{max(p, 1)}];   /* integrated tracking error, loop_output unit * s */",
         f"    double x_ref[{A}];  /* reference-model state */",
         f"    double u_applied[{m}]; /* last command (rate limiter memory) */",
         f"    double u_min[{m}], u_max[{m}], rate_max[{m}];",
         *([f"    double engage[{n_eng}]; /* scheduling variables at engagement (see {lp}_step) */"] if n_eng else []),
         "    int started;",
         f"}} {lp}_state;", "",
         f"static inline void {lp}_init({lp}_state *s)", "{",
         f"    static const double lo[{m}] = {{{lo}}}, hi[{m}] = {{{hi}}}, rt[{m}] = {{{rt}}};",
         "    int k;",
         f"    for (k = 0; k < {max(p, 1)}; ++k) s->e_yI[k] = 0.0;",
         f"    for (k = 0; k < {A}; ++k) s->x_ref[k] = 0.0;",
         f"    for (k = 0; k < {m}; ++k) {{ s->u_applied[k] = 0.0; s->u_min[k] = lo[k]; s->u_max[k] = hi[k]; s->rate_max[k] = rt[k]; }}",
         *([f"    for (k = 0; k < {n_eng}; ++k) s->engage[k] = 0.0;"] if n_eng else []),
         "    s->started = 0;", "}", ""]
    args = ", ".join(f"double {a}" for a in axes)
    name, extra = (f"{lp}_step", "") if hook is None else (f"{lp}_step_adaptive", f"{lp}_adaptive *a, ")
    o += [f"static inline int {name}({lp}_state *s, {extra}{args}, const double *x_p, const double *y_p, const double *r, "
          "double dt, double *u)", "{",
          f"    double K_I[{max(widths['K_I'], 1)}], K_Px[{max(widths['K_Px'], 1)}], K_Pxref[{max(widths['K_Pxref'], 1)}];",
          f"    double x_trim[{max(n, 1)}], u_trim[{m}], y_trim[{max(p, 1)}];",
          f"    double A_ref[{max(nr * nr, 1)}], B_ref[{max(nr * p, 1)}], C_ref[{max(p * nr, 1)}], D_ref[{max(p * p, 1)}];",
          f"    double y_ref[{max(p, 1)}], e[{max(p, 1)}], ub[{m}], ul[{m}];",
          f"    double M[{q}][{q}], X[{q}][{q}], E[{q}][{q}], W[{q}][{q}], xn[{A}];",
          "    double norm = 0.0;",
          "    int i, j, k, jt, sq = 0, hold = 0, flags;",
          f"    flags = {lp}_lookup({', '.join(axes)}, {'K_I' if widths['K_I'] else 'NULL'}, {'K_Px' if widths['K_Px'] else 'NULL'}, "
          f"{'K_Pxref' if widths['K_Pxref'] else 'NULL'}, {'x_trim' if n else 'NULL'}, u_trim, {'y_trim' if p else 'NULL'});",
          f"    {lp}_lookup_ref({', '.join(axes)}, {'A_ref' if widths['A_ref'] else 'NULL'}, {'B_ref' if widths['B_ref'] else 'NULL'}, "
          f"{'C_ref' if widths['C_ref'] else 'NULL'}, {'D_ref' if widths['D_ref'] else 'NULL'});",
          "    /* a NaN or infinite measurement, command or dt (or dt < 0) would enter e_yI and x_ref for good */",
          f"    for (i = 0; i < {n}; ++i) if (!((x_p[i] - x_p[i]) == 0.0)) flags = -1;",
          f"    for (i = 0; i < {p}; ++i) if (!((y_p[i] - y_p[i]) == 0.0) || !((r[i] - r[i]) == 0.0)) flags = -1;",
          f"    if (!(dt >= 0.0) || !((dt - dt) == 0.0)) flags = -1;  /* _LOOKUP_BAD_QUERY */",
          "    if (flags < 0) {  /* state untouched, last command held (NaN before the first good sample) */",
          f"        for (i = 0; i < {m}; ++i) u[i] = s->started ? s->u_applied[i] : NAN;",
          "        return flags;",
          "    }",
          *engage,
          f"    for (i = 0; i < {p}; ++i) {{",
          "        double v = 0.0;",
          f"        for (j = 0; j < {nr}; ++j) v += C_ref[i * {max(nr, 1)} + j] * s->x_ref[j];",
          f"        for (j = 0; j < {p}; ++j) v += D_ref[i * {p} + j] * r[j];",
          "        y_ref[i] = v;",
          "        e[i] = (y_p[i] - y_trim[i]) - v;",
          "    }",
          f"    for (i = 0; i < {m}; ++i) {{",
          "        double v = u_trim[i];",
          f"        for (j = 0; j < {p}; ++j) v -= K_I[i * {p} + j] * s->e_yI[j];",
          f"        for (j = 0; j < {n}; ++j) v -= K_Px[i * {n} + j] * (x_p[j] - x_trim[j]);",
          f"        for (j = 0; j < {nr}; ++j) v -= K_Pxref[i * {max(nr, 1)} + j] * s->x_ref[j];",
          "        ub[i] = v;",
          "    }",
          *(hook or []),
          f"    for (i = 0; i < {m}; ++i) {{",
          "        double v = ub[i], step;",
          "        v = v < s->u_min[i] ? s->u_min[i] : (v > s->u_max[i] ? s->u_max[i] : v);",
          "        if (dt > 0.0) {",
          "            double prev = s->started ? s->u_applied[i] : v, d = v - prev;",
          "            step = s->rate_max[i] * dt;",
          "            d = d < -step ? -step : (d > step ? step : d);",
          "            v = prev + d;",
          "        }",
          "        ul[i] = v;",
          "    }",
          "    /* conditional integration */",
          f"    for (i = 0; i < {m}; ++i) {{",
          "        double ex = ub[i] - ul[i], du = 0.0;",
          f"        for (j = 0; j < {p}; ++j) du -= K_I[i * {p} + j] * e[j];",
          "        if ((ex > 0.0 && du > 0.0) || (ex < 0.0 && du < 0.0)) hold = 1;",
          "    }",
          f"    for (j = 0; j < {p}; ++j) s->e_yI[j] += dt * (hold ? 0.0 : e[j]);"]
    if nr:
        o += ["    /* ZOH of the reference model: expm([[A_ref, B_ref], [0, 0]] dt) */",
              f"    for (i = 0; i < {q}; ++i) for (j = 0; j < {q}; ++j) M[i][j] = 0.0;",
              f"    for (i = 0; i < {nr}; ++i) {{",
              f"        for (j = 0; j < {nr}; ++j) M[i][j] = A_ref[i * {nr} + j] * dt;",
              f"        for (j = 0; j < {p}; ++j) M[i][{nr} + j] = B_ref[i * {p} + j] * dt;",
              "    }",
              f"    for (j = 0; j < {q}; ++j) {{ double c = 0.0; for (i = 0; i < {q}; ++i) c += fabs(M[i][j]); if (c > norm) norm = c; }}",
              "    if (norm > 0.5) sq = (int)ceil(log2(norm / 0.5));",
              f"    for (i = 0; i < {q}; ++i) for (j = 0; j < {q}; ++j) {{ X[i][j] = M[i][j] / pow(2.0, sq); E[i][j] = (i == j); }}",
              "    for (jt = 16; jt >= 1; --jt) {",
              f"        for (i = 0; i < {q}; ++i) for (j = 0; j < {q}; ++j) {{",
              f"            double v = 0.0; for (k = 0; k < {q}; ++k) v += X[i][k] * E[k][j]; W[i][j] = (i == j) + v / jt;",
              "        }",
              f"        for (i = 0; i < {q}; ++i) for (j = 0; j < {q}; ++j) E[i][j] = W[i][j];",
              "    }",
              "    for (k = 0; k < sq; ++k) {",
              f"        for (i = 0; i < {q}; ++i) for (j = 0; j < {q}; ++j) {{",
              f"            double v = 0.0; int l; for (l = 0; l < {q}; ++l) v += E[i][l] * E[l][j]; W[i][j] = v;",
              "        }",
              f"        for (i = 0; i < {q}; ++i) for (j = 0; j < {q}; ++j) E[i][j] = W[i][j];",
              "    }",
              f"    for (i = 0; i < {nr}; ++i) {{",
              "        double v = 0.0;",
              f"        for (j = 0; j < {nr}; ++j) v += E[i][j] * s->x_ref[j];",
              f"        for (j = 0; j < {p}; ++j) v += E[i][{nr} + j] * r[j];",
              "        xn[i] = v;",
              "    }",
              f"    for (i = 0; i < {nr}; ++i) s->x_ref[i] = xn[i];"]
    else:
        o += ["    (void)M; (void)X; (void)E; (void)W; (void)xn; (void)norm; (void)sq; (void)jt; (void)k;",
              "    (void)A_ref; (void)B_ref; (void)C_ref;"]
    o += [f"    for (i = 0; i < {m}; ++i) {{ s->u_applied[i] = ul[i]; u[i] = ul[i]; }}",
          "    (void)y_ref;",
          "    s->started = 1;",
          "    return flags;", "}", ""]
    return o


def _stored_law_settings(sched: Schedule) -> tuple[dict[str, tuple[float, float, float]], frozenset[str]]:
    """Input -> (lower, upper, rate) from the schedule's stored configuration (model limits and
    ``[rate_limits]``), and the model's scheduling variables (what ``schedgen simulate`` reads as
    the grid axes); empty for linear models made elsewhere (no ``[model]``: the law runs
    unlimited unless the caller sets limits).

    Raises
    ------
    LookupError_
        The stored configuration names a model that cannot be loaded here, or whose names are not
        the file's: a header without its surface limits would look complete (it once was written).
    """
    import tomllib

    from schedgen.config import parse_config
    from schedgen.schedule.file import check_model_names

    try:
        raw = tomllib.loads(sched.config_text) if sched.config_text.strip() else {}
    except tomllib.TOMLDecodeError:
        raw = {}
    if sched.model == "external" or "model" not in raw:
        return {}, frozenset()
    try:
        cfg = parse_config(sched.config_text, base_dir=sched.path.parent)
        model = cfg.model(**{a.name: float(a.values[0]) for a in cfg.axes[2:]})
    except Exception as exc:  # noqa: BLE001 - a user model may fail in any way
        text = str(exc) if isinstance(exc, SchedgenError) else f"{type(exc).__name__}: {exc}"
        raise LookupError_(f"export-c: the law's surface limits come from the model of the stored configuration, which "
                           f"cannot be loaded here ({' '.join(text.split())}); make the model available (the same path "
                           f"relative to '{sched.path.name}') and export again") from None
    check_model_names(sched.path, model, "export-c")
    from schedgen.models.base import model_scheduling_variables

    names = frozenset(model_scheduling_variables(model).values())
    return {u: (*model.input_limits[u], cfg.rate_limits.get(u, np.inf)) for u in model.inputs}, names


def header_text(sched: Schedule, loops: Sequence[str] | None = None, prefix: str = "schedgen") -> str:
    """The C99 header text for ``loops`` (default: all) of an open schedule.

    Parameters
    ----------
    sched : Schedule
    loops : sequence of str, optional
    prefix : str
        Prefix of every C identifier: a C identifier starting with a letter, not a keyword
        (:func:`check_prefix`).

    Returns
    -------
    str

    Raises
    ------
    LookupError_
        Unknown loop, or a loop with no designed node.
    """
    prefix = check_prefix(prefix)
    names = list(sched.loops) if loops is None else list(dict.fromkeys(loops))
    Ls = [sched.loop(n) for n in names]
    for L in Ls:
        if not L.any_designed:
            raise LookupError_(f"export-c: loop '{L.name}' has no designed node; nothing to export")
    for kind, items in (("loops", names), ("grid axes", list(sched.axes))):
        by_ident: dict[str, str] = {}
        for item in items:
            other = by_ident.setdefault(_ident(item).upper(), item)
            if other != item:
                raise LookupError_(f"export-c: {kind} '{other}' and '{item}' would both become the C identifier "
                                   f"'{_ident(item)}'; export them separately (--loop) or rename one")
    P = prefix.upper()
    D = len(sched.axes)
    axes = [_ident(a) for a in sched.axes]
    guard = f"{P}_GAINS_H"
    n_nodes = int(np.prod(sched.shape))
    out: list[str] = []
    prov = (
        f"Gain schedule generated by schedgen {__version__} from '{sched.path.name}' "
        f"(model '{sched.model}', config sha256 {sched.config_sha256 or 'unknown'}, schedule created {sched.created or 'unknown'}, "
        f"written by schedgen {sched.schedgen_version or 'unknown'}).\n\n"
        f"Grid axes (C order, the last varies fastest): "
        + ", ".join(f"{a} [{sched.axis_units[a]}] ({n} breakpoints)" for a, n in zip(sched.axes, sched.shape))
        + f"; {n_nodes} nodes. Node index = "
        + " + ".join(f"i_{a} * {int(np.prod(sched.shape[d + 1:]))}" for d, a in enumerate(axes)) + ".\n\n"
        "Lookup: multilinear interpolation, each axis clamped onto its breakpoint range. Nodes without a design "
        "(_designed[node] == 0) hold the values of the nearest designed node (grid-index distance); the lookup "
        "returns bit 1 when such a node contributed and bit 2 when the query was clamped; a NaN or infinite query "
        "returns -1 (_LOOKUP_BAD_QUERY) with NaN in every output. "
        "Output pointers may be NULL.\n\n"
        f"Control law: {sched.control_law}"
    )
    out += [_comment(prov), f"#ifndef {guard}", f"#define {guard}", "", "#include <math.h>", "#include <stddef.h>", ""]
    limits, scheduling = _stored_law_settings(sched)
    out.append(f"/* lookup return values: a bit mask >= 0, or {P}_LOOKUP_BAD_QUERY (< 0) */")
    out.append(f"#define {P}_LOOKUP_FILLED 1      /* a filled hole contributed */")
    out.append(f"#define {P}_LOOKUP_CLAMPED 2     /* the query was clamped onto the grid */")
    out.append(f"#define {P}_LOOKUP_BAD_QUERY (-1) /* a query value is NaN or infinite: every output is NaN */")
    out.append(f"#define {P}_N_AXES {D}")
    out.append(f"#define {P}_N_NODES {n_nodes}")
    for a, name, n in zip(axes, sched.axes, sched.shape):
        out.append(f"#define {P}_N_{a.upper()} {n}")
    out.append("")
    for a, name in zip(axes, sched.axes):
        unit = sched.axis_units[name]
        out.append(f"/* {comment_text(name)} breakpoints [{comment_text(unit)}] */")
        out.append(f"static const double {prefix}_bp_{a}[{len(sched.breakpoints[name])}] = {_array(sched.breakpoints[name])};")
    out.append("")
    # shared: per-axis interval search with clamping (searchsorted(side='right') - 1, as the Python lookup)
    out.append(f"""/* interval i and fraction t of x on breakpoints bp[0..n-1]; clamps x and sets *clamped */
static inline void {prefix}_find(const double *bp, int n, double x, int *i, double *t, int *clamped)
{{
    int lo = 0, hi = n - 1;
    if (n == 1) {{ *i = 0; *t = 0.0; if (x != bp[0]) *clamped = 1; return; }}
    if (x < bp[0]) {{ x = bp[0]; *clamped = 1; }}
    else if (x > bp[n - 1]) {{ x = bp[n - 1]; *clamped = 1; }}
    while (hi - lo > 1) {{
        int mid = lo + (hi - lo) / 2;
        if (bp[mid] <= x) lo = mid; else hi = mid;
    }}
    *i = lo;
    *t = (x - bp[lo]) / (bp[lo + 1] - bp[lo]);
    if (*t < {NODE_SNAP!r}) *t = 0.0;  /* within NODE_SNAP of a cell of a node: the node (schedgen.schedule.tables) */
    else if (*t > 1.0 - {NODE_SNAP!r}) *t = 1.0;
}}
""")
    strides = [int(np.prod(sched.shape[d + 1:])) for d in range(D)]
    for L in Ls:
        lid = _ident(L.name)
        LP = f"{P}_{lid.upper()}"
        lp = f"{prefix}_{lid}"
        widths = {k: int(np.prod(L.shapes[k])) for k in (*C_FIELDS, *REF_FIELDS)}
        doc = [f"Loop '{L.name}': states {list(L.states)}, inputs {list(L.inputs)}, regulated outputs "
               f"{list(L.outputs)}, reference states {list(L.ref_states)}.",
               f"Designed at {int(L.designed.sum())} of {n_nodes} nodes.", "Caller arrays:"]
        doc += [_field_doc(L, k, widths[k]) for k in C_FIELDS]
        out.append(_comment("\n".join(doc)))
        m, p, n, nr = len(L.inputs), len(L.outputs), len(L.states), len(L.ref_states)
        out += [f"#define {LP}_N_INPUTS {m}", f"#define {LP}_N_OUTPUTS {p}", f"#define {LP}_N_STATES {n}",
                f"#define {LP}_N_REF_STATES {nr}"]
        for k in C_FIELDS:
            out.append(f"#define {LP}_{k.upper()}_SIZE {widths[k]}")
        out.append("/* 1 where the node has a design, 0 where its values were filled from the nearest designed node */")
        mask = ",\n    ".join(", ".join(str(int(v)) for v in row) for row in
                              np.array_split(L.designed.ravel().astype(int), max(1, n_nodes // 24)))
        out.append(f"static const unsigned char {lp}_designed[{n_nodes}] = {{\n    {mask}\n}};")
        for k in (*C_FIELDS, *REF_FIELDS):
            if widths[k] == 0:
                continue  # C has no zero-length arrays; the lookup writes nothing for this field
            vals = L.filled_nodes(k).reshape(n_nodes, widths[k])
            out.append(f"static const double {lp}_{k}[{n_nodes}][{widths[k]}] = {{")
            out.append(",\n".join("    {" + ", ".join(_num(v) for v in row) + "}" for row in vals))
            out.append("};")
        out += _lookup_function(f"{lp}_lookup", lp, C_FIELDS, widths, axes, strides, D, P, prefix)
        out += _lookup_function(f"{lp}_lookup_ref", lp, REF_FIELDS, widths, axes, strides, D, P, prefix)
        out += _step_function(lp, LP, L, widths, axes, limits, scheduling=scheduling)
        if L.name in sched.adaptive_loops:  # the adaptive augmentation (export/c_adaptive.py)
            from schedgen.export import c_adaptive as cad

            t = sched._adaptive[L.name]
            lines, aw = cad.adaptive_tables(lp, t, n_nodes, _num)
            out += lines
            out += _lookup_function(f"{lp}_lookup_adaptive", f"{lp}_ad", cad.AD_FIELDS, aw, axes, strides, D, P, prefix)
            out += cad.adaptive_state(lp, t, L)
            out += _step_function(lp, LP, L, widths, axes, limits, cad.adaptive_hook(lp, t, L, axes, _num), scheduling)
    out += [f"#endif /* {guard} */", ""]
    text = "\n".join(out)
    _check_unique_identifiers(text)
    return text


def export_c(path: str | Path, output: str | Path, loops: Sequence[str] | None = None, prefix: str = "schedgen") -> Path:
    """Write the C99 header of a schedule file (see the module docstring).

    Parameters
    ----------
    path : str or Path
        Schedule file with ``/design``.
    output : str or Path
        Header to write.
    loops : sequence of str, optional
        Loops to export (default: all).
    prefix : str
        Identifier prefix.

    Returns
    -------
    Path
        ``output``.

    Raises
    ------
    ScheduleFileError, LookupError_
    """
    file_name(output, "export-c")
    output = Path(output)
    check_prefix(prefix)
    inputs = schedule_inputs(path)  # the schedule, and its model's file (a .py factory, a JSBSim .xml)
    check_output(output, inputs, "export-c")  # before any work: not the schedule, not a device, not read-only
    sched = open_schedule(path)
    text = header_text(sched, loops, prefix)
    atomic_text(output, text, inputs, "export-c")
    return output
