"""Checks on a run's physics as it goes: warnings that a completed run may still be wrong.

The energy monitor watches the energy balance of a dynamic run. The total energy (kinetic
+ strain + gravity potential - work of the loads) of the exact motion changes only by the
work of the imposed motions (``energy/drive_work``: the work of the joints' forces on the
nodes; ideal joints do none), and the implicit schemes either keep that balance to O(h^2)
or dissipate (damped Newmark, HHT, generalized-alpha, dampers). A balance that *grows* by a
sizeable share of the energies in play means the steps are far too large for the motion (a
step of the order of a period), or a scheme with too little numerical dissipation is
feeding energy into the fast modes of a driven structure: the run may complete and still be
meaningless, or go on for a while before Newton fails, so it says so.
"""

from __future__ import annotations

import numpy as np

ENERGY_GROWTH_LIMIT = 0.1   # share of the largest energy in play that the balance may gain


class EnergyMonitor:
    """Watches ``energy/*`` of the stored rows of a dynamic run (J)."""

    def __init__(self, model) -> None:
        drives = [getattr(model, name, None) for name in ("drive_function", "turn_function")]
        self.driven = any(d is not None and np.any(np.asarray(d) >= 0) for d in drives)
        self.balance0: float | None = None
        self.potential0 = 0.0
        self.scale = 0.0
        self.growth = 0.0
        self.time_of_growth = 0.0

    def observe(self, row: dict) -> None:
        if "energy/total" not in row:
            return
        drive = float(row.get("energy/drive_work", 0.0))
        balance = float(row["energy/total"]) - drive
        potential = float(row.get("energy/potential", 0.0))
        if self.balance0 is None:
            self.balance0, self.potential0 = balance, potential
        in_play = (abs(float(row.get("energy/kinetic", 0.0)))
                   + abs(float(row.get("energy/strain", 0.0)))
                   + abs(potential - self.potential0)
                   + abs(float(row.get("energy/external_work", 0.0)))
                   + abs(drive))
        self.scale = max(self.scale, in_play)
        if balance - self.balance0 > self.growth:
            self.growth = balance - self.balance0
            self.time_of_growth = float(row.get("steps/time", np.nan))

    def observe_block(self, rows: dict[str, np.ndarray]) -> None:
        """:meth:`observe` of consecutive rows given as arrays (k,) per field (J, s): the same
        balance, scale and first time of the largest growth."""
        if "energy/total" not in rows or len(rows["energy/total"]) == 0:
            return
        zero = np.zeros(len(rows["energy/total"]))
        drive = np.asarray(rows.get("energy/drive_work", zero), dtype=float)
        balance = np.asarray(rows["energy/total"], dtype=float) - drive
        potential = np.asarray(rows.get("energy/potential", zero), dtype=float)
        if self.balance0 is None:
            self.balance0, self.potential0 = float(balance[0]), float(potential[0])
        in_play = (np.abs(rows.get("energy/kinetic", zero))
                   + np.abs(rows.get("energy/strain", zero))
                   + np.abs(potential - self.potential0)
                   + np.abs(rows.get("energy/external_work", zero)) + np.abs(drive))
        self.scale = max(self.scale, float(np.max(in_play)))
        gain = balance - self.balance0
        i = int(np.argmax(gain))          # the first of the largest
        if gain[i] > self.growth:
            self.growth = float(gain[i])
            self.time_of_growth = float(rows.get("steps/time", zero + np.nan)[i])

    def warnings(self) -> list[str]:
        """One message if the balance grew by more than ENERGY_GROWTH_LIMIT of the scale."""
        if not (self.scale > 0 and self.growth > ENERGY_GROWTH_LIMIT * self.scale):
            return []
        share = f"{100 * self.growth / self.scale:.0f} % of the largest energy in play"
        if not self.driven:
            return [f"the total energy grew by {self.growth:.3g} J (up to t = "
                    f"{self.time_of_growth:.6g}), {share} ({self.scale:.3g} J), though nothing "
                    "drives the model: the time step is probably far too large for the motion "
                    "(try a smaller `analysis.step` or `analysis.accuracy`)"]
        return [f"the total energy grew by {self.growth:.3g} J more than the imposed motions "
                f"put in (up to t = {self.time_of_growth:.6g}), {share} ({self.scale:.3g} J): "
                "the time step is probably too large for the motion, or the scheme too little "
                "dissipative for the driven structure's fast modes (try a smaller "
                "`analysis.step`, `rho_inf` <= 0.7 or `analysis.accuracy`)"]
