"""Size limits of a strategy given by a user (to the checker, the simulator).

A strategy read from a file or received by the service is untrusted input
whose size sets the cost of checking or simulating it: the number of levels
and policy regions, the vertices of every polygon, the pieces of the
inductive witnesses and the digits of every exact rational.  This module
holds the limits and one pure function that lists what a strategy (a
``finemotion.model.Strategy``, or its proto3 JSON dict as received) exceeds; the service turns
the list into INVALID_ARGUMENT with field violations, the CLI into a message
and exit status 2.  No protobuf, no I/O.

The defaults leave a wide margin over what the planner produces for the
reference tasks (``lmt-fig17-sensing``: 2 levels, 3 policy regions, about
4,200 vertices, 700 witness pieces, exact rationals of at most 46 digits).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, List, Tuple

from .. import model

#: (limit name, field path, description) of one exceeded limit.
StrategyLimitViolation = Tuple[str, str, str]


@dataclass(frozen=True)
class StrategyLimits:
    """Upper bounds on a strategy's size.

    Attributes
    ----------
    max_levels : int
        Levels (motions) of the strategy (default 16; tasks may ask for at
        most 8 motions, ``finemotion.taskmodel.Limits.max_motions``).
    max_regions_per_level : int
        Policy regions of one level (default 1,000).
    max_total_regions : int
        Policy regions of all levels together (default 4,000).
    max_total_vertices : int
        Points of every polygon, interval, corner and witness piece of the
        strategy together (default 100,000).
    max_witness_pieces : int
        Witness pieces of all policy regions together (default 20,000).
    max_rational_digits : int
        Decimal digits of one exact number (``"p/q"``: the digits of p and q
        together; a decimal: its digits plus the magnitude of its exponent)
        (default 200).
    """

    max_levels: int = 16
    max_regions_per_level: int = 1_000
    max_total_regions: int = 4_000
    max_total_vertices: int = 100_000
    max_witness_pieces: int = 20_000
    max_rational_digits: int = 200


DEFAULT_STRATEGY_LIMITS = StrategyLimits()
#: At most this many digit violations are listed (one is enough to refuse).
MAX_LISTED = 20

_CAMEL = re.compile(r"(?<!^)(?=[A-Z])")
_EXP = re.compile(r"[eE]")


def _snake(key: str) -> str:
    return _CAMEL.sub("_", key).lower()


def rational_digits(text: str) -> int:
    """Decimal digits that the exact number ``text`` stands for.

    ``"p/q"`` counts the digits of p and q; a decimal counts its digits and,
    for an exponent, its magnitude (``"1e5000"`` stands for 5,001 digits).
    A string too long to parse counts its length.
    """
    s = text.strip()
    parts = _EXP.split(s, maxsplit=1)
    digits = sum(ch.isdigit() for ch in parts[0])
    if len(parts) == 2:
        exp = parts[1].strip().lstrip("+-")
        if len(exp) > 9 or not exp.isdigit():
            return max(digits, len(s)) + (10**9 if len(exp) > 9 else 0)
        digits += int(exp)
    return digits


def strategy_limit_violations(
    strategy: Any, limits: StrategyLimits = DEFAULT_STRATEGY_LIMITS, path: str = "strategy"
) -> List[StrategyLimitViolation]:
    """The limits ``strategy`` exceeds, as (limit name, field path, description).

    ``strategy`` is a ``finemotion.model.Strategy`` (counted on its canonical
    JSON) or the proto3 JSON dict of ``finemotion.v1.Strategy`` as received:
    a dict is counted before anything reads it, since reading is what the
    limits bound.  Field paths use the proto field names
    (``strategy.levels[2].policy``).  Anything that is not a dict of the
    expected shape is left to the structural checks; this function only counts.
    """
    out: List[StrategyLimitViolation] = []
    if isinstance(strategy, model.Strategy):
        strategy = strategy.to_dict()
    if not isinstance(strategy, dict):
        return out

    def exceeds(limit: str, subject: str, what: str, value: int, bound: int) -> None:
        out.append((limit, subject, f"{what} {value:,} exceeds the limit {limit} = {bound:,}"))

    levels = strategy.get("levels")
    levels = levels if isinstance(levels, list) else []
    if len(levels) > limits.max_levels:
        exceeds("max_levels", f"{path}.levels", "number of levels", len(levels), limits.max_levels)
    total_regions = 0
    for i, level in enumerate(levels):
        policy = level.get("policy") if isinstance(level, dict) else None
        n = len(policy) if isinstance(policy, list) else 0
        total_regions += n
        if n > limits.max_regions_per_level:
            exceeds(
                "max_regions_per_level",
                f"{path}.levels[{i}].policy",
                "number of policy regions",
                n,
                limits.max_regions_per_level,
            )
    if total_regions > limits.max_total_regions:
        exceeds(
            "max_total_regions",
            f"{path}.levels",
            "total number of policy regions",
            total_regions,
            limits.max_total_regions,
        )

    counts = {"vertices": 0, "pieces": 0, "digits": 0}
    stack: List[Tuple[str, Any, str]] = [(path, strategy, "")]
    while stack:
        where, node, key = stack.pop()
        if isinstance(node, dict):
            if "x" in node or "y" in node:
                counts["vertices"] += 1
            for k, v in node.items():
                if isinstance(v, (dict, list)):
                    if k == "pieces" and isinstance(v, list):
                        counts["pieces"] += len(v)
                    stack.append((f"{where}.{_snake(k)}", v, k))
                elif isinstance(v, str) and k in ("x", "y"):
                    d = rational_digits(v)
                    if d > limits.max_rational_digits:
                        counts["digits"] += 1
                        if counts["digits"] <= MAX_LISTED:
                            out.append(
                                (
                                    "max_rational_digits",
                                    f"{where}.{k}",
                                    f"an exact number of {d:,} digits exceeds the limit "
                                    f"max_rational_digits = {limits.max_rational_digits:,}",
                                )
                            )
        elif isinstance(node, list):
            for j in range(len(node) - 1, -1, -1):
                v = node[j]
                if isinstance(v, (dict, list)):
                    stack.append((f"{where}[{j}]", v, key))
    if counts["vertices"] > limits.max_total_vertices:
        exceeds("max_total_vertices", path, "total number of vertices", counts["vertices"], limits.max_total_vertices)
    if counts["pieces"] > limits.max_witness_pieces:
        exceeds(
            "max_witness_pieces", path, "total number of witness pieces", counts["pieces"], limits.max_witness_pieces
        )
    return out


def describe(violations: List[StrategyLimitViolation], limit: int = 3) -> str:
    """One line naming the first violations: ``field: description; ...``."""
    head = "; ".join(f"{subject}: {text}" for _, subject, text in violations[:limit])
    more = f" (and {len(violations) - limit} more)" if len(violations) > limit else ""
    return head + more
