"""`mecano inspect` (tables, --json, --csv), `mecano plot` (time histories, shapes) and
`mecano export --xdmf` on real runs: the static bend45 deck and a shortened copy of the
slider-crank deck (dynamic, beams, rigid bodies, joints).

Every check compares what the command printed, drew or referenced with the HDF5 file read
directly by h5py.
"""

from __future__ import annotations

import csv
import io
import json
import struct
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest

pytest.importorskip("matplotlib")

from mecano_py import plot as pictures  # noqa: E402
from mecano_py.output.xdmf import export_xdmf, rotation_axes  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def static_file(tmp_path_factory, mecano, bend45) -> Path:
    out = tmp_path_factory.mktemp("static") / "bend45.h5"
    result = mecano("run", bend45, "-o", out, "-q")
    assert result.exit_code == 0, result.stderr
    return out


@pytest.fixture(scope="module")
def dynamic_file(tmp_path_factory, mecano, repo_root) -> Path:
    """The slider-crank deck cut to 10 steps of 4e-4 s (the full run takes ~10 s)."""
    folder = tmp_path_factory.mktemp("dynamic")
    text = (repo_root / "inputs" / "slider_crank.yaml").read_text(encoding="utf-8")
    assert "end: 0.08" in text and "step: 0.0002" in text
    deck = folder / "slider_crank.yaml"
    deck.write_text(text.replace("end: 0.08", "end: 0.004").replace("step: 0.0002",
                                                                      "step: 0.0004"),
                    encoding="utf-8")
    out = folder / "slider_crank.h5"
    result = mecano("run", deck, "-o", out, "-q")
    assert result.exit_code == 0, result.stderr
    return out


def node_index(f: h5py.File, name: str) -> int:
    return list(f["model/nodes/name"].asstr()[()]).index(name)


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, data[:8]
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


# -- inspect ----------------------------------------------------------------------------------


def test_inspect_lists_settings_and_deck(mecano, dynamic_file) -> None:
    result = mecano("inspect", dynamic_file)
    assert result.exit_code == 0, result.stderr
    out = result.stdout
    assert "settings:" in out and "  end = 0.004" in out
    assert "/joints/guide/travel" in out and "(11,)" in out
    assert "deck text:\n  mecano: 1" in out
    chosen = mecano("inspect", dynamic_file, "--joint", "guide")
    assert "deck text" not in chosen.stdout  # only on request once an entity is chosen
    assert "deck text" in mecano("inspect", dynamic_file, "--joint", "guide", "--deck").stdout


def test_inspect_json_matches_the_file(mecano, dynamic_file) -> None:
    result = mecano("inspect", dynamic_file, "--json", "--node", "S", "--joint", "guide",
                    "--beam", "rod")
    assert result.exit_code == 0, result.stderr
    data = json.loads(result.stdout)
    with h5py.File(dynamic_file, "r") as f:
        assert data["status"] == f.attrs["status"] == "completed"
        assert data["deck"] == f.attrs["deck"]
        assert data["settings"] == json.loads(f.attrs["analysis"])
        assert data["steps"] == len(f["steps/time"]) == 11
        listed = {d["path"]: tuple(d["shape"]) for d in data["datasets"]}
        stored = {}
        f.visititems(lambda name, item: stored.__setitem__("/" + name, item.shape)
                     if isinstance(item, h5py.Dataset) else None)
        assert listed == stored
        s = node_index(f, "S")
        node = data["histories"]["node:S"]
        np.testing.assert_array_equal(node["time"], f["steps/time"][:])
        np.testing.assert_array_equal(np.c_[node["x"], node["y"], node["z"]],
                                      f["nodes/position"][:, s])
        np.testing.assert_array_equal(node["vx"], f["nodes/velocity"][:, s, 0])
        np.testing.assert_array_equal(data["histories"]["joint:guide"]["travel"],
                                      f["joints/guide/travel"][:])
        beam = data["histories"]["beam:rod"]
        np.testing.assert_array_equal(beam["M2"], f["elements/resultant"][:, :, 4].ravel())


