"""Exceptions raised by mgdrake for bad input.

Every error names the cause and, where there is one, the fix. They all derive from
``MgdrakeError`` so applications can catch them in one place and exit cleanly instead of
printing a traceback from deep inside Drake.
"""


class MgdrakeError(Exception):
    """Base class for all errors mgdrake raises on bad input or infeasible requests."""


class MeshNotFoundError(MgdrakeError, FileNotFoundError):
    """A mesh path does not exist or is not a readable mesh file."""


class InvalidMeshError(MgdrakeError, ValueError):
    """A mesh is empty, not watertight, or otherwise unusable for simulation."""


class ObjectTooLargeError(MgdrakeError, ValueError):
    """An object does not fit in the hand."""


class ObjectTooSmallError(MgdrakeError, ValueError):
    """An object is smaller than the hand can grasp."""


class UnknownObjectError(MgdrakeError, KeyError):
    """A name is neither in the object registry nor a path to a mesh."""

    def __str__(self) -> str:
        # KeyError quotes its message; show it plainly.
        return str(self.args[0]) if self.args else ""


class RegistryError(MgdrakeError, ValueError):
    """The object registry file is missing or has a malformed entry."""


class PlacementError(MgdrakeError, RuntimeError):
    """A tabletop scene could not be placed with the requested constraints."""


class ModelError(MgdrakeError, ValueError):
    """A robot model file is missing or inconsistent."""


class ScenarioError(MgdrakeError, ValueError):
    """A scenario configuration is invalid."""


class RenderingUnavailableError(MgdrakeError, RuntimeError):
    """The cameras cannot render on this machine (the headless EGL library is missing)."""


class SimulationDivergedError(MgdrakeError, RuntimeError):
    """A simulation's state is no longer finite (contact forces blew up): its result is
    meaningless, and Drake would abort the process on the next state it sets."""
