"""Read a chart file safely with lxml and map each element and attribute to line and column.

The parser never touches the network, loads no DTD, expands no entity and refuses huge trees;
a DOCTYPE (the carrier of entity declarations) is an error. Files over :data:`MAX_BYTES` are
refused before parsing. lxml reports only the line of an element (the line where its start
tag ends), so :class:`SourceMap` finds each start tag in the text to recover the column.
"""

from __future__ import annotations

import re
from bisect import bisect_right
from pathlib import Path

from lxml import etree

from slamrt.chart.model import Where
from slamrt.errors import ChartError

MAX_BYTES = 5 * 1024 * 1024
_TRAILING_POS = re.compile(r",\s*line \d+, column \d+\s*$")


def read_bytes(path: str | Path) -> bytes:
    """The file's bytes, or a ChartError naming the file (missing, folder, too large)."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if p.is_dir():
            raise ChartError("is a folder, expected an SCXML chart file", path=p)
        if size > MAX_BYTES:
            raise ChartError(
                f"chart file is {size} bytes, more than the limit of {MAX_BYTES} bytes", path=p
            )
        with p.open("rb") as handle:
            data = handle.read(MAX_BYTES + 1)
    except FileNotFoundError:
        raise ChartError("chart file not found", path=p) from None
    except PermissionError:
        raise ChartError("chart file cannot be read (permission denied)", path=p) from None
    except OSError as exc:
        raise ChartError(f"chart file cannot be read: {exc.strerror or exc}", path=p) from exc
    if len(data) > MAX_BYTES:
        raise ChartError(f"chart file is larger than the limit of {MAX_BYTES} bytes", path=p)
    return data


def _parser() -> etree.XMLParser:
    return etree.XMLParser(
        resolve_entities=False,
        no_network=True,
        load_dtd=False,
        dtd_validation=False,
        huge_tree=False,
        remove_blank_text=False,
        remove_comments=False,
    )


def parse_xml(data: bytes, path: str | Path) -> tuple[etree._Element, str]:
    """Parse chart bytes; returns the root element and the decoded text.

    Raises:
        ChartError: empty file, malformed XML (with line and column), or a DOCTYPE.
    """
    if not data.strip():
        raise ChartError(
            "chart file is empty, expected an SCXML document", path=path, line=1, column=1
        )
    _refuse_doctype(data, path)
    try:
        root = etree.fromstring(data, _parser())
    except etree.XMLSyntaxError as exc:
        line, column = exc.position if exc.position else (exc.lineno, None)
        message = _TRAILING_POS.sub("", exc.msg or "malformed XML")
        raise ChartError(
            f"malformed XML: {message}", path=path, line=line or None, column=column or None
        ) from None
    except ValueError as exc:  # e.g. unicode string with an encoding declaration
        raise ChartError(f"malformed XML: {exc}", path=path) from None
    text = data.decode("utf-8", errors="replace")
    docinfo = root.getroottree().docinfo
    if docinfo.doctype or docinfo.internalDTD is not None or "<!ENTITY" in text:
        offset = max(text.find("<!DOCTYPE"), 0)
        line = text.count("\n", 0, offset) + 1
        column = offset - (text.rfind("\n", 0, offset) + 1) + 1
        raise ChartError(
            "DOCTYPE and entity declarations are not allowed in a chart",
            path=path,
            line=line,
            column=column,
        )
    return root, text


def _tag_end(text: str, start: int) -> int:
    """Offset of the ``>`` closing the start tag at ``start`` (quotes respected)."""
    quote = ""
    for index in range(start, len(text)):
        char = text[index]
        if quote:
            if char == quote:
                quote = ""
        elif char in "\"'":
            quote = char
        elif char == ">":
            return index
    return len(text)


def _refuse_doctype(data: bytes, path: str | Path) -> None:
    """Refuse a DOCTYPE before parsing, so no entity is ever declared, expanded or fetched."""
    for marker, encoding in (
        (b"<!DOCTYPE", "utf-8"),
        ("<!DOCTYPE".encode("utf-16-le"), "utf-16-le"),
        ("<!DOCTYPE".encode("utf-16-be"), "utf-16-be"),
    ):
        offset = data.find(marker)
        if offset >= 0:
            before = data[:offset].decode(encoding, errors="replace")
            line = before.count("\n") + 1
            column = len(before) - (before.rfind("\n") + 1) + 1
            raise ChartError(
                "DOCTYPE and entity declarations are not allowed in a chart",
                path=path,
                line=line,
                column=column,
            )


class SourceMap:
    """Line and column of elements and attributes, found by scanning the source text."""

    def __init__(self, root: etree._Element, text: str) -> None:
        self.text = text
        self._line_starts = [0] + [m.end() for m in re.finditer("\n", text)]
        self._start: dict[etree._Element, int] = {}
        self._locate(root)

    def _locate(self, root: etree._Element) -> None:
        cursor = 0
        preceding = list(root.itersiblings(preceding=True))[::-1]
        for node in [*preceding, *root.iter()]:
            if isinstance(node, etree._Comment):
                start = self.text.find("<!--", cursor)
                end = self.text.find("-->", start + 4) if start >= 0 else -1
                cursor = end + 3 if end >= 0 else cursor
                continue
            if isinstance(node, etree._ProcessingInstruction | etree._Entity):
                start = self.text.find("<?", cursor)
                end = self.text.find("?>", start + 2) if start >= 0 else -1
                cursor = end + 2 if end >= 0 else cursor
                continue
            if not isinstance(node.tag, str):
                continue
            local = etree.QName(node).localname
            qname = f"{node.prefix}:{local}" if node.prefix else local
            match = re.compile(rf"<{re.escape(qname)}(?=[\s/>])").search(self.text, cursor)
            if match is None:
                continue
            self._start[node] = match.start()
            cursor = match.end()

    def where_offset(self, offset: int) -> Where:
        index = bisect_right(self._line_starts, offset) - 1
        return Where(index + 1, offset - self._line_starts[index] + 1)

    def where(self, element: etree._Element) -> Where:
        """Position of the element's ``<``; falls back to lxml's line, column 1."""
        offset = self._start.get(element)
        if offset is None:
            return Where(element.sourceline or 0, 1)
        return self.where_offset(offset)

    def attribute(self, element: etree._Element, name: str, value_offset: int = -1) -> Where:
        """Position of attribute ``name`` (local name); with ``value_offset`` >= 0, of that
        character inside the value (exact when the value holds no entity references)."""
        start = self._start.get(element)
        if start is None:
            return self.where(element)
        end = _tag_end(self.text, start)
        local = name.split("}")[-1]
        pattern = re.compile(rf"(?<![\w:.-])(?:[\w.-]+:)?{re.escape(local)}\s*=\s*([\"'])")
        match = pattern.search(self.text, start, end)
        if match is None:
            return self.where(element)
        if value_offset < 0:
            return self.where_offset(match.start())
        return self.where_offset(match.end() + value_offset)
