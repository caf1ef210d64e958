"""A chart drawn as a picture (PNG or SVG) with matplotlib alone: no Graphviz needed.

The layout follows UML state diagrams. An atomic state is a rounded box with its name, its
``entry /`` and ``exit /`` actions and its internal transitions (a targetless transition,
the chart's do-activity, is a line ``event / actions`` in the box, not a loop arrow). A
compound state is a box around its children, laid out in rows: the initial child first, then
each sibling one row below the row it is first reached from (breadth first over the
transitions between siblings), siblings never reached in a last row. A parallel state puts its
regions side by side in dashed boxes. The default entry of a compound state is a black dot
with an arrow; final states have a double border. Transitions between states are arrows
labelled ``event [guard] / actions`` (long labels wrapped), bent a little so that the two
directions between a pair of states do not overlap.

Sizes are in points, measured from the text (``FONT`` points, a fixed character width).
"""

from __future__ import annotations

import textwrap
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from slamrt.chart.diagram import edge_label
from slamrt.chart.model import Call, Chart, StateNode

FONT = 9.0
CHAR = 0.56 * FONT  # mean width of a character, points
LINE = 1.35 * FONT  # line height, points
PAD = 8.0  # inside a box
GAP_X, GAP_Y = 70.0, 80.0  # between sibling boxes (room for edge labels)
WRAP = 34  # characters per line of a box text or an edge label
EDGE = "#1f4e99"
LANE = 16.0  # between arrows routed around the right of a compound state


@dataclass
class Box:
    """A state's box: its text lines and, after layout, its place (x, y of the lower left)."""

    state: str
    lines: list[str]
    width: float = 0.0
    height: float = 0.0
    x: float = 0.0
    y: float = 0.0
    children: list[Box] = field(default_factory=list)
    rows: list[list[str]] = field(default_factory=list)
    lanes: int = 0

    @property
    def title_height(self) -> float:
        return len(self.lines) * LINE + PAD

    def center(self) -> tuple[float, float]:
        return self.x + self.width / 2, self.y + self.height / 2


def _ops(actions: tuple | list) -> list[str]:
    return [a.op for a in actions if isinstance(a, Call)]


def state_lines(node: StateNode) -> list[str]:
    """The text of a state's box: name, entry/exit actions, internal transitions."""
    lines = [node.id]
    for word, blocks in (("entry", node.onentry), ("exit", node.onexit)):
        ops = [op for block in blocks for op in _ops(block)]
        if ops:
            lines += textwrap.wrap(f"{word} / {', '.join(ops)}", WRAP, subsequent_indent="  ")
    for t in node.transitions:
        if not t.targets:
            lines += textwrap.wrap(edge_label(t), WRAP, subsequent_indent="  ")
    return lines


def _text_width(lines: list[str]) -> float:
    """The width of a box's text: the first line is the name, in bold and a point larger."""
    title = len(lines[0]) * CHAR * 1.25 if lines else 0.0
    return max([title, *(len(line) * CHAR for line in lines[1:])]) + 2 * PAD


