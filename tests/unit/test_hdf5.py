"""ResultWriter / Result: round trip, status life cycle, crash safety, errors, summary."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

from mecano_py import __version__
from mecano_py.errors import ConvergenceError, OptionError
from mecano_py.output import ResultWriter, open_result, summarize

NODE_NAMES = ["root", "arm.1", "arm.2", "tip"]
N_NODES = len(NODE_NAMES)
N_BEAMS = 1
N_ELEMENTS = 3
REPO_ROOT = Path(__file__).resolve().parents[2]


def make_model() -> dict[str, np.ndarray | list[str]]:
    x0 = np.zeros((N_NODES, 3))
    x0[:, 0] = np.arange(N_NODES, dtype=float)
    return {
        "nodes/name": NODE_NAMES,
        "nodes/x0": x0,
        "beams/name": ["arm"],
        "beams/first_element": np.array([0]),
        "beams/element_count": np.array([N_ELEMENTS]),
        "elements/nodes": np.array([[0, 1], [1, 2], [2, 3]]),
        "elements/beam": np.zeros(N_ELEMENTS, dtype=int),
    }


def make_fields() -> dict[str, tuple[tuple[int, ...], str]]:
    return {
        "steps/time": ((), "f8"),
        "steps/iterations": ((), "i4"),
        "steps/converged": ((), "bool"),
        "nodes/position": ((N_NODES, 3), "f8"),
        "nodes/rotation": ((N_NODES, 4), "f8"),
        "elements/resultant": ((N_ELEMENTS, 6), "f8"),
        "supports/reaction": ((0, 6), "f8"),
    }


def make_step(step: int) -> dict[str, np.ndarray | float | int | bool]:
    """Step ``step``: the tip moves up by 0.1 per step, nodes rotate about z."""
    position = make_model()["nodes/x0"].copy()
    position[:, 2] = 0.1 * step * np.arange(N_NODES) / (N_NODES - 1)
    half_angle = 0.05 * step
    rotation = np.tile([np.cos(half_angle), 0.0, 0.0, np.sin(half_angle)], (N_NODES, 1))
    return {
        "steps/time": 0.25 * step,
        "steps/iterations": 0 if step == 0 else 3,
        "steps/converged": True,
        "nodes/position": position,
        "nodes/rotation": rotation,
        "elements/resultant": np.full((N_ELEMENTS, 6), float(step)),
        "supports/reaction": np.zeros((0, 6)),
    }


ATTRS = {"title": "cantilever", "deck": "title: cantilever\n", "deck_file": "cantilever.yaml",
         "analysis": json.dumps({"type": "static", "steps": 4})}


def new_writer(path: Path) -> ResultWriter:
    return ResultWriter(path, attrs=ATTRS, model=make_model(), fields=make_fields())


def run_python(code: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "HDF5_USE_FILE_LOCKING"}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env["PYTHONPATH"] = str(REPO_ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, env=env, timeout=60)


# -- writer -----------------------------------------------------------------------------------


def test_round_trip_of_model_fields_and_attrs(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    writer = new_writer(path)
    for step in range(5):
        writer.append(make_step(step))
    assert writer.steps == 5
    writer.close("completed", "done")

    with open_result(path) as result:
        assert result.status == "completed"
        assert result.message == "done"
        assert result.title == "cantilever"
        assert result.steps == 5
        assert result.attrs["program"] == "mecano_py"
        assert result.attrs["version"] == __version__
        assert result.attrs["steps"] == 5
        assert result.attrs["deck"] == ATTRS["deck"]
        assert json.loads(result.attrs["analysis"]) == {"type": "static", "steps": 4}
        assert result.attrs["started"] <= result.attrs["ended"]
        assert result.node_names == NODE_NAMES
        np.testing.assert_array_equal(result.times, 0.25 * np.arange(5))
        np.testing.assert_array_equal(result["model/nodes/x0"], make_model()["nodes/x0"])
        assert list(result["/model/beams/name"]) == ["arm"]
        np.testing.assert_array_equal(result["steps/iterations"], [0, 3, 3, 3, 3])
        assert result["steps/converged"].dtype == bool
        assert result["supports/reaction"].shape == (5, 0, 6)

        tip = result.node("tip")
        assert tip.position.shape == (5, 3)
        assert tip.rotation.shape == (5, 4)
        np.testing.assert_allclose(tip.final_position, [3.0, 0.0, 0.4])
        np.testing.assert_allclose(tip.final_rotation, make_step(4)["nodes/rotation"][3])

        listed = {p: (shape, dtype) for p, shape, dtype in result.datasets()}
        assert listed["/nodes/position"] == ((5, N_NODES, 3), "float64")
        assert listed["/model/nodes/name"] == ((N_NODES,), "str")
        assert listed["/steps/iterations"] == ((5,), "int32")

    with h5py.File(path, "r") as raw:  # the layout itself, as a script would see it
        assert raw["nodes/position"].maxshape == (None, N_NODES, 3)
        assert raw["nodes/position"].chunks[0] >= 1
        assert h5py.check_string_dtype(raw["model/nodes/name"].dtype).encoding == "utf-8"


def test_status_is_running_until_close(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    writer = new_writer(path)
    writer.append(make_step(0))
    with open_result(path) as result:  # inspected while the writer is open, same process
        assert result.status == "running"
        assert result.steps == 1
        assert "ended" not in result.attrs
    writer.close("diverged", "diverged at t = 0.25")
    with open_result(path) as result:
        assert result.status == "diverged"
        assert result.message == "diverged at t = 0.25"


def test_existing_file_is_truncated(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    with new_writer(path) as writer:
        for step in range(3):
            writer.append(make_step(step))
    with new_writer(path) as writer:
        writer.append(make_step(0))
    with open_result(path) as result:
        assert result.steps == 1
        assert result.status == "completed"


def test_exception_in_context_leaves_failed_status_and_steps(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    with pytest.raises(RuntimeError, match="matrix is singular"):
        with new_writer(path) as writer:
            for step in range(3):
                writer.append(make_step(step))
            raise RuntimeError("matrix is singular")
    with open_result(path) as result:
        assert result.status == "failed"
        assert result.message == "matrix is singular"
        assert result.steps == 3
        assert result["nodes/position"].shape == (3, N_NODES, 3)
        np.testing.assert_allclose(result.node("tip").final_position, [3.0, 0.0, 0.2])


@pytest.mark.parametrize(("error", "status"), [
    (KeyboardInterrupt(), "interrupted"),
    (ConvergenceError("no convergence at t = 0.5", level=0.5), "diverged"),
])
def test_interrupt_and_divergence_statuses(tmp_path: Path, error: BaseException,
                                           status: str) -> None:
    path = tmp_path / "run.h5"
    with pytest.raises(type(error)):
        with new_writer(path) as writer:
            writer.append(make_step(0))
            raise error
    with open_result(path) as result:
        assert result.status == status
        assert result.steps == 1


def test_explicit_close_inside_context_is_kept(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    with new_writer(path) as writer:
        writer.append(make_step(0))
        writer.close("diverged", "stopped at t = 0")
    assert writer.closed
    with open_result(path) as result:
        assert result.status == "diverged"
    with pytest.raises(ValueError, match="already closed"):
        writer.append(make_step(1))
    with pytest.raises(ValueError, match="already closed"):
        writer.close("completed")


def test_crash_keeps_appended_steps(tmp_path: Path) -> None:
    path = tmp_path / "crash.h5"
    code = f"""
        import os, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_hdf5 import make_step, new_writer
        writer = new_writer({str(path)!r})
        for step in range(3):
            writer.append(make_step(step))
        os._exit(1)
    """
    completed = run_python(code)
    assert completed.returncode == 1, completed.stderr
    with open_result(path) as result:
        assert result.status == "running"
        assert result.steps == 3
        assert result["nodes/position"].shape == (3, N_NODES, 3)
        np.testing.assert_array_equal(result.times, [0.0, 0.25, 0.5])
        assert "(incomplete" in summarize(path)


def test_second_writer_in_same_process_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    with new_writer(path) as writer:
        writer.append(make_step(0))
        with pytest.raises(OptionError, match="in use by another run"):
            new_writer(path)
        writer.append(make_step(1))
    with open_result(path) as result:
        assert result.steps == 2
        assert result.status == "completed"


def test_second_writer_in_other_process_is_refused_and_file_kept(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    with new_writer(path) as writer:
        writer.append(make_step(0))
        code = f"""
            import sys
            sys.path.insert(0, {str(Path(__file__).parent)!r})
            from mecano_py.errors import OptionError
            from test_hdf5 import new_writer
            try:
                new_writer({str(path)!r})
            except OptionError as exc:
                print(exc)
                sys.exit(3)
        """
        completed = run_python(code)
        if "in use" not in completed.stdout and completed.returncode == 0:
            pytest.skip("file locking is not available on this file system")
        assert completed.returncode == 3, completed.stderr
        assert f"output file {path} is in use by another run" in completed.stdout
        writer.append(make_step(1))  # the running file was not truncated
    with open_result(path) as result:
        assert result.steps == 2


def test_missing_extra_keys_and_wrong_shape(tmp_path: Path) -> None:
    with new_writer(tmp_path / "run.h5") as writer:
        step = make_step(0)
        del step["nodes/rotation"]
        with pytest.raises(ValueError, match="missing `nodes/rotation`"):
            writer.append(step)

        step = make_step(0) | {"nodes/velocity": np.zeros((N_NODES, 3))}
        with pytest.raises(ValueError, match="unknown `nodes/velocity`"):
            writer.append(step)

        step = make_step(0) | {"nodes/position": np.zeros((N_NODES, 4))}
        with pytest.raises(ValueError, match=r"`nodes/position`: expected shape \(4, 3\), "
                                             r"got \(4, 4\)"):
            writer.append(step)

        step = make_step(0) | {"steps/iterations": 2.5}
        with pytest.raises(ValueError, match="`steps/iterations`: expected dtype int32"):
            writer.append(step)
        assert writer.steps == 0  # nothing half-written
        writer.append(make_step(0))
        assert writer.steps == 1


def test_non_finite_values_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    with new_writer(path) as writer:
        writer.append(make_step(0))
        step = make_step(1)
        step["nodes/position"][2, 1] = np.nan
        with pytest.raises(ValueError, match="`nodes/position`: 1 non-finite"):
            writer.append(step)
        with pytest.raises(ValueError, match="`steps/time`"):
            writer.append(make_step(1) | {"steps/time": np.inf})
    with open_result(path) as result:
        assert result.steps == 1
        assert result["nodes/position"].shape == (1, N_NODES, 3)


def test_bad_declarations(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    with pytest.raises(ValueError, match="reserved"):
        ResultWriter(path, attrs={"status": "x"}, model={}, fields={})
    with pytest.raises(ValueError, match="must be a str, int or float"):
        ResultWriter(path, attrs={"title": None}, model={}, fields={})  # type: ignore[dict-item]
    with pytest.raises(ValueError, match="/model"):
        ResultWriter(path, attrs={}, model={}, fields={"model/x": ((), "f8")})
    with pytest.raises(ValueError, match="numeric or bool"):
        ResultWriter(path, attrs={}, model={}, fields={"labels": ((), "U4")})
    with pytest.raises(ValueError, match="unknown status"):
        with new_writer(path) as writer:
            writer.close("finished")


def test_chunks_and_compression_follow_array_size(tmp_path: Path) -> None:
    path = tmp_path / "big.h5"
    fields = {"steps/time": ((), "f8"), "nodes/position": ((5000, 3), "f8"),
              "huge": ((100_000, 3), "f8")}
    with ResultWriter(path, attrs={}, model={}, fields=fields) as writer:
        writer.append({"steps/time": 0.0, "nodes/position": np.zeros((5000, 3)),
                       "huge": np.zeros((100_000, 3))})
    with h5py.File(path, "r") as raw:
        small, medium, huge = raw["steps/time"], raw["nodes/position"], raw["huge"]
        assert small.compression is None
        assert medium.compression == "gzip"
        for dataset in (small, medium, huge):
            chunk_bytes = dataset.dtype.itemsize * np.prod(dataset.chunks)
            assert chunk_bytes <= 1024 * 1024
        assert medium.chunks == (1, 5000, 3)
        assert huge.chunks[0] == 1 and huge.chunks[1] < 100_000


# -- reader -----------------------------------------------------------------------------------


@pytest.fixture
def result_file(tmp_path: Path) -> Path:
    path = tmp_path / "run.h5"
    with new_writer(path) as writer:
        for step in range(5):
            writer.append(make_step(step))
    return path


def test_unknown_node_suggests_closest(result_file: Path) -> None:
    with open_result(result_file) as result:
        with pytest.raises(OptionError, match=r"unknown node `tipp`; did you mean `tip`\? "
                                              r"known: root, arm\.1"):
            result.node("tipp")
        with pytest.raises(OptionError, match="unknown dataset `/nodes/positon`; did you mean "
                                              "`/nodes/position`"):
            result["nodes/positon"]
        with pytest.raises(OptionError, match="is a group"):
            result["nodes"]


def test_non_hdf5_and_foreign_files_are_refused(tmp_path: Path) -> None:
    text_file = tmp_path / "deck.yaml"
    text_file.write_text("title: not a result\n")
    with pytest.raises(OptionError, match="is not an HDF5 file"):
        open_result(text_file)
    with pytest.raises(OptionError, match="does not exist"):
        open_result(tmp_path / "missing.h5")
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as raw:
        raw["x"] = np.zeros(3)
    with pytest.raises(OptionError, match="not a mecano_py result"):
        open_result(foreign)


def test_summarize(result_file: Path) -> None:
    text = summarize(result_file, nodes=["tip"])
    assert "title:    cantilever" in text
    assert "status:   completed" in text
    assert f"mecano_py {__version__}" in text
    assert "5 stored, load factor 0 .. 1" in text
    assert "4 nodes" in text and "1 beam," in text and "3 elements" in text
    assert "/nodes/position" in text and "(5, 4, 3)" in text
    assert "node tip:" in text
    assert "final position: (3, 0, 0.4)" in text
    assert "final rotation: (0.980067, 0, 0, 0.198669)" in text
    with pytest.raises(OptionError, match="did you mean `tip`"):
        summarize(result_file, nodes=["Tip"])
