"""Strict JSON out: no NaN or Infinity (which strict parsers refuse), null plus a flag instead.

``dumps(doc)`` writes every non-finite number as ``null`` and, when there was any, adds to the top-level
object ``"null_values"``: the paths (dotted keys, ``[i]`` for list items) of the values written as null
where a number belonged, a list of numbers counted once. numpy scalars and arrays become plain values.
"""

import json
import math

import numpy as np

FLAG = "null_values"


def _plain(value, path, nulls):
    if isinstance(value, dict):
        return {k: _plain(v, f"{path}.{k}" if path else str(k), nulls) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        items = [_plain(v, f"{path}[{i}]", nulls) for i, v in enumerate(value)]
        numbers = [i for i, v in enumerate(value) if _is_float(v)]
        if numbers and any(items[i] is None for i in numbers):  # a list of numbers with holes: flagged once
            nulls[:] = [p for p in nulls if not p.startswith(f"{path}[")]
            nulls.append(path)
        return items
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if _is_float(value):
        x = float(value)
        if math.isfinite(x):
            return x
        nulls.append(path)
        return None
    return value


def _is_float(value):
    return isinstance(value, (float, np.floating))


def plain(doc):
    """(JSON-ready copy of doc with non-finite numbers as None, the paths that were made None)."""
    nulls = []
    out = _plain(doc, "", nulls)
    return out, nulls


def dumps(doc, **kwargs):
    """``json.dumps`` of doc with every non-finite number as null, flagged under ``"null_values"``."""
    out, nulls = plain(doc)
    if nulls and isinstance(out, dict):
        out[FLAG] = nulls
    return json.dumps(out, allow_nan=False, **kwargs)