class _Layout:
    def __init__(self, chart: Chart) -> None:
        self.chart = chart
        self.boxes: dict[str, Box] = {}

    def build(self, state_id: str) -> Box:
        node = self.chart.states[state_id]
        box = Box(state_id, state_lines(node))
        self.boxes[state_id] = box
        children = [c for c in node.children if self.chart.states[c].kind != "history"]
        box.children = [self.build(c) for c in children]
        if not box.children:
            box.width = _text_width(box.lines)
            box.height = len(box.lines) * LINE + 2 * PAD
            return box
        if node.kind == "parallel":
            rows = [box.children]  # regions side by side
        else:
            rows = self.rows(node, box.children)
        self.place_rows(box, rows, self.gaps(rows))
        return box

    def lifted(self, boxes: list[Box]) -> dict[str, str]:
        """Each state under one of ``boxes`` -> that box's state."""
        lift = {}
        for b in boxes:
            lift[b.state] = b.state
            for inner in self._descendants(b.state):
                lift[inner] = b.state
        return lift

    def gaps(self, rows: list[list[Box]]) -> list[float]:
        """Room between consecutive rows: the labels of the arrows between them, stacked."""
        row_of = {b.state: r for r, row in enumerate(rows) for b in row}
        lift = self.lifted([b for row in rows for b in row])
        need = [0.0] * max(len(rows) - 1, 0)
        for t in self.chart.transitions:
            source = lift.get(t.source)
            for target in t.targets:
                end = lift.get(target)
                if source is None or end is None or source == end:
                    continue
                low, high = sorted((row_of[source], row_of[end]))
                if high - low == 1:
                    label = textwrap.wrap(edge_label(t), WRAP)
                    need[low] += len(label) * LINE + 12
        return [max(GAP_Y, 1.3 * n + 40) for n in need]

    def rows(self, node: StateNode, children: list[Box]) -> list[list[Box]]:
        """Siblings by breadth-first distance from the initial child."""
        index = {b.state: b for b in children}
        lift = self.lifted(children)
        step: dict[str, list[str]] = {c: [] for c in index}
        for t in self.chart.transitions:
            source = lift.get(t.source)
            for target in t.targets:
                end = lift.get(target)
                if source and end and end != source and end not in step[source]:
                    step[source].append(end)
        rank = {s: 0 for s in (node.initial or (children[0].state,)) if s in index}
        frontier = list(rank)
        while frontier:
            following = []
            for state in frontier:
                for end in step[state]:
                    if end not in rank:
                        rank[end] = rank[state] + 1
                        following.append(end)
            frontier = following
        last = max(rank.values(), default=-1) + 1
        rows: dict[int, list[Box]] = {}
        for b in children:
            rows.setdefault(rank.get(b.state, last), []).append(b)
        return [rows[r] for r in sorted(rows)]

    def _descendants(self, state_id: str) -> list[str]:
        out = []
        for child in self.chart.states[state_id].children:
            out += [child, *self._descendants(child)]
        return out

    def place_rows(self, box: Box, rows: list[list[Box]], gaps: list[float]) -> None:
        """Children rows inside ``box`` (relative to its lower left, made absolute later); a
        lane for arrows is left on the right."""
        widths = [sum(b.width for b in row) + GAP_X * (len(row) - 1) for row in rows]
        inner = max(widths)
        box.width = max(inner + 2 * PAD + 2 * LANE, _text_width(box.lines))
        heights = [max(b.height for b in row) for row in rows]
        box.height = box.title_height + sum(heights) + sum(gaps) + 2 * PAD
        box.rows = [[b.state for b in row] for row in rows]
        top = box.height - box.title_height - PAD
        for row, width, height, gap in zip(rows, widths, heights, [*gaps, 0.0], strict=True):
            x = PAD + (inner - width) / 2
            for b in row:
                b.x, b.y = x, top - height + (height - b.height) / 2
                x += b.width + GAP_X
            top -= height + gap

    def absolute(self, box: Box, dx: float = 0.0, dy: float = 0.0) -> None:
        box.x, box.y = box.x + dx, box.y + dy
        for child in box.children:
            self.absolute(child, box.x, box.y)


def _border(box: Box, toward: tuple[float, float]) -> tuple[float, float]:
    """Where the line from the box's centre toward a point leaves the box."""
    cx, cy = box.center()
    dx, dy = toward[0] - cx, toward[1] - cy
    if dx == 0 and dy == 0:
        return cx, cy
    scale = min(
        (box.width / 2) / abs(dx) if dx else float("inf"),
        (box.height / 2) / abs(dy) if dy else float("inf"),
    )
    return cx + dx * scale, cy + dy * scale


def _inside(outer: Box, inner: Box) -> bool:
    return (
        outer.x <= inner.x
        and outer.y <= inner.y
        and inner.x + inner.width <= outer.x + outer.width
        and inner.y + inner.height <= outer.y + outer.height
    )


