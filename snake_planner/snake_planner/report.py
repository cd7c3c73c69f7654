"""Reports as status values: one base for the planner's frozen report dataclasses (no rclpy)."""
from __future__ import annotations

from dataclasses import fields
from typing import ClassVar

import numpy as np


class StatusValues:
    """
    Give a frozen report dataclass values(): its fields as flat key/value pairs.

    Keys are `prefix` + field name in field order; arrays become lists of floats; every
    other value is kept as it is (SI units, as the report's fields state them).
    """

    prefix: ClassVar[str] = ''

    def values(self) -> dict:
        """Return the report as flat key/value pairs (SI units), for a status message."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                value = [float(v) for v in value]
            out[self.prefix + f.name] = value
        return out