def test_inspect_csv_columns(mecano, dynamic_file, static_file) -> None:
    result = mecano("inspect", dynamic_file, "--csv", "--joint", "crank_pin")
    assert result.exit_code == 0, result.stderr
    rows = list(csv.reader(io.StringIO(result.stdout)))
    assert rows[0] == ["time", "fx", "fy", "fz", "mx", "my", "mz", "angle"]
    table = np.array(rows[1:], dtype=float)
    with h5py.File(dynamic_file, "r") as f:
        np.testing.assert_array_equal(table[:, 0], f["steps/time"][:])
        np.testing.assert_array_equal(table[:, 1:7], f["joints/crank_pin/reaction"][:])
        np.testing.assert_array_equal(table[:, 7], f["joints/crank_pin/angle"][:])
    result = mecano("inspect", static_file, "--csv", "--node", "tip")
    rows = list(csv.reader(io.StringIO(result.stdout)))
    assert rows[0] == ["time", "x", "y", "z", "ux", "uy", "uz", "qw", "qx", "qy", "qz"]
    assert len(rows) == 1 + 7
    result = mecano("inspect", static_file, "--csv", "--beam", "bend")
    rows = list(csv.reader(io.StringIO(result.stdout)))
    assert rows[0][:9] == ["time", "element", "s", "N1", "N2", "N3", "M1", "M2", "M3"]
    assert len(rows) == 1 + 7 * 8  # one row per step and element
    both = mecano("inspect", static_file, "--csv", "--json")
    assert both.exit_code == 2 and "exclude" in both.stderr


@pytest.mark.parametrize(("option", "name", "hint"), [
    ("--node", "tipp", "tip"), ("--beam", "bnd", "bend"),
])
def test_inspect_unknown_entity(mecano, static_file, option, name, hint) -> None:
    for extra in ((), ("--json",), ("--csv",)):
        result = mecano("inspect", static_file, option, name, *extra)
        assert result.exit_code == 2
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1, result.stderr
        assert f"`{name}`; did you mean `{hint}`?" in lines[0]
        assert result.stdout == ""


def test_inspect_unknown_joint(mecano, dynamic_file) -> None:
    result = mecano("inspect", dynamic_file, "--joint", "gide")
    assert result.exit_code == 2
    assert "unknown joint `gide`; did you mean `guide`?" in result.stderr


# -- plot -------------------------------------------------------------------------------------


def test_plot_history_png(mecano, dynamic_file, tmp_path) -> None:
    out = tmp_path / "history.png"
    result = mecano("plot", dynamic_file, "node:S.x", "joint:crank_pin.angle", "energy",
                    "-o", out)
    assert result.exit_code == 0, result.stderr
    width, height = png_size(out)
    assert width >= 600 and height >= 600 and out.stat().st_size > 10_000


def test_plotted_data_equal_the_file(dynamic_file) -> None:
    figure = pictures.plot_histories(dynamic_file, ["node:S.x", "beam:rod.N1[0]",
                                                    "energy"])
    panels = figure.get_axes()
    assert len(panels) == 3
    with h5py.File(dynamic_file, "r") as f:
        time = f["steps/time"][:]
        (line,) = panels[0].get_lines()
        np.testing.assert_array_equal(line.get_xdata(), time)
        np.testing.assert_array_equal(line.get_ydata(),
                                      f["nodes/position"][:, node_index(f, "S"), 0])
        np.testing.assert_array_equal(panels[1].get_lines()[0].get_ydata(),
                                      f["elements/resultant"][:, 0, 0])
        energy = {line.get_label(): line.get_ydata() for line in panels[2].get_lines()}
        assert sorted(energy) == sorted(f"energy.{k}" for k in f["energy"])
        np.testing.assert_array_equal(energy["energy.kinetic"], f["energy/kinetic"][:])


def test_plot_shape_png(mecano, static_file, tmp_path) -> None:
    out = tmp_path / "shape.png"
    result = mecano("plot", static_file, "--shape", "--times", "0,0.5,1", "--view", "iso,xy",
                    "-o", out)
    assert result.exit_code == 0, result.stderr
    width, height = png_size(out)
    assert width >= 600 and height >= 400 and out.stat().st_size > 10_000
    grid = tmp_path / "grid.png"
    assert mecano("plot", static_file, "--shape", "--steps", "0,-1", "--view", "xz",
                  "--view", "yz", "--grid", "-o", grid).exit_code == 0
    png_size(grid)


def test_shape_lines_are_the_stored_positions(static_file) -> None:
    figure = pictures.plot_shape(static_file, times=[0.0, 0.55, 1.0], views=["xy"])
    (ax,) = figure.get_axes()
    with h5py.File(static_file, "r") as f:
        times = f["steps/time"][:]
        elements = f["model/elements/nodes"][:]
        chain = np.r_[elements[0, 0], elements[:, 1]]  # bend45: one beam, chained elements
        beam_lines = [line for line in ax.get_lines() if line.get_linestyle() == "-"]
        assert len(beam_lines) == 3
        for line, t in zip(beam_lines, (0.0, 0.55, 1.0), strict=True):
            k = int(np.argmin(np.abs(times - t)))  # the nearest stored step
            assert f"step {k})" in line.get_label()
            points = f["nodes/position"][k][chain]
            np.testing.assert_array_equal(line.get_xdata(), points[:, 0])
            np.testing.assert_array_equal(line.get_ydata(), points[:, 1])


