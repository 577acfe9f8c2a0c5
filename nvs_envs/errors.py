"""Exceptions of nvs_envs, each with a message that says what to do."""


class NvsEnvsError(Exception):
    """Base class of the package's errors."""


class AssetError(NvsEnvsError, RuntimeError):
    """A model file or a package that ships one is missing."""


class InvalidStateError(NvsEnvsError, ValueError):
    """A state vector or an option does not fit the environment."""


class InvalidActionError(NvsEnvsError, ValueError):
    """An action is malformed (shape, dtype, NaN/inf)."""


class ViewerUnavailableError(NvsEnvsError, RuntimeError):
    """The interactive viewer cannot open a window (no display, no GLFW)."""
