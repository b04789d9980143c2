"""The cheaper per-step paths of small dynamic models give the bits of the general ones.

- inertia_forces of one node (a rigid body) takes Python floats for the vector algebra and
  the numpy kernels of the array path for the matrix products: checked bit for bit against
  the array path on the same one-node input (forces and the three tangent blocks).
- gravity_forces of one node likewise, against two copies of the node (the array path).
- StepRecorder.energies (api.solve without a results file: only the energy monitor reads
  the step) updates the work sums by the arithmetic of StepRecorder.row: over a whole run
  its fields and sums equal the row's exactly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mecano_py import api
from mecano_py.elements import inertia
from mecano_py.elements.inertia import NodalInertia, rigid_body_inertia
from mecano_py.recording import StepRecorder
from mecano_py.rotations import exp as so3_exp

ROOT = Path(__file__).resolve().parents[2]
RNG = np.random.default_rng(20261213)


@pytest.mark.parametrize("scale", [1.0, 1e-6, 1e3])
def test_one_node_inertia_is_bitwise_the_array_path(scale):
    for _ in range(200):
        a = RNG.normal(size=(3, 3))
        s, j = rigid_body_inertia(RNG.uniform(0.1, 20), a @ a.T + np.eye(3),
                                  RNG.normal(size=3) * scale)
        ni = NodalInertia(np.array([0]), np.array([RNG.uniform(0.1, 20)]), s[None], j[None])
        args = (ni, so3_exp(RNG.normal(size=(1, 3)) * 2),
                *(RNG.normal(size=(1, 3)) * 100 * scale for _ in range(3)))
        for with_tangent in (True, False):
            fast = inertia.inertia_forces(*args, with_tangent=with_tangent)
            ref = inertia._all_nodes(*args, with_tangent)
            for name in ("force", "mass", "gyro", "stiff"):
                x, y = getattr(fast, name), getattr(ref, name)
                assert (x is None and y is None) or (
                    x.shape == y.shape and np.array_equal(x, y)), name


def test_one_node_gravity_is_bitwise_the_array_path():
    # the array path: two copies of the node, first row
    for _ in range(300):
        m, s = RNG.uniform(0.1, 20), RNG.normal(size=3)
        ni = NodalInertia(np.array([0]), np.array([m]), s[None], np.eye(3)[None])
        two = NodalInertia(np.array([0, 1]), np.array([m, m]), np.stack([s, s]),
                           np.stack([np.eye(3)] * 2))
        r, g = so3_exp(RNG.normal(size=(1, 3)) * 2), RNG.normal(size=3) * 10
        force, stiff = inertia.gravity_forces(ni, r, g)
        force2, stiff2 = inertia.gravity_forces(two, np.concatenate([r, r]), g)
        assert force.shape == (1, 6) and stiff.shape == (1, 6, 6)
        assert np.array_equal(force[0], force2[0]) and np.array_equal(stiff[0], stiff2[0])


class _Both:
    """Feeds every stored step to row and to energies of two recorders."""

    def __init__(self, model, dynamic):
        self.full = StepRecorder(model, dynamic=dynamic)
        self.light = StepRecorder(model, dynamic=dynamic)
        self.steps = 0

    def check(self, st, ev, record):
        row = self.full.row(st, ev, record)
        light = self.light.energies(st, ev, record)
        assert set(light) == {k for k in row if k.startswith("energy/")} | {"steps/time"}
        for key, value in light.items():
            assert value == row[key], key
        assert self.light.external_work == self.full.external_work
        assert self.light.drive_work == self.full.drive_work
        self.steps += 1


@pytest.mark.parametrize("deck_name, overrides", [
    ("spin_up.yaml", {"analysis.end": "0.1"}),                  # a drive: drive_work grows
    ("heavy_top_joint.yaml", {"analysis.end": "0.05"}),          # a joint, gravity
    ("cantilever_tip_load.yaml", {}),                            # statics: external work
])
def test_energy_only_rows_equal_the_full_rows(deck_name, overrides, monkeypatch):
    deck = api.load_deck(ROOT / "inputs" / deck_name, overrides=overrides)
    model = api.build_model(deck)
    both = _Both(model, deck.analysis.type == "dynamic")
    import mecano_py.solvers.adaptive as adaptive
    import mecano_py.solvers.static as static

    def wrap(solver):
        def run(system, state, settings, store, **kw):
            def both_store(st, ev, record):
                both.check(st, ev, record)
                store(st, ev, record)
            return solver(system, state, settings, both_store, **kw)
        return run
    monkeypatch.setattr(adaptive, "integrate", wrap(adaptive.integrate))
    monkeypatch.setattr(static, "solve_static", wrap(static.solve_static))
    result = api.solve(model, deck)
    assert result.status == "completed"
    assert both.steps == result.steps - 1 > 3     # every step after the initial one
    assert both.full.external_work != 0.0 or both.full.drive_work != 0.0


class _Blocks:
    """Feeds every stored step to energies (one by one) and to energies_block (in blocks of
    uneven sizes) of two recorders, and both results to two energy monitors."""

    def __init__(self, model, sizes):
        from mecano_py.monitor import EnergyMonitor

        self.single = StepRecorder(model, dynamic=True)
        self.block = StepRecorder(model, dynamic=True)
        self.monitors = EnergyMonitor(model), EnergyMonitor(model)
        self.sizes, self.pending, self.rows, self.blocks = list(sizes), [], [], []

    def feed(self, st, ev, record):
        row = self.single.energies(st, ev, record)
        self.monitors[0].observe(row)
        self.rows.append(row)
        self.pending.append(self.block.energy_inputs(st, ev, record))
        if len(self.pending) >= self.sizes[len(self.blocks) % len(self.sizes)]:
            self.flush()

    def flush(self):
        if self.pending:
            out = self.block.energies_block(self.pending)
            self.monitors[1].observe_block(out)
            self.blocks.append(out)
            self.pending = []


@pytest.mark.parametrize("deck_name, overrides", [
    ("spin_up.yaml", {"analysis.end": "0.3"}),                  # a drive: drive_work grows
    ("heavy_top_joint.yaml", {"analysis.end": "0.05"}),          # a joint, gravity
    ("heavy_top.yaml", {"analysis.end": "0.2", "analysis.step": "0.005"}),  # supports
    ("free_flying_beam.yaml", {"analysis.end": "1.5",            # beams, applied loads,
                               "analysis.beam_mass": "consistent"}),   # element mass
])
def test_energies_in_blocks_equal_the_step_by_step_energies(deck_name, overrides, monkeypatch):
    deck = api.load_deck(ROOT / "inputs" / deck_name, overrides=overrides)
    model = api.build_model(deck)
    feeder = _Blocks(model, sizes=(1, 5, 2, 17))
    import mecano_py.solvers.adaptive as adaptive

    solver = adaptive.integrate

    def run(system, state, settings, store, **kw):
        def both_store(st, ev, record):
            feeder.feed(st, ev, record)
            store(st, ev, record)
        return solver(system, state, settings, both_store, **kw)
    monkeypatch.setattr(adaptive, "integrate", run)
    result = api.solve(model, deck)
    feeder.flush()
    assert result.status == "completed" and len(feeder.rows) > 20
    assert len(feeder.blocks) > 4
    # the sums over nodes and dofs may add in another order: round-off of the largest
    # energy in play, times the number of steps the work sums ran over
    scale = max(abs(v) for row in feeder.rows for k, v in row.items() if k.startswith("energy"))
    for key in feeder.rows[0]:
        single = np.array([row[key] for row in feeder.rows])
        block = np.concatenate([b[key] for b in feeder.blocks])
        assert np.allclose(block, single, rtol=0, atol=1e-13 * scale * len(single)), key
    assert feeder.block.external_work == pytest.approx(feeder.single.external_work,
                                                       rel=1e-12, abs=1e-12)
    assert feeder.block.drive_work == pytest.approx(feeder.single.drive_work, rel=1e-12,
                                                    abs=1e-12)
    one, many = feeder.monitors
    for name in ("balance0", "potential0", "scale", "growth", "time_of_growth"):
        assert getattr(many, name) == pytest.approx(getattr(one, name), rel=1e-9,
                                                    abs=1e-12 * one.scale), name


def test_energy_monitor_warns_from_blocks_as_from_steps():
    """A run whose balance grows by half its energy: the same warning either way."""
    from mecano_py.monitor import EnergyMonitor

    model = api.build_model(api.load_deck(ROOT / "inputs" / "heavy_top.yaml"))
    t = np.linspace(0, 1, 50)
    kinetic = 10 + 5 * t ** 2
    rows = {"steps/time": t, "energy/kinetic": kinetic, "energy/strain": 0 * t,
            "energy/potential": 0 * t, "energy/external_work": 0 * t, "energy/total": kinetic}
    one, many = EnergyMonitor(model), EnergyMonitor(model)
    for i in range(t.size):
        one.observe({key: float(value[i]) for key, value in rows.items()})
    many.observe_block({key: value[:7] for key, value in rows.items()})
    many.observe_block({key: value[7:] for key, value in rows.items()})
    assert one.warnings() and many.warnings() == one.warnings()


def test_counted_record_is_replace_with_the_count():
    from dataclasses import FrozenInstanceError, replace

    from mecano_py.solvers.static import StepRecord

    record = StepRecord(3, 0.25, 0.01, 4, 1e-9, 1e-6, True, 1, (0.1, 0.01), 7, 0.5, 2)
    counted = record.counted(5)
    assert counted == replace(record, factorizations=5) and counted is not record
    assert record.factorizations == 0 and type(counted) is StepRecord
    with pytest.raises(FrozenInstanceError):
        counted.factorizations = 6
