"""Input checks at the edge of the controller, and rate-limited logging. No rclpy import.

:class:`PoseGate` decides whether a measured pose may reach the controller (finite, stamped after
the last accepted one, not in the future, no impossible jump); :func:`is_stale` is the watchdog's
test and the control step's (a pose the watchdog would call stale never commands);
:func:`formation_message` and :func:`with_switch` check a ``/formation`` message whole before the
node changes anything; :class:`RateLimitedLog` logs each distinct reason at most once per period,
counting the rest.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from snpd.control.shapes import Formation, FormationSwitch, ReferenceSchedule, formation_from_spec
from snpd.errors import ParameterError

__all__ = ["RateLimitedLog", "PoseGate", "Verdict", "is_stale", "formation_message", "with_switch", "shorten"]

TOPIC = "/formation"


class RateLimitedLog:
    """``log(key, message)`` calls ``sink(message)`` at most once per ``period`` seconds per key;
    the next message that gets through says how many were suppressed meanwhile."""

    def __init__(self, sink: Callable[[str], None], period: float = 1.0, clock: Callable[[], float] | None = None) -> None:
        import time

        self.sink = sink
        self.period = period
        self.clock = clock or time.monotonic
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def __call__(self, key: str, message: str) -> bool:
        now = self.clock()
        last = self._last.get(key)
        if last is not None and now - last < self.period:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return False
        n = self._suppressed.pop(key, 0)
        self._last[key] = now
        self.sink(message + (f" ({n} more like this suppressed)" if n else ""))
        return True


@dataclass(frozen=True)
class Verdict:
    ok: bool
    reason: str = ""  # short key, e.g. "non_finite"
    detail: str = ""  # the message to log

    @property
    def unsafe(self) -> bool:
        """True when the input suggests the measurement is broken (the command must go to zero),
        not merely late or duplicated."""
        return not self.ok and self.reason in ("non_finite", "jump")


class PoseGate:
    """Accepts or rejects the poses of one robot, in arrival order."""

    def __init__(self, name: str, max_speed: float, jump_tolerance: float, max_future: float) -> None:
        self.name = name
        self.max_speed = max_speed
        self.jump_tolerance = jump_tolerance
        self.max_future = max_future
        self.pose: np.ndarray | None = None
        self.stamp: float | None = None

    def check(self, pose, stamp: float, now: float) -> Verdict:
        """Check ``pose`` = (x, y, theta) stamped ``stamp`` (s) received at ``now`` (s); on
        acceptance it becomes the reference for the next one."""
        p = np.asarray(pose, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)) or not math.isfinite(stamp):
            return Verdict(False, "non_finite", f"{self.name}: non-finite pose {p.tolist()} at stamp {stamp}")
        if stamp > now + self.max_future:
            return Verdict(False, "future", f"{self.name}: stamp {stamp - now:+.3f} s in the future (> {self.max_future} s): clocks not synchronised?")
        if self.stamp is not None and stamp <= self.stamp:
            return Verdict(False, "out_of_order", f"{self.name}: stamp {stamp:.6f} not after the last accepted {self.stamp:.6f} (out of order or duplicate)")
        if self.pose is not None and self.stamp is not None:
            dt = stamp - self.stamp
            dist = float(np.hypot(p[0] - self.pose[0], p[1] - self.pose[1]))
            allowed = self.max_speed * dt + self.jump_tolerance
            if dist > allowed:
                return Verdict(False, "jump", f"{self.name}: pose jumped {dist:.3f} m in {dt:.3f} s (allowed {allowed:.3f} m)")
        self.pose, self.stamp = p, stamp
        return Verdict(True)


def is_stale(newest_stamp: float | None, now: float, stale_limit: float, check_period: float) -> bool:
    """The watchdog's test: stale when the newest pose will be older than ``stale_limit`` within the
    next two checks (one for timer jitter), so the zero command goes out within ``stale_limit`` of
    that pose's stamp even when a check runs late."""
    if newest_stamp is None:
        return True
    return now + 2.0 * check_period - newest_stamp >= stale_limit


