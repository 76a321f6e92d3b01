"""Reading JSBSim XML files: a small element tree with line numbers, units and file references.

JSBSim configuration files (aircraft, engine, thruster) are plain XML. Each element here keeps its
file and line, so that every error names the element and where it is (``file.xml:123 <element>``).
Numbers carry a ``unit`` attribute; :func:`to_unit` converts with the factors of JSBSim's own
``FGXMLElement`` conversion table (``FGXMLElement.cpp``), so that the imported model uses the same
constants as the simulator.
"""

from __future__ import annotations

import math
import xml.parsers.expat
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from schedgen.errors import ModelError

__all__ = ["FT_PER_M", "LB_PER_KG", "Element", "parse_file", "to_unit"]

FT_PER_M = 3.2808399
LB_PER_KG = 1.0 / 0.45359237


def _conversions() -> dict[tuple[str, str], float]:
    """JSBSim's unit conversion table (``FGXMLElement.cpp``), the same factors and derivations."""
    c: dict[tuple[str, str], float] = {}

    def pair(a: str, b: str, f: float) -> None:
        c[(a, b)] = f
        c[(b, a)] = 1.0 / f

    pair("M", "FT", 3.2808399)
    pair("CM", "FT", 0.032808399)
    pair("KM", "FT", 3280.8399)
    pair("FT", "IN", 12.0)
    pair("IN", "M", (1.0 / 12.0) * (1.0 / 3.2808399))
    pair("M2", "FT2", 3.2808399**2)
    pair("CM2", "FT2", 0.032808399**2)
    pair("M2", "IN2", (3.2808399 * 12.0) ** 2)
    pair("FT2", "IN2", 144.0)
    pair("IN3", "CC", 16.387064)
    pair("FT3", "IN3", 1728.0)
    pair("M3", "FT3", 35.3146667)
    pair("LTR", "IN3", 61.0237441)
    pair("GAL", "FT3", 0.133681)
    pair("IN3", "GAL", (1.0 / 1728.0) / 0.133681)
    pair("LTR", "GAL", 61.0237441 * (1.0 / 1728.0) / 0.133681)
    pair("LBS", "KG", 0.45359237)
    pair("SLUG", "KG", 14.59390)
    pair("SLUG", "LBS", 14.59390 / 0.45359237)
    pair("SLUG*FT2", "KG*M2", 1.35594)
    pair("RAD", "DEG", 180.0 / math.pi)
    pair("RAD/SEC", "DEG/SEC", 180.0 / math.pi)
    pair("LBS/FT", "N/M", 14.5939)
    pair("LBS/FT/SEC", "N/M/SEC", 14.5939)
    pair("WATTS", "HP", 0.001341022)
    pair("N", "LBS", 0.22482)
    pair("KTS", "FT/SEC", 1.6878098571)
    pair("M/S", "FT/S", 3.2808399)
    pair("M/SEC", "FT/SEC", 3.2808399)
    pair("KM/SEC", "FT/SEC", 3280.8399)
    pair("FT*LBS", "N*M", 1.35581795)
    pair("INHG", "PSF", 70.7180803)
    pair("ATM", "INHG", 29.9246899)
    pair("PSI", "INHG", 2.03625437)
    pair("INHG", "PA", 3386.0)
    pair("LBS/FT2", "N/M2", 14.5939 / (1.0 / 3.2808399))
    pair("LBS/FT2", "PA", 14.5939 / (1.0 / 3.2808399))
    pair("KG/MIN", "LBS/MIN", 1.0 / 0.45359237)
    pair("KG/SEC", "LBS/SEC", 1.0 / 0.45359237)
    pair("LBS/HP*HR", "KG/KW*HR", 0.6083)
    pair("KG/L", "LBS/GAL", 8.3454045)
    pair("M3/SEC2", "FT3/SEC2", 35.3146667)
    return c


_CONVERT = _conversions()