def test_shape_draws_rigid_bodies_from_the_deck(dynamic_file) -> None:
    """The crank (a rigid body on node O with node A attached) is a line O-A."""
    figure = pictures.plot_shape(dynamic_file, steps=[-1], views=["xy"])
    (ax,) = figure.get_axes()
    with h5py.File(dynamic_file, "r") as f:
        position = f["nodes/position"][-1]
        o, a = position[node_index(f, "O")], position[node_index(f, "A")]
    segments = [np.c_[line.get_xdata(), line.get_ydata()] for line in ax.get_lines()
                if line.get_linewidth() > 2]  # the bodies' lines are the thick ones
    points = np.concatenate(segments)
    # the drawn end is x_O + R_O (A0 - O0), recomputed from the stored rotation: equal to the
    # stored position of the attached node A up to round-off (lengths here are ~0.15 m)
    assert np.nanmin(np.linalg.norm(points - a[:2], axis=1)) < 1e-12
    assert np.nanmin(np.linalg.norm(points - o[:2], axis=1)) == 0.0


@pytest.mark.parametrize(("suffix", "magic"), [(".svg", b"<?xml"), (".pdf", b"%PDF")])
def test_plot_formats(mecano, static_file, tmp_path, suffix, magic) -> None:
    out = tmp_path / f"tip{suffix}"
    assert mecano("plot", static_file, "node:tip", "-o", out).exit_code == 0
    assert out.read_bytes()[:len(magic)] == magic


@pytest.mark.parametrize(("args", "message"), [
    (("node:tipp.z",), "unknown node `tipp`; did you mean `tip`?"),
    (("node:tip.z", "-o", "x.gif"), "unknown format `.gif`"),
    ((), "nothing to plot"),
    (("--shape", "--steps", "99"), "step 99 is not stored"),
    (("--shape", "--view", "top"), "unknown view `top`"),
    (("energy", "--times", "1"), "go with --shape"),
])
def test_plot_errors(mecano, static_file, tmp_path, args, message) -> None:
    args = tuple(str(tmp_path / a) if a.endswith(".gif") else a for a in args)
    result = mecano("plot", static_file, *args)
    assert result.exit_code == 2, result.stdout
    assert message in result.stderr


def test_plot_without_matplotlib(mecano, static_file, tmp_path, monkeypatch) -> None:
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    result = mecano("plot", static_file, "node:tip.z", "-o", tmp_path / "x.png")
    assert result.exit_code == 2
    assert "needs matplotlib" in result.stderr and "mecano_py[plot]" in result.stderr


# -- export --xdmf ----------------------------------------------------------------------------


def _read_item(item: ET.Element, folder: Path) -> np.ndarray:
    """Evaluate an XDMF DataItem (XML, HDF, or HyperSlab of HDF) by hand, checking that the
    referenced dataset exists with the declared dimensions and number type."""
    dims = tuple(int(d) for d in item.get("Dimensions").split())
    if item.get("ItemType") == "HyperSlab":
        selection, source = list(item)
        start, stride, count = _read_item(selection, folder).reshape(3, -1)
        data = _read_item(source, folder)
        index = tuple(slice(a, a + s * c, s) for a, s, c in zip(start, stride, count,
                                                                 strict=True))
        picked = data[index]
        assert picked.size == int(np.prod(dims))
        return picked.reshape(dims)
    if item.get("Format") == "XML":
        number = int if item.get("NumberType") in ("Int", "UInt") else float
        return np.array(item.text.split(), dtype=number).reshape(dims)
    assert item.get("Format") == "HDF"
    file_name, path = item.text.strip().split(":")
    with h5py.File(folder / file_name, "r") as f:
        assert path in f, f"{file_name}:{path} does not exist"
        dataset = f[path]
        assert dataset.shape == dims, (path, dataset.shape, dims)
        kind = {"Float": "f", "Int": "i", "UInt": "u"}[item.get("NumberType")]
        assert dataset.dtype.kind == kind and dataset.dtype.itemsize == int(item.get("Precision"))
        return dataset[()]