def _ends(a: Box, b: Box) -> tuple[tuple[float, float], tuple[float, float]]:
    """Start and end of an arrow from box ``a`` to box ``b`` (either may hold the other)."""
    if _inside(a, b):  # from a container to a state inside it: from its left border
        y = b.y + b.height / 2
        return (a.x, y), (b.x, y)
    if _inside(b, a):  # to a container from inside: to its right border
        y = a.y + a.height / 2
        return (a.x + a.width, y), (b.x + b.width, y)
    return _border(a, b.center()), _border(b, a.center())


def draw_chart(
    chart: Chart, output: str | Path, *, image_format: str | None = None, dpi: int = 110
) -> Path:
    """Draw ``chart`` into ``output`` as ``image_format`` (``png``, ``svg``, ``pdf``; default:
    from the file's suffix)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    layout = _Layout(chart)
    root = Box("", [chart.name or "chart"])
    root.children = [layout.build(s) for s in chart.top]
    rows = layout.rows(_root_node(chart), root.children)
    layout.place_rows(root, rows, layout.gaps(rows))
    layout.absolute(root)
    margin = 36.0  # room for the initial dot left of the first state
    fig = plt.figure(figsize=((root.width + 2 * margin) / 72, (root.height + 2 * margin) / 72))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(root.x - margin, root.x + root.width + margin)
    ax.set_ylim(root.y - margin, root.y + root.height + margin)
    ax.axis("off")

    def draw(box: Box, depth: int) -> None:
        node = chart.states[box.state]
        parallel_region = node.parent is not None and chart.states[node.parent].kind == "parallel"
        style = "--" if parallel_region else "-"
        face = "#ffffff" if not box.children else ("#f4f6fa" if depth % 2 else "#eaeef5")
        ax.add_patch(
            FancyBboxPatch(
                (box.x, box.y), box.width, box.height,
                boxstyle="round,pad=0,rounding_size=8", linewidth=1.1, linestyle=style,
                edgecolor="#334", facecolor=face, zorder=depth,
            )
        )  # fmt: skip
        if node.kind == "final":
            ax.add_patch(
                FancyBboxPatch(
                    (box.x + 3, box.y + 3), box.width - 6, box.height - 6,
                    boxstyle="round,pad=0,rounding_size=6", linewidth=1.0,
                    edgecolor="#334", facecolor="none", zorder=depth,
                )
            )  # fmt: skip
        top = box.y + box.height - PAD
        ax.text(box.x + PAD, top, box.lines[0], va="top", ha="left", fontsize=FONT + 1,
                fontweight="bold", zorder=50)  # fmt: skip
        if len(box.lines) > 1:
            ax.text(box.x + PAD, top - LINE * 1.1, "\n".join(box.lines[1:]), va="top",
                    ha="left", fontsize=FONT, color="#333", linespacing=1.2, zorder=50)  # fmt: skip
        if node.kind == "state" and box.children:
            for target in node.initial:
                _initial(layout.boxes[target], depth)
        for child in box.children:
            draw(child, depth + 1)

    def _initial(target: Box, depth: int) -> None:
        x, y = target.x - 26, target.y + target.height - 10
        ax.plot([x], [y], "o", color="black", markersize=5, zorder=60)
        ax.add_patch(FancyArrowPatch((x, y), (target.x, y), arrowstyle="-|>", mutation_scale=9,
                                     color="black", linewidth=1.0, zorder=60))  # fmt: skip

    for box in root.children:
        draw(box, 1)
    for target in chart.initial:
        _initial(layout.boxes[target], 1)
    layout.boxes[""] = root
    edges = [
        (t, target)
        for t in chart.transitions
        for target in t.targets
        if target in layout.boxes and t.source in layout.boxes
    ]
    counts = Counter(frozenset((t.source, target)) for t, target in edges)
    seen: Counter[frozenset[str]] = Counter()
    placed: list[tuple[float, float, float, float]] = []
    for t, target in edges:
        key = frozenset((t.source, target))
        path, spots = _route(chart, layout, t.source, target, seen[key], counts[key])
        seen[key] += 1
        xs, ys = zip(*path, strict=True)
        ax.plot(xs[:-1], ys[:-1], color=EDGE, linewidth=1.0, zorder=70, solid_capstyle="butt")
        ax.add_patch(FancyArrowPatch(path[-2], path[-1], arrowstyle="-|>", mutation_scale=11,
                                     linewidth=1.0, color=EDGE, zorder=70))  # fmt: skip
        label = textwrap.wrap(edge_label(t), WRAP)
        if label:
            _label(ax, label, spots, placed)
    output = Path(output)
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # SVG text stays text
        fig.savefig(output, format=image_format, dpi=dpi, facecolor="white")
    plt.close(fig)
    return output


def _route(
    chart: Chart, layout: _Layout, source: str, target: str, nth: int, count: int
) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """The arrow's points, and the places to try for its label, best first."""
    a, b = layout.boxes[source], layout.boxes[target]
    above = set(chart.ancestors(target))
    common = next((s for s in chart.ancestors(source) if s in above), "")
    container = layout.boxes[common]
    lift = layout.lifted(container.children)
    row_of = {state: r for r, row in enumerate(container.rows) for state in row}
    rows = [row_of.get(lift.get(state, ""), -1) for state in (source, target)]
    if -1 not in rows and abs(rows[0] - rows[1]) > 1:  # around the right, in the lane
        container.lanes += 1
        x = container.x + container.width - PAD - LANE * container.lanes
        (_, y1), (_, y2) = a.center(), b.center()
        start, end = (a.x + a.width, y1), (b.x + b.width, y2)
        path = [start, (x, y1), (x, y2), end]
        spots = [((start[0] + x) / 2, y1), (x, (y1 + y2) / 2), ((end[0] + x) / 2, y2)]
        return path, spots
    start, end = _ends(a, b)
    first, _ = sorted((source, target))
    sign = 1.0 if source == first else -1.0
    dx, dy = end[0] - start[0], end[1] - start[1]
    length = max((dx * dx + dy * dy) ** 0.5, 1e-9)
    shift = (nth - (count - 1) / 2) * 24.0 * sign
    nx, ny = -dy / length * shift, dx / length * shift
    start, end = (start[0] + nx, start[1] + ny), (end[0] + nx, end[1] + ny)
    best = (nth + 1) / (count + 1)
    best = best if sign > 0 else 1 - best
    fractions = sorted((k / 20 for k in range(2, 19)), key=lambda f: abs(f - best))
    spots = [(start[0] + f * dx, start[1] + f * dy) for f in fractions]
    return [start, end], spots


