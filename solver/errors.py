"""The solver's domain errors: what the Blender side reports to the user."""


class SolverError(ValueError):
    """A scene or setting the solver cannot bake; the message says what to fix."""


class Cancelled(Exception):
    """The caller's cancel check returned True; the bake must write nothing."""
