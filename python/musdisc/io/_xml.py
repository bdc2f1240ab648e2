"""XML with line numbers, for every OpenSim reader (models, ExternalLoads, actuator sets).

:func:`parse_xml` builds a light tree of :class:`Node` (tag, attributes, text, children and the
line each element starts on), so that every error can name the file, the line and the element.
"""

from __future__ import annotations

import math
import re
import xml.parsers.expat
from dataclasses import dataclass, field
from pathlib import Path

from musdisc.errors import MalformedFileError, MissingFileError
from musdisc.io.paths import is_file, read_bytes

__all__ = ["Node", "child_text", "find", "floats", "load_xml", "malformed", "parse_xml", "xml_bool"]


@dataclass(eq=False)
class Node:
    tag: str
    attrib: dict[str, str]
    line: int
    parent: Node | None = None
    children: list[Node] = field(default_factory=list)
    _text: list[str] = field(default_factory=list)

    @property
    def text(self) -> str:
        return "".join(self._text).strip()

    @property
    def name(self) -> str:
        return self.attrib.get("name", "")

    def child(self, tag: str) -> Node | None:
        for c in self.children:
            if c.tag == tag:
                return c
        return None

    def objects(self) -> list[Node]:
        """The elements of a Set: the children of its ``<objects>``."""
        obj = self.child("objects")
        return [] if obj is None else list(obj.children)

    def describe(self) -> str:
        return f"<{self.tag} name={self.name!r}>" if self.name else f"<{self.tag}>"


def xml_bool(path: Path, node: Node, tag: str, default: bool) -> bool:
    """The boolean child ``tag`` of ``node`` (true/false/1/0, any case), ``default`` when absent
    or empty; a MalformedFileError naming the file and line otherwise."""
    c = node.child(tag)
    if c is None or not c.text:
        return default
    t = c.text.lower()
    if t in ("true", "1"):
        return True
    if t in ("false", "0"):
        return False
    raise MalformedFileError(
        f"{path} line {c.line}: {c.describe()}: expected true or false, found {c.text!r}"
    )


#: the deepest nesting of elements :func:`parse_xml` accepts (OpenSim models nest about 15 deep)
MAX_DEPTH = 200


def parse_xml(data: bytes, path: Path) -> Node:
    head = data[:200].decode("ascii", errors="replace")
    m = re.search(r"""encoding\s*=\s*["']([A-Za-z0-9_.-]+)["']""", head)
    declared = (m.group(1) if m else "utf-8").lower().replace("_", "-")
    if declared in ("utf-8", "utf8"):
        try:
            data.decode("utf-8")
        except UnicodeDecodeError:
            # declared UTF-8 but holds Latin-1 bytes (accented names in credits): read as Latin-1
            data = data.decode("latin-1").encode("utf-8")
    parser = xml.parsers.expat.ParserCreate()
    root: list[Node] = []
    stack: list[Node] = []

    def start(tag: str, attrib: dict[str, str]) -> None:
        if len(stack) >= MAX_DEPTH:  # the readers walk the tree recursively
            raise MalformedFileError(
                f"{path} line {parser.CurrentLineNumber}: <{tag}> is nested {len(stack) + 1} elements deep "
                f"(at most {MAX_DEPTH}; OpenSim files nest about 15)"
            )
        node = Node(tag, dict(attrib), parser.CurrentLineNumber, stack[-1] if stack else None)
        if stack:
            stack[-1].children.append(node)
        else:
            root.append(node)
        stack.append(node)

    def end(tag: str) -> None:
        stack.pop()

    def chars(text: str) -> None:
        if stack:
            stack[-1]._text.append(text)

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = chars
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as e:
        raise MalformedFileError(
            f"{path} line {e.lineno}: not well-formed XML ({xml.parsers.expat.errors.messages[e.code]}); "
            "is this an OpenSim .osim file?"
        ) from None
    except (LookupError, ValueError) as e:  # the XML declaration names an unknown or multi-byte encoding
        raise MalformedFileError(
            f"{path}: the XML declaration's encoding cannot be read ({e}); save the file as UTF-8"
        ) from None
    return root[0]


def load_xml(path: Path, what: str) -> Node:
    """The root element of the XML file ``path``; MissingFileError naming ``what`` if absent."""
    if not is_file(path, f"{what} file"):
        raise MissingFileError(f"{what} file {path} does not exist; check the path")
    root = parse_xml(read_bytes(path, f"{what} file"), path)
    return root


def find(root: Node, tag: str) -> Node | None:
    """The first element ``tag`` at or below ``root`` (depth first), or None."""
    if root.tag == tag:
        return root
    for c in root.children:
        found = find(c, tag)
        if found is not None:
            return found
    return None


def child_text(node: Node, tag: str, default: str = "") -> str:
    """The stripped text of the child ``tag`` of ``node``, ``default`` when absent."""
    c = node.child(tag)
    return default if c is None else c.text


def malformed(path: Path, node: Node, what: str) -> MalformedFileError:
    """A MalformedFileError naming the file, the line and the element."""
    return MalformedFileError(f"{path} line {node.line}: {node.describe()}: {what}")


def floats(path: Path, node: Node, n: int) -> list[float]:
    """Exactly ``n`` numbers (no NaN) from the text of ``node``; MalformedFileError otherwise."""
    try:
        values = [float(t) for t in node.text.split()]  # float() reads inf, -infinity, nan
    except ValueError:
        raise malformed(path, node, f"expected {n} number(s), found {node.text!r}") from None
    if len(values) != n or any(math.isnan(v) for v in values):
        raise malformed(path, node, f"expected {n} number(s), found {node.text!r}")
    return values
