"""Exception family of the library: every error raised on bad input is a `UVMSError`."""

from __future__ import annotations


class UVMSError(Exception):
    """Base class of all errors the library raises on purpose."""


class ModelError(UVMSError, ValueError):
    """A model description (TOML) is malformed: the message names the field and what was expected."""


class WorkspaceError(UVMSError, ValueError):
    """A workspace mesh failed validation, or a workspace query got bad input."""


class CommandError(UVMSError, ValueError):
    """A pilot command (twist, frame) is malformed: non-finite, wrong shape or unknown frame."""


class ConfigError(UVMSError, ValueError):
    """A controller or scenario configuration is malformed."""


class SimulationDiverged(UVMSError, ArithmeticError):
    """The integration produced a non-finite state; the message says which quantity and when."""