def _label(
    ax: Any,
    lines: list[str],
    spots: list[tuple[float, float]],
    placed: list[tuple[float, float, float, float]],
) -> None:
    """Write an arrow's label at the first of ``spots`` clear of the labels written so far."""
    width = max(len(line) for line in lines) * CHAR * (FONT - 1) / FONT + 8
    height = len(lines) * LINE * 0.95 + 6

    def rect(x: float, y: float) -> tuple[float, float, float, float]:
        return x - width / 2, y - height / 2, x + width / 2, y + height / 2

    def clear(r: tuple[float, float, float, float]) -> bool:
        return all(r[2] < p[0] or p[2] < r[0] or r[3] < p[1] or p[3] < r[1] for p in placed)

    x, y = next((spot for spot in spots if clear(rect(*spot))), spots[0])
    placed.append(rect(x, y))
    ax.text(x, y, "\n".join(lines), fontsize=FONT - 1, ha="center", va="center", color=EDGE,
            zorder=80, linespacing=1.15,
            bbox={"boxstyle": "round,pad=0.2", "facecolor": "white", "edgecolor": "none",
                  "alpha": 0.92})  # fmt: skip


def _root_node(chart: Chart) -> StateNode:
    return StateNode("", "state", None, children=list(chart.top), initial=tuple(chart.initial))
