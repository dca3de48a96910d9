"""How the study writes values: numbers for the report (:func:`_fmt`) and JSON
(:func:`_jsonable`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

# ======================================================================================
# report
# ======================================================================================


def _fmt(x: Any) -> str:
    """Numbers for the report: 4 significant digits, scientific when large or small."""
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        x = float(x)
        if math.isnan(x):
            return "—"
        if math.isinf(x):
            return "∞" if x > 0 else "−∞"
        if x == 0:
            return "0"
        a = abs(x)
        if a >= 1e5 or a < 1e-3:
            m, e = f"{x:.3e}".split("e")
            return f"{m}e{int(e)}"
        if a >= 1e3:
            return f"{x:.0f}"
        return f"{x:.4g}"
    return str(x)


def _jsonable(x: Any) -> Any:
    if isinstance(x, (np.floating,)):
        x = float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x
