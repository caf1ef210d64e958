"""Structural check of a chart: which element may hold which, with which attributes.

This is the table form of the shipped RelaxNG schema (``schema/slamchart.rng``): the schema is
the published contract and is tested to agree with this table, but the table gives messages
that name the element, the allowed alternatives and a likely misspelling. Elements only a
trusted chart may use (datamodel, script, assign, if, foreach, invoke, ...) are errors in an
untrusted one. The children of ``<content>`` are not checked (inline documents, data).
"""

from __future__ import annotations

import difflib
from functools import lru_cache
from pathlib import Path

from lxml import etree

from slamrt.chart.diagnostics import Report
from slamrt.chart.model import SCXML_NS, SLAM_NS
from slamrt.chart.xmlread import SourceMap

SCHEMA_PATH = Path(__file__).parent / "schema" / "slamchart.rng"
"""The RelaxNG schema of untrusted charts, shipped with the package."""

_EXEC = ("raise", "log", "send", "slam:call")
_EXEC_TRUSTED = ("assign", "script", "if", "foreach", "cancel")

# element -> (attributes, trusted-only attributes, children, trusted-only children)
TABLE: dict[str, tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...], tuple[str, ...]]] = {
    "scxml": (
        ("version", "initial", "name", "datamodel"),
        ("binding",),
        ("state", "parallel", "final", "slam:event"),
        ("datamodel", "script"),
    ),
    "state": (
        ("id", "initial"),
        (),
        ("onentry", "onexit", "transition", "initial", "state", "parallel", "final", "history"),
        ("datamodel", "invoke"),
    ),
    "parallel": (
        ("id",),
        (),
        ("onentry", "onexit", "transition", "state", "parallel", "history"),
        ("datamodel", "invoke"),
    ),
    "final": (("id",), (), ("onentry", "onexit"), ("donedata",)),
    "initial": ((), (), ("transition",), ()),
    "history": (("id", "type"), (), ("transition",), ()),
    "transition": (("event", "cond", "target", "type"), (), _EXEC, _EXEC_TRUSTED),
    "onentry": ((), (), _EXEC, _EXEC_TRUSTED),
    "onexit": ((), (), _EXEC, _EXEC_TRUSTED),
    "raise": (("event",), (), (), ()),
    "log": (("label",), ("expr",), (), ()),
    "send": (
        ("event", "delay"),
        (
            "eventexpr",
            "target",
            "targetexpr",
            "type",
            "typeexpr",
            "id",
            "idlocation",
            "delayexpr",
            "namelist",
        ),
        (),
        ("param", "content"),
    ),
    "slam:call": (("op",), (), (), ()),
    "slam:event": (("name",), (), (), ()),
    # trusted-only elements
    "datamodel": ((), (), (), ("data",)),
    "data": ((), ("id", "src", "expr"), (), ()),
    "script": ((), ("src",), (), ()),
    "assign": ((), ("location", "expr"), (), ()),
    "if": ((), ("cond",), (), (*_EXEC, *_EXEC_TRUSTED, "elseif", "else")),
    "elseif": ((), ("cond",), (), ()),
    "else": ((), (), (), ()),
    "foreach": ((), ("array", "item", "index"), (), _EXEC + _EXEC_TRUSTED),
    "cancel": ((), ("sendid", "sendidexpr"), (), ()),
    "param": ((), ("name", "expr", "location"), (), ()),
    "content": ((), ("expr",), (), ()),
    "donedata": ((), (), (), ("param", "content")),
    "invoke": (
        (),
        ("type", "typeexpr", "src", "srcexpr", "id", "idlocation", "namelist", "autoforward"),
        (),
        ("param", "content", "finalize"),
    ),
    "finalize": ((), (), (), _EXEC + _EXEC_TRUSTED),
}

REQUIRED = {
    "raise": ("event",),
    "slam:call": ("op",),
    "slam:event": ("name",),
    "history": ("id",),
}


def element_name(element: etree._Element) -> str | None:
    """``state``, ``slam:call``, ...; None for comments and namespaces we do not know."""
    tag = element.tag
    if not isinstance(tag, str):
        return None
    return _name_of_tag(tag)


