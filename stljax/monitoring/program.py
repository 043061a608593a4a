"""A formula as a streaming program: node tables and the state sizes they need.

The plan of `stljax.kernels.evaluation.build_plan` (the offline kernels' own structure, so that
the monitor computes the same operations in the same order) is laid out children first. Each
node keeps a ring buffer of its recent values; a bounded window node (G, F, O, H) the suffix
extremes of the last complete block of its child and the running extreme of the current one (the
van Herk / Gil-Werman blocks, streamed); an unbounded past node one running value. How many
values a node keeps is set by what its parents still read, which the formula bounds (`_lag`),
plus the most values one pass computes (``lead``): memory per stream is O(history + horizon),
never O(samples seen).

Table columns (`Program.nodes`, int64, one row per node, children first, root last):
``KIND, FIRST, COUNT`` (children: rows ``children[FIRST:FIRST+COUNT]``), ``START, END`` (window,
``END = -1``: unbounded), ``PRED`` (predicate occurrence), ``RING, RING_CAP`` (first row and
power-of-two row count of its ring in the value array), ``AUX, AUX_ROWS`` (its rows of window
state), ``POLARITY`` (+1, or -1 under an odd number of negations: which bound of an unknown
future sample is the node's lower bound).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stljax.errors import FormulaError
from stljax.kernels.evaluation import PlanNode
from stljax.kernels.evaluation import build_plan
from stljax.language.formula import Formula
from stljax.language.formula import Predicate

KINDS = (
    "true", "false", "pred", "not", "and", "or", "implies",
    "always", "eventually", "until", "release",
    "once", "historically", "since", "trigger",
)
"""Kind codes: the index of the plan kind in this tuple."""

(KIND, FIRST, COUNT, START, END, PRED, RING, RING_CAP, AUX, AUX_ROWS, POLARITY) = range(11)
COLUMNS = 11

_WINDOWS = ("always", "eventually", "once", "historically")
_FUTURE = ("always", "eventually", "until", "release")


@dataclass(frozen=True)
class Program:
    """The streaming program of one formula.

    Attributes:
        nodes: ``(N, COLUMNS)`` int64 node table (module doc), root last.
        children: ``(C,)`` int64 child rows.
        channels: ``(P, K)`` int64 channels of each predicate occurrence (in channel order,
            padded with 0); counts ``(P,)`` how many; weights ``(P, K)`` float64 their
            coefficients; bounds ``(P,)`` float64.
        predicates: the predicate occurrences, in plan order.
        ring_size: ring rows in all (values per stream); aux_size: window state rows in all.
        horizon: steps after ``t`` that the verdict at ``t`` needs (the root's lag).
        lead: the most values a node computes in one pass.
    """

    nodes: np.ndarray
    children: np.ndarray
    channels: np.ndarray
    counts: np.ndarray
    weights: np.ndarray
    bounds: np.ndarray
    predicates: tuple[Predicate, ...]
    ring_size: int
    aux_size: int
    horizon: int
    lead: int

    @property
    def n_nodes(self) -> int:
        return self.nodes.shape[0]


def compile_program(formula: Formula, lead: int = 256) -> Program:
    """The streaming program of ``formula``, for passes of at most ``lead`` values per node.

    Raises:
        FormulaError: a future-time operator is unbounded (``G``, ``F``, ``U`` without an end:
            no verdict would ever be final before the stream ends).
    """
    plan, preds = build_plan(formula)
    _check_bounded(plan)
    order: list[PlanNode] = []
    polarity: list[int] = []
    _post_order(plan, 1, order, polarity)
    rows = {id(node): row for row, node in enumerate(order)}
    lags = [_lag(node) for node in order]
    nodes = np.zeros((len(order), COLUMNS), dtype=np.int64)
    children: list[int] = []
    caps = [2] * len(order)
    caps[-1] = lead + 1  # the root's ring: one pass of values, read back when the pass ends
    for row, node in enumerate(order):
        nodes[row, KIND] = KINDS.index(node.kind)
        nodes[row, FIRST] = len(children)
        nodes[row, COUNT] = len(node.children)
        nodes[row, START] = node.start
        nodes[row, END] = -1 if node.end is None else node.end
        nodes[row, PRED] = node.index
        nodes[row, POLARITY] = polarity[row]
        children.extend(rows[id(child)] for child in node.children)
        for child in node.children:
            need = _values_read(node, child) + 2 * lead
            caps[rows[id(child)]] = max(caps[rows[id(child)]], need)
    ring = aux = 0
    for row, node in enumerate(order):
        cap = _power_of_two(caps[row])
        nodes[row, RING], nodes[row, RING_CAP] = ring, cap
        ring += cap
        if node.kind in _WINDOWS and node.end is not None:
            size = node.end - node.start + 2  # a block's suffix extremes, the running one
        elif node.kind in ("until", "release", "since", "trigger") and node.end is not None:
            # (held, value) suffix compositions and running ones, then the gap's window
            size = 2 * (node.end - node.start + 2) + (node.start + 1 if node.start else 0)
        elif node.kind in _WINDOWS + ("since", "trigger") and node.end is None:
            size = 1  # the running value
        else:
            size = 0
        nodes[row, AUX], nodes[row, AUX_ROWS] = aux, size
        aux += size
    k = max((len(p.channels) for p in preds), default=1)
    channels = np.zeros((len(preds), k), dtype=np.int64)
    weights = np.zeros((len(preds), k), dtype=np.float64)
    counts = np.zeros(len(preds), dtype=np.int64)
    for p, pred in enumerate(preds):
        counts[p] = len(pred.channels)
        channels[p, : counts[p]] = pred.channels
        weights[p, : counts[p]] = pred.coefficients
    bounds = np.array([pred.bound for pred in preds], dtype=np.float64)
    return Program(
        nodes, np.asarray(children, dtype=np.int64), channels, counts, weights, bounds, preds,
        ring, max(aux, 1), lags[-1], lead,
    )


def _check_bounded(node: PlanNode) -> None:
    if node.kind in _FUTURE and node.end is None:
        raise FormulaError(
            f"an online monitor needs bounded future-time operators: {node.kind} from "
            f"{node.start} without an end never gives a final verdict before the stream ends "
            f"(give it an end, e.g. [{node.start},100])"
        )
    for child in node.children:
        _check_bounded(child)


def _post_order(node: PlanNode, sign: int, out: list[PlanNode], polarity: list[int]) -> None:
    for position, child in enumerate(node.children):
        flip = node.kind == "not" or (node.kind == "implies" and position == 0)
        _post_order(child, -sign if flip else sign, out, polarity)
    out.append(node)
    polarity.append(sign)


def _lag(node: PlanNode) -> int:
    """The most samples that may have arrived past the node's last computed value (its
    horizon, less what a past window's start gives back)."""
    inner = [_lag(child) for child in node.children]
    if node.kind in _FUTURE:
        return max(inner) + node.end
    if node.kind in ("once", "historically"):
        return max(inner[0] - node.start, 0)
    if node.kind in ("since", "trigger"):
        return max(inner[0], inner[1] - node.start, 0)
    return max(inner, default=0)


def _values_read(parent: PlanNode, child: PlanNode) -> int:
    """How many of ``child``'s latest values ``parent`` may still read: its window, plus how
    far the child may run ahead of the parent's next value (the siblings' lags)."""
    ahead = max((_lag(c) for c in parent.children if c is not child), default=0)
    if parent.kind in _WINDOWS:
        reach = parent.start if parent.end is None else parent.end
        return reach + 2
    if parent.kind in ("until", "release", "since", "trigger"):
        reach = parent.start if parent.end is None else parent.end
        return reach + ahead + 2
    return ahead + 2


def _power_of_two(n: int) -> int:
    return 1 << max(1, int(n - 1).bit_length())
