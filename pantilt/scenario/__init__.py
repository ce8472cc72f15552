"""Scenarios: a script of targets — moves, holds and keyframed sections — and the runner that plays it on a rig.

``pantilt play`` plays a script on the configured rig, ``pantilt sim`` the same on the emulated rig, and
``pantilt tour`` a config's tour (a script of moves with holds); the runner does not know or care which rig it
drives. Four rooms:

- :mod:`pantilt.scenario.script`: the script model (:class:`Step`, :class:`Move`, :class:`Section`), its parser
  (:func:`parse_script`, every line checked) and :func:`plan` (every target solved with continuity, every
  section's path checked against the limits, before anything moves); the built-in demo.
- :mod:`pantilt.scenario.paths`: keyframed sections as joint-space paths — a clamped cubic spline through the
  keyframes, or the boresight's great circle where a line says ``"path": "great_circle"``; never slerp of full
  orientations (a two-axis rig cannot follow the roll it puts in).
- :mod:`pantilt.scenario.runner`: :class:`Runner`, which plays planned parts on any connected controller and
  samples its state into :class:`Sample` rows.
- :mod:`pantilt.scenario.tours`: a config's tour as rounds of moves.
"""

from __future__ import annotations

from pantilt.scenario.paths import PATHS, AxisLimits, Cubic, PathSample, SectionPath, clamped_spline, minimum_jerk
from pantilt.scenario.runner import ARRIVAL_TOLERANCE_DEG, PROGRESS_EVERY_S, Arrival, Runner, Sample, Summary
from pantilt.scenario.script import (
    FOLLOW_KEYS,
    MAX_HOLD_S,
    MAX_LABEL,
    MAX_T_S,
    SCRIPT_KEYS,
    Follow,
    Move,
    Planned,
    PlannedSection,
    Script,
    Section,
    Step,
    demo_script,
    parse_script,
    plan,
    presolve,
    read_script_lines,
)
from pantilt.scenario.tours import tour_moves, tour_order, tour_rounds

__all__ = [
    "ARRIVAL_TOLERANCE_DEG",
    "FOLLOW_KEYS",
    "MAX_HOLD_S",
    "MAX_LABEL",
    "MAX_T_S",
    "PATHS",
    "PROGRESS_EVERY_S",
    "SCRIPT_KEYS",
    "Arrival",
    "AxisLimits",
    "Cubic",
    "Follow",
    "Move",
    "PathSample",
    "Planned",
    "PlannedSection",
    "Runner",
    "Sample",
    "Script",
    "Section",
    "SectionPath",
    "Step",
    "Summary",
    "clamped_spline",
    "demo_script",
    "minimum_jerk",
    "parse_script",
    "plan",
    "presolve",
    "read_script_lines",
    "tour_moves",
    "tour_order",
    "tour_rounds",
]
