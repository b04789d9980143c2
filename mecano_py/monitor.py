"""Checks on a run's physics as it goes: warnings that a completed run may still be wrong.

The energy monitor watches the energy balance of a dynamic run. Without imposed motions,
the total energy (kinetic + strain + gravity potential - work of the loads) of the exact
motion is constant, and the implicit schemes either keep it to O(h^2) or dissipate it
(damped Newmark, HHT, generalized-alpha, dampers). A total that *grows* by a sizeable share
of the energies in play means the steps are far too large for the motion (a step of the
order of a period, say): the run may complete and still be meaningless, so it says so.
"""

from __future__ import annotations

import numpy as np

ENERGY_GROWTH_LIMIT = 0.1   # share of the largest energy in play that the total may gain


class EnergyMonitor:
    """Watches ``energy/*`` of the stored rows of a dynamic run (J)."""

    def __init__(self, model) -> None:
        drives = [getattr(model, name, None) for name in ("drive_function", "turn_function")]
        self.active = not any(d is not None and np.any(np.asarray(d) >= 0) for d in drives)
        self.total0: float | None = None
        self.potential0 = 0.0
        self.scale = 0.0
        self.growth = 0.0
        self.time_of_growth = 0.0

    def observe(self, row: dict) -> None:
        if not self.active or "energy/total" not in row:
            return
        total = float(row["energy/total"])
        potential = float(row.get("energy/potential", 0.0))
        if self.total0 is None:
            self.total0, self.potential0 = total, potential
        in_play = (abs(float(row.get("energy/kinetic", 0.0)))
                   + abs(float(row.get("energy/strain", 0.0)))
                   + abs(potential - self.potential0)
                   + abs(float(row.get("energy/external_work", 0.0))))
        self.scale = max(self.scale, in_play)
        if total - self.total0 > self.growth:
            self.growth = total - self.total0
            self.time_of_growth = float(row.get("steps/time", np.nan))

    def warnings(self) -> list[str]:
        """One message if the total energy grew by more than ENERGY_GROWTH_LIMIT of the scale."""
        if self.scale > 0 and self.growth > ENERGY_GROWTH_LIMIT * self.scale:
            return [f"the total energy grew by {self.growth:.3g} J (up to t = "
                    f"{self.time_of_growth:.6g}), {100 * self.growth / self.scale:.0f} % of the "
                    f"largest energy in play ({self.scale:.3g} J), though nothing drives the "
                    "model: the time step is probably far too large for the motion (try a "
                    "smaller `analysis.step` or `analysis.accuracy`)"]
        return []
