"""Errors of the skill engine. Each names the problem so a caller can show it as is.

All derive from :class:`SkillError` (a ``ValueError``), so a service can turn any of them
into an ``{ok: false, error: ...}`` reply with one ``except``.
"""

from __future__ import annotations


class SkillError(ValueError):
    """Base of every skill-engine error."""


class DemonstrationError(SkillError):
    """A demonstration is malformed: wrong shape, NaN, non-increasing time, frames missing."""


class FrameError(SkillError):
    """Frame poses given for a prediction do not fit the skill (count, shape, NaN, zero quaternion)."""


class UnknownSkillError(SkillError):
    """No skill of that name in the library."""


class SkillExistsError(SkillError):
    """A skill of that name already exists and overwriting was not asked for."""


class CompatibilityError(SkillError):
    """The frames chosen for a combination cannot be made compatible (see the report)."""

    def __init__(self, message: str, report: dict | None = None) -> None:
        super().__init__(message)
        self.report = report or {}


class ModelFileError(SkillError):
    """A skill's files on disk are missing, corrupt or inconsistent."""


class NumericalError(SkillError):
    """A factorisation failed even with jitter (degenerate reference database)."""