@dataclass
class Element:
    """One XML element: name, attributes, text, children and where it was read from."""

    name: str
    attrib: dict[str, str]
    file: Path
    line: int
    children: list[Element] = field(default_factory=list)
    text: str = ""

    def where(self) -> str:
        """``file.xml:line <name>`` for messages."""
        return f"{self.file}:{self.line} <{self.name}>"

    def error(self, what: str) -> ModelError:
        """A one-line :class:`ModelError` naming this element and its file."""
        return ModelError(f"jsbsim: {self.where()}: {what}")

    def find(self, name: str) -> Element | None:
        """The first child called ``name``."""
        return next((c for c in self.children if c.name == name), None)

    def find_all(self, name: str) -> list[Element]:
        """All children called ``name``."""
        return [c for c in self.children if c.name == name]

    def iter(self) -> Iterator[Element]:
        """This element and all its descendants, depth first."""
        yield self
        for c in self.children:
            yield from c.iter()

    def number(self) -> float:
        """The text as a number."""
        try:
            return float(self.text.strip())
        except ValueError:
            raise self.error(f"expected a number, got {self.text.strip()!r}") from None

    def value(self, unit: str | None = None) -> float:
        """The text as a number converted to ``unit`` from the element's ``unit`` attribute."""
        x = self.number()
        return x if unit is None else to_unit(x, self.attrib.get("unit", unit), unit, self)

    def child_value(self, name: str, unit: str | None = None, default: float | None = None) -> float:
        """The number in child ``name`` (converted to ``unit``); ``default`` if absent."""
        c = self.find(name)
        if c is None:
            if default is None:
                raise self.error(f"missing <{name}>")
            return default
        return c.value(unit)

    def triplet(self, unit: str) -> tuple[float, float, float]:
        """The ``<x>``, ``<y>``, ``<z>`` children in ``unit`` (missing ones are 0, as in JSBSim)."""
        src = self.attrib.get("unit", unit)
        out = []
        for axis in ("x", "y", "z"):
            c = self.find(axis)
            out.append(0.0 if c is None else to_unit(c.number(), src, unit, c))
        return out[0], out[1], out[2]


def to_unit(x: float, src: str, dst: str, where: Element | None = None) -> float:
    """Convert ``x`` from unit ``src`` to ``dst`` with JSBSim's factors.

    Raises
    ------
    ModelError
        For a conversion JSBSim's table (as reproduced here) does not have.
    """
    src, dst = src.strip().upper(), dst.strip().upper()
    if src == dst:
        return x
    factor = _CONVERT.get((src, dst))
    if factor is None:
        msg = f"unit '{src}' cannot be converted to '{dst}'"
        raise where.error(msg) if where is not None else ModelError(f"jsbsim: {msg}")
    return x * factor


#: Longest value of an ``<!ENTITY>`` declaration accepted.
MAX_ENTITY_CHARS = 10_000


def parse_file(path: Path) -> Element:
    """Parse one XML file into an :class:`Element` tree (comments dropped, text stripped later).

    Raises
    ------
    ModelError
        If the file cannot be read or is not well-formed XML (with the line of the fault).
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ModelError(f"jsbsim: cannot read '{path}': {exc.strerror or exc}") from None
    parser = xml.parsers.expat.ParserCreate()
    stack: list[Element] = []
    root: list[Element] = []

    def start(name: str, attrib: dict[str, str]) -> None:
        el = Element(name, dict(attrib), path, parser.CurrentLineNumber)
        if stack:
            stack[-1].children.append(el)
        else:
            root.append(el)
        stack.append(el)

    def end(name: str) -> None:
        stack.pop()

    def chars(text: str) -> None:
        if stack:
            stack[-1].text += text

    def entity(name: str, is_parameter: int, value: str | None, base: Any, system_id: str | None,
               public_id: str | None, notation: str | None) -> None:
        # JSBSim files declare small literal entities (<!ENTITY left "1">); an entity that refers
        # to another (the "billion laughs" bomb: exponential expansion, a hang) or to an external
        # file (it would read /etc/passwd into the model) is refused
        where = f"jsbsim: {path}:{parser.CurrentLineNumber}: <!ENTITY {name}>"
        if value is None or system_id is not None or public_id is not None:
            raise ModelError(f"{where}: an external entity is not allowed; expected a literal value")
        if "&" in value or "%" in value or len(value) > MAX_ENTITY_CHARS:
            raise ModelError(f"{where}: an entity that refers to other entities or holds more than "
                             f"{MAX_ENTITY_CHARS:,} characters is not allowed; expected a literal value")

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = chars
    parser.EntityDeclHandler = entity
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise ModelError(f"jsbsim: {path}:{exc.lineno}: not well-formed XML ({xml.parsers.expat.errors.messages[exc.code]})") from None
    if not root:
        raise ModelError(f"jsbsim: {path}: no XML element found")
    return root[0]
