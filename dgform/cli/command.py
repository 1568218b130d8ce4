"""What every CLI subcommand shares: a ``--json`` flag and a result with data plus a human summary.

Each area defines its subcommands as dataclasses next to its code (``dgform/<area>/commands.py``)
with a ``run() -> CommandResult``; ``dgform.cli.main`` only assembles them. Tests call ``run()`` directly,
so the CLI and the tests exercise the same functions.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class CommandResult:
    data: dict[str, Any]
    summary: str

    def to_json(self) -> str:
        return json.dumps(jsonable(self.data), allow_nan=False)


@dataclass
class Command:
    json: bool = False
    """Print one JSON object on stdout (and nothing else there)."""

    # Subclasses add their arguments as fields and define ``run(self) -> CommandResult``.


def jsonable(x: Any) -> Any:
    """Numpy scalars/arrays to plain Python; non-finite floats to None (JSON has no NaN)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def summary_lines(title: str, data: dict[str, Any], keys: list[str] | None = None) -> str:
    """A readable block of ``key: value`` lines for the human summary."""
    lines = [title]
    for k in keys or list(data):
        v = data[k]
        if isinstance(v, float):
            v = f"{v:.4g}"
        elif isinstance(v, (list, tuple, np.ndarray)) and len(v) > 6:
            v = f"[{len(v)} items]"
        lines.append(f"  {k}: {v}")
    return "\n".join(lines)