def _no_duplicates(pairs: list[tuple[str, object]]) -> dict:
    keys = [k for k, _ in pairs]
    for k in keys:
        if keys.count(k) > 1:  # json keeps the last silently; a robot command must not guess
            raise ParameterError(f"{TOPIC}.{k}", [v for kk, v in pairs if kk == k], "duplicate key")
    return dict(pairs)


def shorten(text: str, limit: int = 200) -> str:
    """``text`` cut to ``limit`` characters for a log line (a message may be megabytes)."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def formation_message(text: str, followers: int) -> tuple[Formation, float]:
    """``(formation, blend)`` of a ``/formation`` message, JSON ``{shape, spacing, chain, followers,
    blend}`` or ``{followers: [{leader, reference}, ...], blend}`` as a config's switch is written,
    checked by the same :class:`FormationSwitch` loader; a preset without a follower count gets
    ``followers``. Raises :class:`ParameterError` naming ``/formation.<key>`` and the value."""
    from snpd.experiments.config import load

    try:
        spec = json.loads(text, object_pairs_hook=_no_duplicates)
    except json.JSONDecodeError as exc:
        raise ParameterError(TOPIC, shorten(text), f"is not JSON: {exc}") from None
    except RecursionError:  # not a ValueError: it would end the node
        raise ParameterError(TOPIC, shorten(text), "is nested too deeply") from None
    if not isinstance(spec, dict):
        raise ParameterError(TOPIC, spec, "must be a JSON object, e.g. {\"shape\": \"wedge\", \"blend\": 3}")
    if "time" in spec:  # the message switches now; a time would be silently meaningless
        raise ParameterError(f"{TOPIC}.time", spec["time"], "not accepted: a /formation message switches now "
                             "(times belong to formation_switches in the config)")
    try:
        switch = load(FormationSwitch, {**spec, "time": 0.0}, TOPIC)
    except ParameterError as exc:  # a message has no time: do not offer it among the known keys
        raise ParameterError(exc.name, exc.value, exc.reason.replace("known keys: time, ", "known keys: ")) from None
    count = switch.formation.followers  # before building it: a preset of 10^8 followers is no use either
    count = len(count) if isinstance(count, tuple) else count
    if count is not None and count != followers:
        raise ParameterError(f"{TOPIC}.followers", count, f"must be {followers}, the followers driven")
    try:
        return formation_from_spec(switch.formation, followers), switch.blend
    except ParameterError as exc:  # the core names its own key (formation.*): name the topic's
        name = TOPIC + exc.name[len("formation"):] if exc.name.startswith("formation") else f"{TOPIC} ({exc.name})"
        raise ParameterError(name, exc.value, exc.reason) from None


def with_switch(schedule: ReferenceSchedule, t: float, formation: Formation, blend: float) -> ReferenceSchedule:
    """A new schedule: ``schedule`` with the switch ``(t, formation, blend)`` put in time order (a
    later one from the config still follows; one at the same time is replaced, the newer word
    wins). ``schedule`` itself is never changed. Raises :class:`ParameterError` when the switch
    would change who follows whom, or the number of followers."""
    start = schedule.start
    if len(formation.parents) != len(start.parents):
        raise ParameterError(f"{TOPIC}.followers", len(formation.parents), f"must be {len(start.parents)}, the followers driven")
    if formation.parents != start.parents:
        raise ParameterError(TOPIC, formation.parents, f"must keep who follows whom: leaders {start.parents} "
                             "(0 = the lead robot, j = follower j)")
    kept = [s for s in schedule.switches if s[0] != t]
    i = sum(1 for s in kept if s[0] < t)
    return ReferenceSchedule(start, kept[:i] + [(t, formation, blend)] + kept[i:])
