"""The pages' common layout: the jinja2 environment over ``templates/``, :func:`render_page`, and
the number formats of the tables.

Every page template extends ``base.html`` (the shared CSS, the header with the title and the
page's header lines, the footer); ``macros.html`` has the table and figure macros.

Escaping: the environment has ``autoescape=True``, and every ``{{ expression }}`` that is not
already :class:`~markupsafe.Markup` is escaped with :func:`html.escape` (``&quot;`` and ``&#x27;``
for quotes, the entities the pages have always used) before jinja2's own escaping sees it. Python
code hands data to the templates as plain values; the few fragments it formats itself
(a highlighted cell, a unit with a superscript) are built by :func:`markup`, which escapes the
values it puts in the same way.
"""

from __future__ import annotations

import html
import math
from pathlib import Path
from typing import Any

import jinja2
from markupsafe import Markup

from musdisc import __version__

__all__ = ["DASH", "count", "fmt", "markup", "num", "number", "render_page", "span"]

#: What a table shows for a missing number.
DASH = "\u2013"


def number(x: Any) -> float:
    """A JSON number (or null) as a float (NaN for null or anything that is not a number)."""
    if x is None:
        return math.nan
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def num(x: Any, sig: int = 3) -> str:
    """A number for a table, to ``sig`` significant digits; a dash when missing."""
    v = number(x)
    if not math.isfinite(v):
        return DASH
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 1e6 or a < 1e-3:
        return f"{v:.{sig - 1}e}"
    if a >= 10**sig:
        return f"{v:.0f}"
    return f"{v:.{sig}g}"


def count(x: Any) -> str:
    """A whole number for a table; a dash when missing."""
    v = number(x)
    return str(int(v)) if math.isfinite(v) else DASH


def fmt(x: Any, spec: str) -> str:
    """``format(x, spec)``: the template spelling of an f-string's ``{x:spec}``."""
    return format(x, spec)


def _escape(value: Any) -> Any:
    """The environment's ``finalize``: html.escape for plain values, Markup passed through."""
    if hasattr(value, "__html__"):
        return value
    if value is None:
        return ""
    return Markup(html.escape(str(value), quote=True))


def markup(template: str, *values: Any) -> Markup:
    """A pre-rendered fragment: ``template`` (HTML, ``{}`` placeholders) with ``values`` escaped
    as the templates escape them (Markup values are put in as they are)."""
    return Markup(template).format(*(_escape(v) for v in values))


def span(cls: str, text: Any) -> Markup:
    """``<span class='cls'>text</span>``, the text escaped."""
    return markup("<span class='{}'>{}</span>", cls, text)


_ENV = jinja2.Environment(
    loader=jinja2.FileSystemLoader(Path(__file__).resolve().parent / "templates"),
    autoescape=True,
    finalize=_escape,
    undefined=jinja2.StrictUndefined,
    trim_blocks=True,
    lstrip_blocks=True,
    keep_trailing_newline=True,
)
_ENV.filters.update(num=num, count=count, fmt=fmt)
_ENV.globals.update(musdisc_version=__version__, DASH=DASH)


def render_page(template: str, **context: Any) -> str:
    """The page ``template`` (a name under ``templates/``) rendered with ``context``."""
    return _ENV.get_template(template).render(**context)
