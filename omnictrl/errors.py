"""Exception types of omnictrl.

Every error the library raises on purpose derives from :class:`OmniCtrlError`, so that a
caller can catch them all at once, and from the matching builtin so that generic code keeps
working (a bad parameter is still a ``ValueError``).
"""

from __future__ import annotations

__all__ = ["OmniCtrlError", "ConfigError", "SolverFailed"]


class OmniCtrlError(Exception):
    """Base class of the errors raised by omnictrl."""


class ConfigError(OmniCtrlError, ValueError):
    """A parameter, option or input has a value that is not allowed.

    The message names the field, the value received and what is allowed.
    """

    @classmethod
    def field(cls, name: str, value: object, allowed: str) -> ConfigError:
        """Build the standard message ``"<name> = <value!r>: must be <allowed>"``."""
        return cls(f"{name} = {value!r}: must be {allowed}")


class SolverFailed(OmniCtrlError, RuntimeError):
    """A numerical solve did not succeed; the message diagnoses and suggests a fix."""
