"""Python's cyclic garbage collector paused over work that makes many long-lived objects and
no cycles (reading a deck, building its model): collections there re-scan them in vain."""

from __future__ import annotations

import gc


class paused:  # noqa: N801 - used as a function: ``with paused():``
    """The collector off inside the block and on again after it, if it was on before (on
    success or error); nested pauses leave it as the outermost found it."""

    __slots__ = ("was_on",)

    def __enter__(self) -> paused:
        self.was_on = gc.isenabled()
        gc.disable()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.was_on:
            gc.enable()
