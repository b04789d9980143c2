"""Exception hierarchy.

Every error a user can cause is a :class:`MecanoError`; the CLI turns it into one line
on stderr and an exit code (2 for bad input, 1 for a run that failed).
"""

from __future__ import annotations


class MecanoError(Exception):
    """Base of all errors the program reports to users."""

    exit_code = 1


class DeckError(MecanoError):
    """Bad input deck: carries the file, the line and the entity path (``beams.arm.section``).

    ``str(err)`` is one line, e.g.
    ``deck.yaml:12: beams.arm.section: unknown section `sq`; valid: a, b``.
    """

    exit_code = 2

    def __init__(self, message: str, *, file: str | None = None, line: int | None = None,
                 path: str | None = None) -> None:
        self.message = message
        self.file = file
        self.line = line
        self.path = path
        super().__init__(self.__str__())

    def __str__(self) -> str:
        where = self.file or "<deck>"
        if self.line is not None:
            where += f":{self.line}"
        entity = f" {self.path}:" if self.path else ""
        return f"{where}:{entity} {self.message}"


class ModelError(MecanoError):
    """A deck that parses but describes an unusable model (e.g. a mechanism with no support)."""

    exit_code = 2


class OptionError(MecanoError):
    """Bad command-line option or API argument."""

    exit_code = 2


class ConvergenceError(MecanoError):
    """The solver could not go on; ``level`` is the load factor or time reached."""

    exit_code = 1

    def __init__(self, message: str, *, level: float | None = None) -> None:
        self.level = level
        super().__init__(message)
