"""The error every conversion raises on a bad message."""
from __future__ import annotations


class MessageError(ValueError):
    """
    A message that cannot be turned into a core value.

    `reason` is a short machine-readable code (e.g. 'non_finite', 'unknown_joint',
    'length_mismatch', 'wrong_frame'); str(error) is a sentence a user can act on.
    """

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason
