"""The JSBSim ``<function>`` language and ``<table>`` lookups as CasADi expressions.

A JSBSim function (``FGFunction``) is a tree of operations over property values; a table
(``FGTable``) interpolates linearly in each of its one, two or three independent variables and
**holds the end values outside its breakpoints** (no extrapolation). Both are translated here into
SX expressions over the properties a :class:`Properties` resolver supplies, so that the imported
model evaluates exactly what JSBSim evaluates (same operation order, same clamping) and can be
differentiated by CasADi.

Supported operations: ``property``/``p``, ``value``/``v``, ``pi``, ``table``/``t``, ``product``,
``sum``, ``difference``, ``quotient``, ``pow``, ``abs``, ``sqrt``, ``exp``, ``ln``, ``log10``,
``log2``, ``sin``, ``cos``, ``tan``, ``asin``, ``acos``, ``atan``, ``atan2``, ``min``, ``max``,
``avg``, ``toradians``, ``todegrees``, ``sign``, ``floor``, ``ceil``, ``integer``, ``fraction``,
``lt``, ``le``, ``gt``, ``ge``, ``eq``, ``nq``, ``and``, ``or``, ``not``, ``ifthen``, ``switch``
and ``interpolate1d``. Anything else (``random``, ``urandom``, ``rotation_*``, templates, ...)
raises a :class:`~schedgen.errors.ModelError` naming the element and its file.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from schedgen.models.jsbsim.xmlfile import Element
from schedgen.models.tables import ramp_coefficients

__all__ = ["Properties", "clamped_table_1d", "expression", "function_value", "normalize", "table"]

_INDEX0 = re.compile(r"\[0\]")


def normalize(name: str) -> str:
    """A property path in canonical form: stripped, leading ``/`` and ``[0]`` indices removed.

    In JSBSim's property tree ``a/b`` and ``a/b[0]`` are the same node.
    """
    return _INDEX0.sub("", name.strip().lstrip("/"))


class Properties:
    """Resolves property names to SX expressions, evaluating JSBSim functions on demand.

    Parameters
    ----------
    known : dict
        ``name -> expression`` for the properties the model computes itself (air data, states,
        inputs, parameters).
    fallback : callable
        ``fallback(name, element) -> expression`` for a name that is neither known nor defined by
        a function; it raises :class:`ModelError` for names the model cannot supply.
    """

    def __init__(self, known: Mapping[str, Any], fallback: Callable[[str, Element], ca.SX]) -> None:
        self.known: dict[str, ca.SX] = {normalize(k): v if isinstance(v, ca.SX) else ca.SX(v) for k, v in known.items()}
        self.functions: dict[str, tuple[Element, str | None]] = {}
        self.fallback = fallback
        self._cache: dict[str, ca.SX] = {}
        self._busy: list[str] = []
        #: ``property -> (lowest, highest)`` breakpoint over every table indexed by it
        self.table_ranges: dict[str, tuple[float, float]] = {}

    def record_range(self, name: str, breakpoints: Sequence[float]) -> None:
        """Note the breakpoint span of a table variable (for the model's validity range)."""
        key = normalize(name.strip().lstrip("-"))
        lo, hi = float(min(breakpoints)), float(max(breakpoints))
        old = self.table_ranges.get(key)
        self.table_ranges[key] = (lo, hi) if old is None else (min(lo, old[0]), max(hi, old[1]))

    def define(self, el: Element, prefix: str | None = None) -> str:
        """Register a named ``<function>`` (its value becomes the property it names)."""
        name = el.attrib.get("name")
        if not name:
            raise el.error("a <function> here needs a 'name' attribute")
        if prefix is not None:
            name = name.replace("#", prefix)
        key = normalize(name)
        self.functions[key] = (el, prefix)
        return key

    def get(self, name: str, where: Element) -> ca.SX:
        """The expression of property ``name`` (a leading ``-`` negates, as in JSBSim)."""
        raw = name.strip()
        sign = 1.0
        if raw.startswith("-"):
            sign, raw = -1.0, raw[1:]
        key = normalize(raw)
        if key in self.known:
            value = self.known[key]
        elif key in self._cache:
            value = self._cache[key]
        elif key in self.functions:
            if key in self._busy:
                chain = " -> ".join([*self._busy[self._busy.index(key):], key])
                raise where.error(f"property '{key}' is defined in terms of itself ({chain})")
            self._busy.append(key)
            try:
                el, prefix = self.functions[key]
                value = function_value(el, self, prefix)
            finally:
                self._busy.pop()
            self._cache[key] = value
        else:
            value = self.fallback(key, where)
            self._cache[key] = value
        return value if sign == 1.0 else -value


def function_value(el: Element, props: Properties, prefix: str | None = None) -> ca.SX:
    """The value of a ``<function>`` element: its single operation child."""
    ops = [c for c in el.children if c.name != "description"]
    if len(ops) != 1:
        raise el.error(f"a <function> must hold exactly one operation, found {len(ops)}")
    return expression(ops[0], props, prefix)


def _args(el: Element, props: Properties, prefix: str | None, n: int | tuple[int, int | None]) -> list[ca.SX]:
    kids = [c for c in el.children if c.name != "description"]
    lo, hi = (n, n) if isinstance(n, int) else n
    if len(kids) < lo or (hi is not None and len(kids) > hi):
        want = f"{lo}" if lo == hi else f"{lo}..{hi if hi is not None else 'n'}"
        raise el.error(f"<{el.name}> takes {want} arguments, found {len(kids)}")
    return [expression(c, props, prefix) for c in kids]


def _bool(x: ca.SX) -> ca.SX:
    return x != 0


_UNARY: dict[str, Callable[[ca.SX], ca.SX]] = {
    "abs": ca.fabs,
    "sqrt": ca.sqrt,
    "exp": ca.exp,
    "ln": ca.log,
    "log10": lambda x: ca.log(x) / math.log(10.0),
    "log2": lambda x: ca.log(x) / math.log(2.0),
    "sin": ca.sin,
    "cos": ca.cos,
    "tan": ca.tan,
    "asin": ca.asin,
    "acos": ca.acos,
    "atan": ca.atan,
    "toradians": lambda x: x * (math.pi / 180.0),
    "todegrees": lambda x: x * (180.0 / math.pi),
    "sign": lambda x: ca.if_else(x < 0, -1.0, 1.0),
    "floor": ca.floor,
    "ceil": ca.ceil,
    "integer": lambda x: ca.if_else(x < 0, ca.ceil(x), ca.floor(x)),
    "fraction": lambda x: x - ca.if_else(x < 0, ca.ceil(x), ca.floor(x)),
    "not": lambda x: ca.if_else(_bool(x), 0.0, 1.0),
}

_BINARY: dict[str, Callable[[ca.SX, ca.SX], ca.SX]] = {
    "quotient": lambda a, b: a / b,
    "pow": lambda a, b: a**b,
    "atan2": ca.atan2,
    "lt": lambda a, b: ca.if_else(a < b, 1.0, 0.0),
    "le": lambda a, b: ca.if_else(a <= b, 1.0, 0.0),
    "gt": lambda a, b: ca.if_else(a > b, 1.0, 0.0),
    "ge": lambda a, b: ca.if_else(a >= b, 1.0, 0.0),
    "eq": lambda a, b: ca.if_else(a == b, 1.0, 0.0),
    "nq": lambda a, b: ca.if_else(a != b, 1.0, 0.0),
}


def expression(el: Element, props: Properties, prefix: str | None = None) -> ca.SX:
    """The SX expression of one function-language element.

    Raises
    ------
    ModelError
        For an operation that is not supported or has the wrong number of arguments.
    """
    op = el.name
    if op in ("property", "p"):
        name = el.text.strip()
        if "#" in name:
            if prefix is None:
                raise el.error(f"property '{name}' uses '#' outside an indexed (engine) definition")
            name = name.replace("#", prefix)
        if "apply" in el.attrib:
            raise el.error("template functions ('apply' attribute) are not supported")
        return props.get(name, el)
    if op in ("value", "v"):
        return ca.SX(el.number())
    if op == "pi":
        return ca.SX(math.pi)
    if op in ("table", "t"):
        if el.attrib.get("type") == "internal":
            raise el.error("an internal table cannot be nested within a function")
        return table(el, props, prefix)
    if op == "product":
        out: ca.SX = ca.SX(1.0)
        for a in _args(el, props, prefix, (1, None)):
            out = out * a
        return out
    if op == "sum":
        out = ca.SX(0.0)
        for a in _args(el, props, prefix, (1, None)):
            out = out + a
        return out
    if op == "avg":
        args = _args(el, props, prefix, (1, None))
        return sum(args[1:], args[0]) / len(args)
    if op == "difference":
        args = _args(el, props, prefix, (1, None))
        out = args[0]
        for a in args[1:]:
            out = out - a
        return out
    if op in ("min", "max"):
        args = _args(el, props, prefix, (1, None))
        f = ca.fmin if op == "min" else ca.fmax
        out = args[0]
        for a in args[1:]:
            out = f(out, a)
        return out
    if op in ("and", "or"):
        args = [_bool(a) for a in _args(el, props, prefix, (1, None))]
        out = args[0]
        for a in args[1:]:
            out = ca.logic_and(out, a) if op == "and" else ca.logic_or(out, a)
        return ca.if_else(out, 1.0, 0.0)
    if op in _UNARY:
        (x,) = _args(el, props, prefix, 1)
        return _UNARY[op](x)
    if op in _BINARY:
        a, b = _args(el, props, prefix, 2)
        return _BINARY[op](a, b)
    if op == "ifthen":
        c, a, b = _args(el, props, prefix, 3)
        return ca.if_else(_bool(c), a, b)
    if op == "switch":
        args = _args(el, props, prefix, (2, None))
        index, options = args[0], args[1:]
        # JSBSim rounds the index to the nearest integer; beyond the options is an error there,
        # the last option here (the index is a model property, not user input at run time)
        out = options[-1]
        for i in range(len(options) - 2, -1, -1):
            out = ca.if_else(index + 0.5 < i + 1, options[i], out)
        return out
    if op == "interpolate1d":
        args = _args(el, props, prefix, (5, None))
        if len(args) % 2 == 0:
            raise el.error("<interpolate1d> takes an odd number of arguments (x, then x/y pairs)")
        x, pts = args[0], args[1:]
        try:
            bp = [float(ca.evalf(p)) for p in pts[0::2]]
        except RuntimeError:
            raise el.error("<interpolate1d> breakpoints must be constant values") from None
        return clamped_table_1d(bp, list(pts[1::2]), x, el)
    raise el.error(f"operation <{op}> is not supported by the schedgen JSBSim import")


def _ramp(x: ca.SX, bp: np.ndarray) -> list[ca.SX]:
    """The ramp basis ``[1, x - x0, max(0, x - x1), ...]`` at ``x`` clamped to ``[x0, x_n-1]``."""
    xc = ca.fmin(ca.fmax(x, bp[0]), bp[-1])
    return [ca.SX(1.0), xc - bp[0], *(ca.fmax(0, xc - b) for b in bp[1:-1])]


def _check_bp(bp: Sequence[float], el: Element, what: str) -> np.ndarray:
    a = np.asarray(bp, dtype=float)
    if a.size >= 2 and np.any(np.diff(a) <= 0):
        raise el.error(f"{what} breakpoints must be strictly increasing, got {a.tolist()}")
    return a


def clamped_table_1d(bp: Sequence[float], values: Sequence[ca.SX | float], x: ca.SX, el: Element) -> ca.SX:
    """Piecewise-linear interpolation of ``values`` over ``bp`` at ``x``, holding the end values."""
    a = _check_bp(bp, el, "table row")
    if a.size == 1:
        return ca.SX(values[0]) if not isinstance(values[0], ca.SX) else values[0]
    coeff = ramp_coefficients(a.tolist())
    basis = _ramp(x, a)
    out: ca.SX = ca.SX(0.0)
    for k in range(a.size):
        ck = sum((coeff[k, i] * values[i] for i in range(a.size) if coeff[k, i] != 0.0), ca.SX(0.0))
        out = out + ck * basis[k]
    return out


def _numbers(el: Element) -> list[list[float]]:
    rows = []
    for line in el.text.splitlines():
        line = line.strip()
        if line:
            try:
                rows.append([float(t) for t in line.split()])
            except ValueError:
                raise el.error(f"table data must be numbers, got line {line!r}") from None
    return rows


def _table2d(data: Element, row: ca.SX, col: ca.SX | None, n_vars: int) -> ca.SX:
    rows = _numbers(data)
    if not rows:
        raise data.error("empty <tableData>")
    if n_vars == 1:
        if any(len(r) != 2 for r in rows):
            raise data.error("a 1-D table needs two numbers per line (breakpoint, value)")
        bp = [r[0] for r in rows]
        return clamped_table_1d(bp, [r[1] for r in rows], row, data)
    header, body = rows[0], rows[1:]
    if not body or any(len(r) != len(header) + 1 for r in body):
        raise data.error(f"a 2-D table needs a header of column breakpoints and rows of 1 + {len(header)} numbers")
    assert col is not None
    rbp = _check_bp([r[0] for r in body], data, "table row")
    cbp = _check_bp(header, data, "table column")
    v = np.array([r[1:] for r in body], dtype=float)
    if cbp.size == 1:
        return clamped_table_1d(rbp.tolist(), v[:, 0].tolist(), row, data)
    if rbp.size == 1:
        return clamped_table_1d(cbp.tolist(), v[0].tolist(), col, data)
    # bilinear in each cell with both keys held at the table ends: the tensor product of the
    # clamped ramp bases (C = R_r V R_c^T), exact for piecewise-bilinear data
    C = ramp_coefficients(rbp.tolist()) @ v @ ramp_coefficients(cbp.tolist()).T
    C[np.abs(C) <= 1e-14 * max(1.0, float(np.abs(v).max()))] = 0.0
    br, bc = _ramp(row, rbp), _ramp(col, cbp)
    out: ca.SX = ca.SX(0.0)
    for i, bri in enumerate(br):
        inner: ca.SX = ca.SX(0.0)
        for j, bcj in enumerate(bc):
            if C[i, j] != 0.0:
                inner = inner + C[i, j] * bcj
        out = out + inner * bri
    return out


def table(el: Element, props: Properties, prefix: str | None = None) -> ca.SX:
    """A ``<table>`` with 1, 2 or 3 independent variables (``FGTable``), clamped at its ends."""
    keys: dict[str, ca.SX] = {}
    names: dict[str, str] = {}
    for iv in el.find_all("independentVar"):
        lookup = iv.attrib.get("lookup", "row").strip() or "row"
        lookup = {"axis1": "row", "axis2": "column", "axis3": "table"}.get(lookup, lookup)
        if lookup not in ("row", "column", "table"):
            raise iv.error(f"unknown lookup '{lookup}', expected row, column or table")
        if lookup in keys:
            raise iv.error(f"two independent variables with lookup '{lookup}'")
        name = iv.text.strip()
        if "#" in name:
            if prefix is None:
                raise iv.error(f"property '{name}' uses '#' outside an indexed (engine) definition")
            name = name.replace("#", prefix)
        keys[lookup] = props.get(name, iv)
        names[lookup] = name
    datas = el.find_all("tableData")
    if not datas:
        raise el.error("a table needs <tableData>")
    unknown = [c.name for c in el.children if c.name not in ("independentVar", "tableData", "description")]
    if unknown:
        raise el.error(f"unsupported child <{unknown[0]}> in <table>")
    n_vars = len(keys)
    if n_vars == 0:
        raise el.error("a table needs at least one <independentVar> (internal tables are not supported here)")
    if n_vars == 1 and "row" not in keys or n_vars == 2 and set(keys) != {"row", "column"}:
        raise el.error(f"independent variables {sorted(keys)} do not fit a {n_vars}-D table")
    for d in datas:
        rows = _numbers(d)
        if n_vars == 1:
            props.record_range(names["row"], [r[0] for r in rows])
        elif len(rows) > 1:
            props.record_range(names["row"], [r[0] for r in rows[1:]])
            props.record_range(names["column"], rows[0])
    if n_vars < 3:
        if len(datas) != 1:
            raise el.error(f"a {n_vars}-D table has one <tableData>, found {len(datas)}")
        return _table2d(datas[0], keys["row"], keys.get("column"), n_vars)
    if n_vars > 3:
        raise el.error("tables with more than 3 independent variables are not supported")
    try:
        outer = [float(d.attrib["breakPoint"]) for d in datas]
    except (KeyError, ValueError):
        raise el.error("every <tableData> of a 3-D table needs a numeric 'breakPoint' attribute") from None
    props.record_range(names["table"], outer)
    inner = [_table2d(d, keys["row"], keys["column"], 2) for d in datas]
    return clamped_table_1d(outer, inner, keys["table"], el)


def check_known_ops() -> tuple[str, ...]:
    """The names of the supported operations (for documentation and tests)."""
    return tuple(sorted({"property", "p", "value", "v", "pi", "table", "t", "product", "sum", "avg", "difference",
                         "min", "max", "and", "or", "ifthen", "switch", "interpolate1d", *_UNARY, *_BINARY}))

