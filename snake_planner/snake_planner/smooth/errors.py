"""Why a smooth motion was refused (no rclpy)."""
from __future__ import annotations

import math

REASONS = ('too_few_waypoints', 'position_limits', 'collision')


class SmoothError(Exception):
    """
    The smooth motion was refused; the caller keeps the per-segment plan.

    reason: one of REASONS; joint: the joint index ('position_limits', else -1); u: the
    curve parameter of the failure (nan if none); interval: the waypoint interval (i: from
    waypoint i to i + 1 of the fitted curve) holding u (-1 if none); link, obstacle: where a
    sweep failed ('' if none); distance_m: the smallest clearance found there (m, nan if not
    applicable).
    """

    def __init__(self, reason: str, message: str, joint: int = -1, u: float = math.nan,
                 interval: int = -1, link: str = '', obstacle: str = '',
                 distance_m: float = math.nan):
        super().__init__(message)
        if reason not in REASONS:
            raise ValueError(f'unknown smoothing failure reason {reason!r}')
        self.reason = reason
        self.joint = int(joint)
        self.u = float(u)
        self.interval = int(interval)
        self.link = link
        self.obstacle = obstacle
        self.distance_m = float(distance_m)