@lru_cache(maxsize=4096)
def _name_of_tag(tag: str) -> str | None:
    namespace, _, local = tag[1:].rpartition("}") if tag.startswith("{") else ("", "", tag)
    if namespace in (SCXML_NS, ""):
        return local
    if namespace == SLAM_NS:
        return f"slam:{local}"
    return None


def _hint(name: str, options: list[str]) -> str:
    close = difflib.get_close_matches(name, options, n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def check_structure(root: etree._Element, smap: SourceMap, report: Report, trusted: bool) -> bool:
    """Append structural problems to ``report``; returns False when the root is not ``scxml``."""
    if element_name(root) != "scxml":
        qname = etree.QName(root)
        report.error(
            smap.where(root),
            f"root element is <{qname.localname}> in namespace '{qname.namespace or ''}'; "
            f'expected <scxml xmlns="{SCXML_NS}">',
        )
        return False
    if etree.QName(root).namespace is None:
        report.warning(smap.where(root), f'<scxml> has no namespace; expected xmlns="{SCXML_NS}"')
    _check(root, "scxml", smap, report, trusted)
    return True


def _check(element: etree._Element, name: str, smap: SourceMap, rep: Report, trusted: bool):
    attrs, t_attrs, kids, t_kids = TABLE[name]
    allowed_attrs = list(attrs) + list(t_attrs)
    for key in element.attrib:
        qname = etree.QName(key)
        local = qname.localname
        if qname.namespace not in (None, SLAM_NS) and qname.namespace != SCXML_NS:
            continue  # foreign namespaces (xml:, editors' metadata) are ignored
        shown = f"slam:{local}" if qname.namespace == SLAM_NS else local
        if qname.namespace is None and local in t_attrs and not trusted:
            rep.error(
                smap.attribute(element, key),
                f"attribute '{local}' of <{name}> is only allowed in trusted charts "
                "(it holds an expression)",
            )
        elif qname.namespace is None and (local in attrs or (local in t_attrs and trusted)):
            continue
        else:
            msg = f"unknown attribute '{shown}' on <{name}>" + _hint(local, allowed_attrs)
            if trusted and qname.namespace is None:
                rep.warning(smap.attribute(element, key), msg)
            else:
                rep.error(smap.attribute(element, key), msg)
    for key in REQUIRED.get(name, ()):
        if element.get(key) is None:
            rep.error(smap.where(element), f"<{name}> needs attribute '{key}'")
    if name in ("content", "assign", "data"):
        return  # inline data, not chart structure
    for child in element:
        if not isinstance(child.tag, str):
            continue
        child_name = element_name(child)
        if child_name is None:
            qname = etree.QName(child)
            rep.error(
                smap.where(child),
                f"element <{qname.localname}> of unknown namespace '{qname.namespace or ''}'"
                f" inside <{name}>; charts use SCXML and '{SLAM_NS}'",
            )
            continue
        if child_name in kids or (trusted and child_name in t_kids):
            _check(child, child_name, smap, rep, trusted)
        elif child_name in t_kids:
            rep.error(
                smap.where(child),
                f"<{child_name}> is only allowed in trusted charts (it runs expressions)",
            )
        elif child_name.startswith("slam:") and child_name not in TABLE:
            rep.error(
                smap.where(child),
                f"unknown element <{child_name}> of the slamrt namespace; known: "
                + ", ".join(f"<{k}>" for k in TABLE if k.startswith("slam:")),
            )
        else:
            options = list(kids) + (list(t_kids) if trusted else [])
            where = "here" if child_name in TABLE else "in a chart"
            rep.error(
                smap.where(child),
                f"<{child_name}> is not allowed {where} inside <{name}>; allowed: "
                + (", ".join(f"<{k}>" for k in options) or "no child elements")
                + _hint(child_name, options),
            )
    if name == "initial":
        found = [c for c in element if isinstance(c.tag, str)]
        if len(found) != 1:
            rep.error(smap.where(element), "<initial> must hold exactly one <transition>")
