"""Scenarios as data: the schema of a scenario file (every key declared once, with its check), the
physical bound of every number in it, and the real robots' presets.

- ``schema``: the sections' records, ``Scenario`` and the loader (``load_scenario("line-4")``: the thesis's
  experiments ship as files in ``biotrack/scenarios``, the suites in ``biotrack/suites``).
- ``bounds``: ``BOUNDS``, the range each key's numbers may physically have, checked by the loader.
- ``presets``: ``PRESETS``, real robots' published numbers (``robot.preset = "turtlebot3_burger"``).

The names below are the schema's, importable from here (``from biotrack.scenario import Scenario``).
"""

from .schema import (
    BODY_KEYS,
    DEFAULT_SEED,
    MAX_DEPTH,
    MAX_STEPS,
    READERS,
    START_VARIANCE,
    ControllerConfig,
    FilterConfig,
    IgnoredKeyWarning,
    NoiseConfig,
    RobotConfig,
    Scenario,
    apply_overrides,
    ignored_keys,
    load_scenario,
    parse_value,
    read_document,
    shipped_names,
    shipped_scenarios,
)

__all__ = [
    "BODY_KEYS", "DEFAULT_SEED", "MAX_DEPTH", "MAX_STEPS", "READERS", "START_VARIANCE", "ControllerConfig", "FilterConfig", "IgnoredKeyWarning",
    "NoiseConfig", "RobotConfig", "Scenario", "apply_overrides", "ignored_keys", "load_scenario", "parse_value", "read_document", "shipped_names", "shipped_scenarios",
]
