"""Shared helper of the verification tests: a deck solved to a file, with its tip history."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mecano_py import api
from mecano_py.deck import loads_deck
from mecano_py.output import open_result


class SolvedDeck:
    """The RunResult of a deck given as text, plus the stored history of node ``tip``.

    ``times`` (s,), ``tip`` (s, 3) positions, ``tip_rotation`` (s, 4) quaternions, read back
    from the HDF5 file so that the tests check what a user reads.
    """

    def __init__(self, text: str, out: Path) -> None:
        deck = loads_deck(text)
        self.model = api.build_model(deck)
        self.result = api.solve(self.model, deck, output=out)
        assert self.result.status == "completed", self.result.message
        with open_result(out) as res:
            self.times = np.asarray(res.times)
            self.tip = np.asarray(res.node("tip").position)
            self.tip_rotation = np.asarray(res.node("tip").rotation)
