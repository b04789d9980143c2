"""The result reader (open_result): node, joint and beam histories, run data, partial files,
named series for plots, and the inspect tables (text, JSON, CSV) built on it.

The files are written with the ResultWriter from closed-form step functions, so every value
read back is compared with the exact value that was written (equality, not a tolerance).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

import mecano_py
from mecano_py.errors import MecanoError, OptionError
from mecano_py.output import ResultWriter, open_result
from mecano_py.output.inspection import (
    csv_text,
    history_columns,
    inspect_csv,
    resolve_series,
    run_columns,
    summary_dict,
    summary_text,
)

NODES = ["root", "arm.1", "tip", "body"]  # `body` is in no element (a rigid body's node)
N, M, STEPS = len(NODES), 2, 6
X0 = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0]])
DT = 0.1


def model() -> dict:
    return {
        "nodes/name": NODES,
        "nodes/x0": X0,
        "beams/name": ["arm"],
        "beams/first_element": np.array([0]),
        "beams/element_count": np.array([M]),
        "elements/nodes": np.array([[0, 1], [1, 2]]),
        "elements/beam": np.zeros(M, dtype=int),
        "elements/length": np.array([1.0, 1.0]),
        "supports/node": np.array([0]),
        "supports/fixed": np.ones((1, 6), dtype=bool),
        "joints/name": ["elbow", "slide", "motions[0]"],
        "joints/type": ["hinge", "prismatic", "hinge"],
        "joints/nodes": np.array([[1, 2], [-1, 3], [-1, 0]]),
    }


def fields() -> dict:
    return {
        "steps/time": ((), "f8"),
        "steps/iterations": ((), "i4"),
        "steps/converged": ((), "bool"),
        "nodes/position": ((N, 3), "f8"),
        "nodes/rotation": ((N, 4), "f8"),
        "nodes/velocity": ((N, 3), "f8"),
        "nodes/angular_velocity": ((N, 3), "f8"),
        "nodes/angular_velocity_body": ((N, 3), "f8"),
        "elements/resultant": ((M, 6), "f8"),
        "elements/strain": ((M, 6), "f8"),
        "supports/reaction": ((1, 6), "f8"),
        "energy/kinetic": ((), "f8"),
        "energy/strain": ((), "f8"),
        "momentum/linear": ((3,), "f8"),
        "joints/elbow/reaction": ((6,), "f8"),
        "joints/elbow/angle": ((), "f8"),
        "joints/slide/reaction": ((6,), "f8"),
        "joints/slide/travel": ((), "f8"),
    }


def angle(k: int) -> float:
    return 0.3 * k


def step(k: int) -> dict:
    """Step k: every node turns about z by angle(k); the tip rises by 0.1 k; values exact."""
    t = DT * k
    half = 0.5 * angle(k)
    position = X0.copy()
    position[2, 2] = 0.1 * k
    velocity = np.zeros((N, 3))
    velocity[2, 2] = 0.1 / DT
    omega = np.tile([0.0, 0.0, 0.3 / DT], (N, 1))
    resultant = np.array([[1.0, 2, 3, 4, 5, 6], [7, 8, 9, 10, 11, 12]]) * k
    return {
        "steps/time": t,
        "steps/iterations": 0 if k == 0 else 2 + k,
        "steps/converged": True,
        "nodes/position": position,
        "nodes/rotation": np.tile([np.cos(half), 0, 0, np.sin(half)], (N, 1)),
        "nodes/velocity": velocity,
        "nodes/angular_velocity": omega,
        "nodes/angular_velocity_body": omega,
        "elements/resultant": resultant,
        "elements/strain": resultant * 1e-3,
        "supports/reaction": np.full((1, 6), -float(k)),
        "energy/kinetic": 0.5 * k,
        "energy/strain": float(k * k),
        "momentum/linear": np.array([0.0, 0.0, float(k)]),
        "joints/elbow/reaction": np.arange(6.0) + k,
        "joints/elbow/angle": angle(k),
        "joints/slide/reaction": -np.arange(6.0) - k,
        "joints/slide/travel": 0.01 * k,
    }


ATTRS = {"title": "reader test", "deck": "title: reader test\nnodes: {}\n",
         "deck_file": "reader.yaml",
         "analysis": json.dumps({"type": "dynamic", "end": 0.5, "step": DT,
                                 "integrator": {"scheme": "newmark"}})}


def write(path: Path, steps: int = STEPS, close: bool = True) -> ResultWriter:
    writer = ResultWriter(path, attrs=ATTRS, model=model(), fields=fields())
    for k in range(steps):
        writer.append(step(k))
    if close:
        writer.close("completed")
    return writer


@pytest.fixture
def result_file(tmp_path: Path) -> Path:
    path = tmp_path / "run.h5"
    write(path)
    return path


def expected(name: str) -> np.ndarray:
    return np.array([step(k)[name] for k in range(STEPS)])


# -- the reader -------------------------------------------------------------------------------


def test_top_level_open_result_is_the_reader(result_file: Path) -> None:
    with mecano_py.open_result(result_file) as result:
        assert result.status == "completed" and result.message == ""
        assert result.steps == STEPS


def test_node_history(result_file: Path) -> None:
    with open_result(result_file) as result:
        tip = result.node("tip")
    # arrays stay valid once the file is closed
    np.testing.assert_array_equal(tip.position, expected("nodes/position")[:, 2])
    np.testing.assert_array_equal(tip.displacement, expected("nodes/position")[:, 2] - X0[2])
    np.testing.assert_array_equal(tip.rotation, expected("nodes/rotation")[:, 2])
    np.testing.assert_array_equal(tip.velocity, expected("nodes/velocity")[:, 2])
    np.testing.assert_array_equal(tip.angular_velocity, expected("nodes/angular_velocity")[:, 2])
    np.testing.assert_array_equal(tip.angular_velocity_body,
                                  expected("nodes/angular_velocity_body")[:, 2])
    np.testing.assert_array_equal(tip.times, DT * np.arange(STEPS))
    assert tip.index == 2 and tip.name == "tip"
    assert tip.quantities == ["position", "displacement", "rotation", "velocity",
                              "angular_velocity", "angular_velocity_body"]
    columns = tip.columns()
    assert list(columns)[:7] == ["x", "y", "z", "ux", "uy", "uz", "qw"]
    np.testing.assert_array_equal(columns["uz"], 0.1 * np.arange(STEPS))
    np.testing.assert_array_equal(columns["wbz"], np.full(STEPS, 0.3 / DT))


def test_velocity_absent_in_a_static_file(tmp_path: Path) -> None:
    path = tmp_path / "static.h5"
    static = {k: v for k, v in fields().items() if "velocity" not in k}
    with ResultWriter(path, attrs=ATTRS, model=model(), fields=static) as writer:
        for k in range(3):
            writer.append({key: v for key, v in step(k).items() if key in static})
    with open_result(path) as result:
        tip = result.node("tip")
    assert "velocity" not in tip.quantities
    with pytest.raises(OptionError, match=r"node `tip`: no velocity stored \(stored: position"):
        _ = tip.velocity


def test_joint_history(result_file: Path) -> None:
    with open_result(result_file) as result:
        assert result.joint_names == ["elbow", "slide"]  # the motion's hidden joint is not
        elbow = result.joint("elbow")
        slide = result.joint("slide")
    assert elbow.type == "hinge" and elbow.nodes == ("arm.1", "tip")
    assert slide.type == "prismatic" and slide.nodes == ("ground", "body")
    np.testing.assert_array_equal(elbow.angle, 0.3 * np.arange(STEPS))
    np.testing.assert_array_equal(elbow.reaction, expected("joints/elbow/reaction"))
    np.testing.assert_array_equal(slide.travel, 0.01 * np.arange(STEPS))
    with pytest.raises(OptionError, match="joint `slide`: no angle stored"):
        _ = slide.angle
    assert list(elbow.columns()) == ["fx", "fy", "fz", "mx", "my", "mz", "angle"]


def test_beam_history(result_file: Path) -> None:
    with open_result(result_file) as result:
        arm = result.beam("arm")
    np.testing.assert_array_equal(arm.resultant, expected("elements/resultant"))
    np.testing.assert_array_equal(arm.strain, expected("elements/strain"))
    np.testing.assert_array_equal(arm.elements, [0, 1])
    np.testing.assert_array_equal(arm.nodes, [0, 1, 2])
    assert arm.node_names == ["root", "arm.1", "tip"]
    np.testing.assert_array_equal(arm.s, [0.5, 1.5])  # element middles, reference length
    np.testing.assert_array_equal(arm.position, expected("nodes/position")[:, :3])
    long = arm.columns()  # one row per step and element
    assert list(long)[:4] == ["time", "element", "s", "N1"]
    assert len(long["time"]) == STEPS * M
    np.testing.assert_array_equal(long["element"], np.tile([0, 1], STEPS))
    np.testing.assert_array_equal(long["M3"], expected("elements/resultant")[..., 5].ravel())


def test_run_data(result_file: Path) -> None:
    with open_result(result_file) as result:
        assert result.settings == json.loads(ATTRS["analysis"])
        assert result.analysis_type == "dynamic"
        assert result.deck == ATTRS["deck"] and result.deck_file == "reader.yaml"
        np.testing.assert_array_equal(result.energy["kinetic"], 0.5 * np.arange(STEPS))
        assert sorted(result.energy) == ["kinetic", "strain"]
        np.testing.assert_array_equal(result.momentum["linear"], expected("momentum/linear"))
        np.testing.assert_array_equal(result.step_data["iterations"],
                                      expected("steps/iterations"))
        np.testing.assert_array_equal(result.reference_positions, X0)
        rows = result.read_steps("nodes/position", [4, 1])
        assert sorted(rows) == [1, 4]
        np.testing.assert_array_equal(rows[4], step(4)["nodes/position"])
        with pytest.raises(OptionError, match=r"step 6 is not stored .* \(0 \.\. 5\)"):
            result.read_steps("nodes/position", [6])


@pytest.mark.parametrize(("call", "message"), [
    (lambda r: r.node("tpi"), r"unknown node `tpi`; did you mean `tip`\?"),
    (lambda r: r.joint("elbw"), r"unknown joint `elbw`; did you mean `elbow`\?"),
    (lambda r: r.beam("ram"), r"unknown beam `ram`; did you mean `arm`\?"),
    (lambda r: r.group("enrgy"), r"unknown group `enrgy`; did you mean `energy`\?"),
    (lambda r: r.node("tip").get("positon"), r"did you mean `position`\?"),
])
def test_unknown_names_suggest(result_file: Path, call, message: str) -> None:
    with open_result(result_file) as result:
        with pytest.raises(MecanoError, match=message):
            call(result)


def test_partial_file_reads_consistently(tmp_path: Path) -> None:
    """A run killed while writing can leave datasets of different lengths (HDF5 resizes them
    one by one); the reader cuts every history to the shortest, with status `running`."""
    path = tmp_path / "killed.h5"
    writer = write(path, steps=4, close=False)
    writer._file.flush()
    writer._file.close()  # as if the process died: no close(), status stays `running`
    with h5py.File(path, "r+") as raw:  # one more step half-written: only the positions
        raw["nodes/position"].resize(5, axis=0)
        raw["nodes/position"][4] = step(4)["nodes/position"]
    with open_result(path) as result:
        assert result.status == "running"
        assert result.steps == 4
        assert result.node("tip").position.shape == (4, 3)
        assert result.joint("elbow").angle.shape == (4,)
        assert result.beam("arm").resultant.shape == (4, M, 6)
        assert len(result.times) == 4
    assert "(incomplete" in summary_text(path)


def test_file_with_no_steps(tmp_path: Path) -> None:
    path = tmp_path / "empty.h5"
    write(path, steps=0)
    with open_result(path) as result:
        assert result.steps == 0
        assert result.node("tip").position.shape == (0, 3)
    text = summary_text(path, nodes=["tip"], tables=True)
    assert "(no steps stored)" in text


# -- named series (the plot's data) -----------------------------------------------------------


@pytest.mark.parametrize(("spec", "labels", "values"), [
    ("node:tip.z", ["node:tip.z"], lambda: 0.1 * np.arange(STEPS)),
    ("node:arm.1.x", ["node:arm.1.x"], lambda: np.ones(STEPS)),  # a dotted node name
    ("node:tip", ["node:tip.x", "node:tip.y", "node:tip.z"], None),
    ("joint:elbow", ["joint:elbow.angle"], lambda: 0.3 * np.arange(STEPS)),
    ("joint:slide", ["joint:slide.travel"], lambda: 0.01 * np.arange(STEPS)),
    ("joint:elbow.mz", ["joint:elbow.mz"], lambda: 5.0 + np.arange(STEPS)),
    ("beam:arm.M3[-1]", ["beam:arm[1].M3"], lambda: 12.0 * np.arange(STEPS)),
    ("beam:arm.N1", ["beam:arm[0].N1", "beam:arm[1].N1"], None),
    ("energy", ["energy.kinetic", "energy.strain"], None),
    ("energy.strain", ["energy.strain"], lambda: np.arange(STEPS) ** 2.0),
    ("momentum.linear.z", ["momentum.linear.z"], lambda: np.arange(STEPS, dtype=float)),
    ("steps.iterations", ["steps.iterations"], None),
    ("/supports/reaction", [f"/supports/reaction.{k}" for k in range(6)], None),
])
def test_resolve_series(result_file: Path, spec: str, labels: list[str], values) -> None:
    with open_result(result_file) as result:
        series = resolve_series(result, spec)
    assert [s.label for s in series] == labels
    for s in series:
        assert s.values.shape == (STEPS,)
    if values is not None:
        np.testing.assert_array_equal(series[0].values, values())


@pytest.mark.parametrize(("spec", "message"), [
    ("node:tipp.z", r"unknown node `tipp`; did you mean `tip`"),
    ("node:tip.q", r"unknown node quantity `q`"),
    ("beam:arm.N1[2]", r"beam `arm` has 2 elements \(0 \.\. 1\); no element 2"),
    ("joint:elbow.angle[0]", r"only for beams"),
    ("enrgy", r"unknown quantity `enrgy`; did you mean `energy`"),
    ("energy.kinetik", r"did you mean `kinetic`"),
    ("steps", r"`steps` needs a name"),
])
def test_resolve_series_errors(result_file: Path, spec: str, message: str) -> None:
    with open_result(result_file) as result:
        with pytest.raises(OptionError, match=message):
            resolve_series(result, spec)


# -- inspect tables ---------------------------------------------------------------------------


def test_summary_dict_matches_the_file(result_file: Path) -> None:
    data = json.loads(json.dumps(summary_dict(result_file, nodes=["tip"], joints=["elbow"],
                                              beams=["arm"])))
    assert data["status"] == "completed" and data["steps"] == STEPS
    assert data["settings"] == json.loads(ATTRS["analysis"])
    assert data["deck"] == ATTRS["deck"]
    assert data["names"]["joints"] == ["elbow", "slide"]
    assert data["time_range"] == [0.0, DT * (STEPS - 1)]
    shapes = {d["path"]: d["shape"] for d in data["datasets"]}
    assert shapes["/nodes/position"] == [STEPS, N, 3]
    tip = data["histories"]["node:tip"]
    np.testing.assert_array_equal(tip["z"], 0.1 * np.arange(STEPS))
    np.testing.assert_array_equal(tip["time"], DT * np.arange(STEPS))
    np.testing.assert_array_equal(data["histories"]["joint:elbow"]["angle"],
                                  0.3 * np.arange(STEPS))
    assert len(data["histories"]["beam:arm"]["N1"]) == STEPS * M


def test_csv_round_trips_exactly(result_file: Path) -> None:
    rows = list(csv.DictReader(io.StringIO(inspect_csv(result_file, nodes=["tip"]))))
    assert len(rows) == STEPS
    assert list(rows[0])[:4] == ["time", "x", "y", "z"]
    np.testing.assert_array_equal([float(r["qz"]) for r in rows],
                                  expected("nodes/rotation")[:, 2, 3])  # repr: exact
    run = list(csv.DictReader(io.StringIO(inspect_csv(result_file))))
    assert "energy.kinetic" in run[0] and "momentum.linear.z" in run[0]
    assert [r["steps.converged"] for r in run] == ["1"] * STEPS
    assert [int(r["steps.iterations"]) for r in run] == list(expected("steps/iterations"))
    with pytest.raises(OptionError, match="at most one of"):
        inspect_csv(result_file, nodes=["tip"], joints=["elbow"])


def test_text_tables(result_file: Path) -> None:
    text = summary_text(result_file, nodes=["tip"], joints=["elbow"], beams=["arm"],
                        tables=True, every=2, deck=True)
    assert "joint elbow: hinge between arm.1 and tip, stored: reaction, angle" in text
    assert "beam arm: 2 elements, nodes root .. tip" in text
    assert "settings:" in text and "integrator = {scheme: newmark}" in text
    assert "deck text:\n  title: reader test" in text
    # every 2nd step and the last: steps 0, 2, 4, 5 of the elbow's angle column
    block = text.split("joint elbow:")[1].split("beam arm:")[0].strip().splitlines()[2:]
    assert [float(line.split()[-1]) for line in block] == pytest.approx(
        [angle(k) for k in (0, 2, 4, 5)], rel=1e-6)  # printed with 6 digits


def test_columns_helpers(result_file: Path) -> None:
    with open_result(result_file) as result:
        columns = history_columns(result, "node", "tip")
        assert list(columns)[0] == "time"
        run = run_columns(result)
    assert csv_text({"a": np.array([1.5]), "b": np.array([True])}) == "a,b\n1.5,1\n"
    assert "steps.time" not in run and "time" in run
