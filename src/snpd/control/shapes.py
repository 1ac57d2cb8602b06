"""Formations of N followers: who follows whom, at which offset, and smooth switches between shapes.

A formation is, for every follower ``j = 1..N``, its leader ``parents[j-1]`` (0 is the lead robot,
``k >= 1`` is follower ``k``, so chains and trees work) and its reference ``(x*, y*)`` in that
leader's frame (the target of the follower's offset point, as the paper's ``(-0.6, 0)``).

Presets, scaled by ``spacing`` (all followers reference the lead robot unless noted):

* ``column``: single file behind the leader, ``(-k s, 0)``; with ``chain: true`` each follower
  follows the one in front at ``(-s, 0)``;
* ``line_abreast``: beside the leader, alternately left and right, ``(0, +-k s)``;
* ``wedge``: a V opening backwards, rows ``(-k s, +-k s)``;
* ``diamond``: ``(-s, s)``, ``(-s, -s)``, ``(-2 s, 0)``, then further diamonds behind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from snpd.checks import boolean, choice, integer, nonnegative, number, pair, positive
from snpd.errors import ParameterError

__all__ = ["Formation", "preset", "formation_from_spec", "ReferenceSchedule", "SHAPES", "smoothstep"]

SHAPES = ("column", "line_abreast", "wedge", "diamond")


@dataclass(frozen=True)
class Formation:
    parents: tuple[int, ...]
    references: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        n = len(self.parents)
        if n == 0 or len(self.references) != n:
            raise ParameterError("formation.followers", n, "needs one (leader, reference) per follower, at least one")
        for j, p in enumerate(self.parents, start=1):
            name, why = f"formation.followers[{j - 1}].leader", f"must be 0 (the lead robot) or another follower 1..{n}"
            if integer(name, p, 0, why, maximum=n) == j:
                raise ParameterError(name, p, why)
        for j, r in enumerate(self.references):
            pair(f"formation.followers[{j}].reference", r, "must be a finite (x*, y*) pair")
        for j in range(1, n + 1):  # every follower must reach the lead robot
            seen, k = set(), j
            while k != 0:
                if k in seen:
                    raise ParameterError(f"formation.followers[{j - 1}].leader", self.parents[j - 1], "the leaders form a cycle")
                seen.add(k)
                k = self.parents[k - 1]

    @property
    def n(self) -> int:
        return len(self.parents)

    def positions(self) -> np.ndarray:
        """Every follower's reference point in the lead robot's frame, all robots heading alike."""
        pos = np.zeros((self.n + 1, 2))
        done = [True] + [False] * self.n
        while not all(done):
            for j in range(1, self.n + 1):
                p = self.parents[j - 1]
                if not done[j] and done[p]:
                    pos[j] = pos[p] + self.references[j - 1]
                    done[j] = True
        return pos[1:]


def preset(shape: str, n: int, spacing: float = 0.5, chain: bool = False) -> Formation:
    choice("formation.shape", shape, SHAPES, f"must be one of {', '.join(SHAPES)} (or give followers)")
    integer("formation.followers", n, 1)
    s = positive("formation.spacing", spacing, "must be a finite distance > 0")
    if boolean("formation.chain", chain) and shape != "column":
        raise ParameterError("formation.chain", chain, "only the column preset can be a chain")
    if shape == "column":
        if chain:
            return Formation(tuple(range(n)), tuple((-s, 0.0) for _ in range(n)))
        return Formation((0,) * n, tuple((-k * s, 0.0) for k in range(1, n + 1)))
    refs = []
    for i in range(n):
        row, side = i // 2 + 1, (1 if i % 2 == 0 else -1)
        if shape == "line_abreast":
            refs.append((0.0, side * row * s))
        elif shape == "wedge":
            refs.append((-row * s, side * row * s))
        else:  # diamond: left, right, rear; then the next diamond 2 s further back
            block, k = divmod(i, 3)
            x0 = -2 * s * block
            refs.append(((x0 - s, s), (x0 - s, -s), (x0 - 2 * s, 0.0))[k])
    return Formation((0,) * n, tuple(refs))


def formation_from_spec(spec: dict[str, Any]) -> Formation:
    """``{"shape", "followers": n, "spacing", "chain"}`` or ``{"followers": [{"leader", "reference"}, ...]}``."""
    spec = dict(spec)
    followers = spec.get("followers")
    if isinstance(followers, list):
        extra = set(spec) - {"followers"}
        if extra:
            raise ParameterError(f"formation.{sorted(extra)[0]}", spec[sorted(extra)[0]], "custom followers take no other keys")
        parents, refs = [], []
        for j, f in enumerate(followers):
            if not isinstance(f, dict) or set(f) - {"leader", "reference"} or "reference" not in f:
                raise ParameterError(f"formation.followers[{j}]", f, "must be {leader: index, reference: [x, y]}")
            parents.append(f.get("leader", 0))
            refs.append(pair(f"formation.followers[{j}].reference", f["reference"], "must be a finite (x*, y*) pair"))
        return Formation(tuple(parents), tuple(refs))
    known = {"shape", "followers", "spacing", "chain"}
    for key in spec:
        if key not in known:
            raise ParameterError(f"formation.{key}", spec[key], f"unknown key; known keys: {', '.join(sorted(known))}")
    if "shape" not in spec:
        raise ParameterError("formation.shape", None, "give a shape (with followers and spacing) or a list of followers")
    return preset(spec["shape"], spec.get("followers", 1), spec.get("spacing", 0.5), spec.get("chain", False))


def smoothstep(x: Any) -> np.ndarray:
    """0 -> 1 with zero slope at both ends (3x^2 - 2x^3), clipped outside [0, 1]."""
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


class ReferenceSchedule:
    """References over time: a start formation and switches ``(time, formation, blend)``; during a
    switch every reference moves from the old to the new one along a smoothstep over ``blend`` s.
    A switch keeps who follows whom (the parents)."""

    def __init__(self, start: Formation, switches: Sequence[tuple[float, Formation, float]] = ()) -> None:
        self.start = start
        last = -math.inf
        for i, (t, f, blend) in enumerate(switches):
            why = "switch times must be finite and increasing"
            if number(f"formation_switches[{i}].time", t, why) <= last:
                raise ParameterError(f"formation_switches[{i}].time", t, why)
            nonnegative(f"formation_switches[{i}].blend", blend, "must be a finite duration >= 0")
            if f.parents != start.parents:
                raise ParameterError(f"formation_switches[{i}]", f.parents, f"must keep the leaders {start.parents}")
            last = t
        self.switches = list(switches)

    def at(self, t: float) -> np.ndarray:
        """References ``(N, 2)`` at time ``t``."""
        ref = np.asarray(self.start.references, dtype=float)
        for t0, f, blend in self.switches:
            if t < t0:
                break
            new = np.asarray(f.references, dtype=float)
            a = 1.0 if blend == 0 else float(smoothstep((t - t0) / blend))
            ref = ref + a * (new - ref)
        return ref
