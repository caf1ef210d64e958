"""Executable content of trusted charts, converted to python-statemachine's IR.

Only a chart loaded with ``trusted=True`` (the W3C conformance suite) reaches this module:
``<datamodel>``, ``<script>``, ``<assign>``, ``<if>``, ``<foreach>``, ``<cancel>``, full
``<send>``, ``<invoke>`` and ``<donedata>`` are handed to the engine's own evaluator.
A relative ``src`` is made absolute against the chart's folder (:func:`resolve_src`), so a
chart behaves the same whatever the working directory.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from urllib.parse import urlparse

from lxml import etree
from statemachine.io import model as ir

from slamrt.chart.actions import LOG_SCRIPT
from slamrt.chart.structure import element_name

_SPACES = re.compile(r"\s+")


def _squash(text: str | None) -> str | None:
    return _SPACES.sub(" ", text).strip() or None if text else None


def resolve_src(src: str | None, base_dir: str | None) -> str | None:
    """``src`` with a relative file reference made absolute against ``base_dir``.

    ``file:name.scxml`` and a bare relative path are resolved (keeping the ``file:`` prefix if
    there was one); absolute paths, other URL schemes and a None ``base_dir`` are left alone.

    >>> resolve_src("file:child.scxml", "/charts")
    'file:/charts/child.scxml'
    >>> resolve_src("http://example.org/c.scxml", "/charts")
    'http://example.org/c.scxml'
    """
    if not src or base_dir is None:
        return src
    scheme = urlparse(src).scheme
    if scheme == "file":
        prefix, rest = "file:", src.removeprefix("file:")
    elif scheme == "":
        prefix, rest = "", src
    else:
        return src
    if rest.startswith("/") or Path(rest).is_absolute():
        return src
    return prefix + str(Path(base_dir) / rest)


def _children(element: etree._Element, name: str) -> list[etree._Element]:
    return [c for c in element if isinstance(c.tag, str) and element_name(c) == name]


def block(element: etree._Element) -> ir.ExecutableContent:
    """Every executable child of ``element`` as IR actions."""
    actions = [a for c in element if isinstance(c.tag, str) for a in [action(c)] if a]
    return ir.ExecutableContent(actions=actions)


def _params(element: etree._Element) -> list[ir.Param]:
    return [
        ir.Param(name=p.get("name", ""), expr=p.get("expr"), location=p.get("location"))
        for p in _children(element, "param")
    ]


def action(element: etree._Element) -> ir.Action | None:  # noqa: C901 - one case per tag
    """One executable element as an IR action (None for a tag that is not executable)."""
    name = element_name(element)
    get = element.get
    if name == "raise":
        return ir.RaiseAction(event=get("event", ""))
    if name == "log":  # nested in <if>/<foreach>/<finalize>: see slamrt.chart.actions
        return ir.ScriptAction(content=LOG_SCRIPT + json.dumps([get("label"), get("expr")]))
    if name == "script":
        return ir.ScriptAction(content=(element.text or "").strip())
    if name == "cancel":
        return ir.CancelAction(sendid=get("sendid"), sendidexpr=get("sendidexpr"))
    if name == "assign":
        expr, inline = get("expr"), None
        if expr is None:
            kids = [c for c in element if isinstance(c.tag, str)]
            if kids:
                inline = etree.tostring(kids[0], encoding="unicode", with_tail=False)
            elif element.text and element.text.strip():
                expr = element.text.strip()
        return ir.AssignAction(location=get("location", ""), expr=expr, child_xml=inline)
    if name == "foreach":
        return ir.ForeachAction(
            array=get("array", ""),
            item=get("item", ""),
            index=get("index"),
            content=block(element),
        )
    if name == "if":
        branch = ir.IfBranch(cond=get("cond"))
        chain = ir.IfAction(branches=[branch])
        for child in element:
            if not isinstance(child.tag, str):
                continue
            child_name = element_name(child)
            if child_name in ("elseif", "else"):
                branch = ir.IfBranch(cond=child.get("cond") if child_name == "elseif" else None)
                chain.branches.append(branch)
            else:
                inner = action(child)
                if inner is not None:
                    branch.append(inner)
        return chain
    if name == "send":
        contents = _children(element, "content")
        return ir.SendAction(
            event=get("event"),
            eventexpr=get("eventexpr"),
            target=get("target"),
            type=get("type"),
            id=get("id"),
            idlocation=get("idlocation"),
            delay=get("delay"),
            delayexpr=get("delayexpr"),
            namelist=get("namelist"),
            params=_params(element),
            content=_squash(contents[0].text) if contents else None,
        )
    return None


def datamodel(root: etree._Element, base_dir: str | None = None) -> ir.DataModel | None:
    """All ``<data>`` of the document (early binding) and the top-level ``<script>``s.

    A relative ``<data src>`` is resolved against ``base_dir`` (see :func:`resolve_src`).
    """
    model = ir.DataModel()
    stack = list(root)
    while stack:
        node = stack.pop(0)
        if not isinstance(node.tag, str) or element_name(node) == "content":
            continue
        if element_name(node) == "datamodel":
            for data in _children(node, "data"):
                model.data.append(
                    ir.DataItem(
                        id=data.get("id", ""),
                        src=resolve_src(data.get("src"), base_dir),
                        expr=data.get("expr"),
                        content=_squash(data.text),
                    )
                )
        stack[:0] = list(node)
    for script in _children(root, "script"):
        model.scripts.append(ir.ScriptAction(content=(script.text or "").strip()))
    return model if model.data or model.scripts else None


def donedata(element: etree._Element) -> ir.DoneData:
    contents = _children(element, "content")
    expr = None
    if contents:
        expr = contents[0].get("expr") or _squash(contents[0].text)
    return ir.DoneData(params=_params(element), content_expr=expr)


def invoke(element: etree._Element, base_dir: str | None = None) -> ir.InvokeDefinition:
    """An ``<invoke>``; a relative ``src`` is resolved against ``base_dir``."""
    get = element.get
    content: str | None = None
    finalize = None
    for child in element:
        if not isinstance(child.tag, str):
            continue
        name = element_name(child)
        if name == "content":
            inline = [c for c in child if isinstance(c.tag, str) and element_name(c) == "scxml"]
            if inline:
                content = etree.tostring(inline[0], encoding="unicode", with_tail=False)
            else:
                content = child.get("expr") or _squash(child.text)
        elif name == "finalize":
            finalize = block(child)
    return ir.InvokeDefinition(
        type=get("type"),
        typeexpr=get("typeexpr"),
        src=resolve_src(get("src"), base_dir),
        srcexpr=get("srcexpr"),
        id=get("id"),
        idlocation=get("idlocation"),
        autoforward=(get("autoforward") or "false").lower() == "true",
        namelist=get("namelist"),
        params=_params(element),
        content=content,
        finalize=finalize,
    )
