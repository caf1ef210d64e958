"""Read a chart file safely with lxml and map each element and attribute to line and column.

The parser never touches the network, loads no DTD, expands no entity and refuses huge trees;
a DOCTYPE (the carrier of entity declarations) is an error. Only regular files are read
(never a FIFO or a device, which could block), files over :data:`MAX_BYTES` are refused
before reading, and only UTF-8 charts are parsed (the DOCTYPE refusal looks at UTF-8 bytes).
lxml reports only the line of an element (the line where its start tag ends), so
:class:`SourceMap` finds each start tag in the text to recover the column.
"""

from __future__ import annotations

import re
import stat
from bisect import bisect_right
from functools import lru_cache
from pathlib import Path

from lxml import etree

from slamrt.chart.model import Where
from slamrt.errors import ChartError

MAX_BYTES = 5 * 1024 * 1024
_TRAILING_POS = re.compile(r",\s*line \d+, column \d+\s*$")


def read_bytes(path: str | Path) -> bytes:
    """The file's bytes, or a ChartError naming the file (missing, not a regular file such as
    a folder, FIFO or device, too large). Nothing but a regular file is ever opened."""
    p = Path(path)
    try:
        info = p.stat()
        if stat.S_ISDIR(info.st_mode):
            raise ChartError("is a folder, expected an SCXML chart file", path=p)
        if not stat.S_ISREG(info.st_mode) or _is_device_path(p):
            raise ChartError(
                "is not a regular file (a FIFO, socket or device); expected an SCXML chart file",
                path=p,
            )
        if info.st_size > MAX_BYTES:
            raise ChartError(
                f"chart file is {info.st_size} bytes, more than the limit of {MAX_BYTES} bytes",
                path=p,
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


def _is_device_path(path: Path) -> bool:
    """Whether ``path`` lies under ``/dev`` (after resolving links): never read as a chart."""
    try:
        resolved = path.resolve()
    except (OSError, RuntimeError):
        return False
    return resolved.parts[:2] == ("/", "dev")


_BOMS = (
    (b"\x00\x00\xfe\xff", "UTF-32"),
    (b"\xff\xfe\x00\x00", "UTF-32"),
    (b"\xfe\xff", "UTF-16"),
    (b"\xff\xfe", "UTF-16"),
)
_DECLARED = re.compile(rb"\A(?:\xef\xbb\xbf)?\s*<\?xml\b[^>]*?\bencoding\s*=\s*[\"']([^\"']*)[\"']")
_UTF8_NAMES = {"utf-8", "utf8", "us-ascii", "ascii"}


def check_encoding(data: bytes, path: str | Path) -> None:
    """Refuse a chart that is not UTF-8 (or ASCII) before any parsing.

    UTF-16 and UTF-32 (by their byte order mark, or by the NUL bytes of their first character,
    which is how the XML parser would detect them), EBCDIC and any other declared encoding
    are refused, so the DOCTYPE refusal, which looks at the bytes, sees every
    chart that reaches the parser.
    """
    for bom, name in _BOMS:
        if data.startswith(bom):
            raise ChartError(f"chart file is {name} encoded; charts must be UTF-8", path=path)
    if b"\x00" in data[:4] or data.startswith(b"\x4c\x6f\xa7\x94"):
        raise ChartError(
            "chart file starts like UTF-16, UTF-32 or EBCDIC text (NUL or EBCDIC bytes in its "
            "first four); charts must be UTF-8",
            path=path,
            line=1,
        )
    declared = _DECLARED.match(data[:1024])
    if declared is not None:
        name = declared.group(1).decode("ascii", errors="replace")
        if name.strip().lower() not in _UTF8_NAMES:
            raise ChartError(
                f"chart file declares encoding {name!r}; charts must be UTF-8",
                path=path,
                line=1,
            )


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
    check_encoding(data, path)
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


_TAG_BODY = re.compile(r"""(?:[^>"']+|"[^"]*"|'[^']*')*""")


def _tag_end(text: str, start: int) -> int:
    """Offset of the ``>`` closing the start tag at ``start`` (quotes respected)."""
    match = _TAG_BODY.match(text, start)
    end = match.end() if match else start
    return end if end < len(text) else len(text)


@lru_cache(maxsize=1024)
def _start_tag(qname: str) -> re.Pattern[str]:
    return re.compile(rf"<{re.escape(qname)}(?=[\s/>])")


@lru_cache(maxsize=1024)
def _attribute_pattern(local: str) -> re.Pattern[str]:
    return re.compile(rf"(?<![\w:.-])(?:[\w.-]+:)?{re.escape(local)}\s*=\s*([\"'])")


def _refuse_doctype(data: bytes, path: str | Path) -> None:
    """Refuse a DOCTYPE before parsing, so no entity is ever declared, expanded or fetched
    (the bytes are UTF-8: :func:`check_encoding` refused every other encoding)."""
    offset = data.find(b"<!DOCTYPE")
    if offset >= 0:
        before = data[:offset].decode("utf-8", errors="replace")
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
            match = _start_tag(qname).search(self.text, cursor)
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
        match = _attribute_pattern(local).search(self.text, start, end)
        if match is None:
            return self.where(element)
        if value_offset < 0:
            return self.where_offset(match.start())
        return self.where_offset(match.end() + value_offset)