def test_export_xdmf_references_the_datasets(mecano, dynamic_file) -> None:
    result = mecano("export", dynamic_file, "--xdmf", "--every", "3")
    assert result.exit_code == 0, result.stderr
    xdmf = dynamic_file.with_suffix(".xdmf")
    root = ET.parse(xdmf).getroot()  # well-formed XML
    assert root.tag == "Xdmf" and root.get("Version") == "3.0"
    (collection,) = root.find("Domain")
    assert collection.get("CollectionType") == "Temporal"
    grids = list(collection)
    folder = xdmf.parent
    with h5py.File(dynamic_file, "r") as f:
        steps = [0, 3, 6, 9, 10]  # every 3rd and the last
        assert len(grids) == len(steps)
        x0 = f["model/nodes/x0"][:]
        for grid, step in zip(grids, steps, strict=True):
            assert float(grid.find("Time").get("Value")) == f["steps/time"][step]
            topology = grid.find("Topology")
            assert topology.get("TopologyType") == "Polyline"
            np.testing.assert_array_equal(_read_item(topology[0], folder),
                                          f["model/elements/nodes"][:])
            position = _read_item(grid.find("Geometry")[0], folder)
            np.testing.assert_array_equal(position, f["nodes/position"][step])
            attributes = {a.get("Name"): (a.get("Center"), _read_item(a[0], folder))
                          for a in grid.findall("Attribute")}
            center, displacement = attributes["displacement"]
            assert center == "Node"
            np.testing.assert_array_equal(displacement, f["nodes/position"][step] - x0)
            np.testing.assert_array_equal(attributes["velocity"][1], f["nodes/velocity"][step])
            axes = rotation_axes(f["nodes/rotation"][step])
            for k in range(3):
                np.testing.assert_allclose(attributes[f"frame_e{k + 1}"][1], axes[:, k],
                                           atol=1e-15)
            for c, name in enumerate(("N1", "N2", "N3", "M1", "M2", "M3")):
                center, values = attributes[name]
                assert center == "Cell"
                np.testing.assert_array_equal(values, f["elements/resultant"][step, :, c])
            assert "Gamma1" not in attributes  # strains only with --strains


def test_rotation_axes_are_the_documented_matrix() -> None:
    """Against the matrix of docs/output.md and a rotation about z by 90 degrees."""
    rng = np.random.default_rng(3)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    matrix = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                       [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                       [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(rotation_axes(q), matrix.T, atol=1e-15)  # rows = columns of R
    quarter = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    np.testing.assert_allclose(rotation_axes(quarter), [[0, 1, 0], [-1, 0, 0], [0, 0, 1]],
                               atol=1e-15)


def test_export_static_file_and_errors(mecano, static_file, tmp_path) -> None:
    out = tmp_path / "views" / "bend.xdmf"
    out.parent.mkdir()
    done = export_xdmf(static_file, out, strains=True)
    assert done.derived == out.with_name("bend.xdmf.h5") and done.steps == list(range(7))
    root = ET.parse(out).getroot()
    names = {a.get("Name") for a in root.iter("Attribute")}
    assert {"Gamma1", "Kappa3", "displacement", "frame_e1"} <= names
    assert "velocity" not in names  # static: no velocities stored
    # the HDF5 references are relative to the XDMF file's folder
    item = next(root.iter("Geometry"))[0][1]
    assert item.text.startswith("../")
    np.testing.assert_array_equal(_read_item(next(root.iter("Geometry"))[0], out.parent),
                                  h5py.File(static_file, "r")["nodes/position"][0])
    bad = mecano("export", static_file, "--xdmf", "-o", tmp_path / "x.vtk")
    assert bad.exit_code == 2 and "must end in .xdmf" in bad.stderr
    assert mecano("export", tmp_path / "none.h5", "--xdmf").exit_code == 2


def test_xdmf_opens_in_vtk(dynamic_file, tmp_path) -> None:
    """VTK's XDMF reader (the one behind ParaView's "Xdmf Reader"), when installed."""
    reader_module = pytest.importorskip("vtkmodules.vtkIOXdmf2")
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline

    done = export_xdmf(dynamic_file, tmp_path / "sc.xdmf")
    reader = reader_module.vtkXdmfReader()
    reader.SetFileName(str(done.xdmf))
    reader.UpdateInformation()
    times = reader.GetOutputInformation(0).Get(vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    with h5py.File(dynamic_file, "r") as f:
        np.testing.assert_array_equal(times, f["steps/time"][:])
        reader.UpdateTimeStep(times[7])
        grid = reader.GetOutputDataObject(0)
        assert grid.GetNumberOfCells() == len(f["model/elements/nodes"])
        np.testing.assert_array_equal(vtk_to_numpy(grid.GetPoints().GetData()),
                                      f["nodes/position"][7])
        np.testing.assert_array_equal(vtk_to_numpy(grid.GetCellData().GetArray("M2")),
                                      f["elements/resultant"][7, :, 4])
