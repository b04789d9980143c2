"""XDMF 3 sidecar of a result file, so that ParaView (or VisIt) opens and animates a run.

``export_xdmf("run.h5")`` writes two files beside the result:

- ``run.xdmf``: the XML description: one temporal collection, one grid per stored step
  with the node positions of that step (a HyperSlab into ``run.h5:/nodes/position``), the
  beams as 2-node Polyline cells (``run.h5:/model/elements/nodes``), nodal and cell
  attributes, all referenced in place, nothing copied;
- ``run.xdmf.h5``: the few derived arrays the XML cannot express: the displacement and the
  node frames (rotated axes) of every exported step.

The result file itself is only read. Layout and attribute names: docs/output.md, "ParaView".
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from mecano_py.errors import OptionError
from mecano_py.output.files import replaced_atomically
from mecano_py.output.hdf5 import PathLike, Result, open_result

DERIVED_SUFFIX = ".xdmf.h5"
XDMF_SUFFIX = ".xdmf"
#: cell attributes from /elements/resultant and /elements/strain, by column
RESULTANT_NAMES = ("N1", "N2", "N3", "M1", "M2", "M3")
STRAIN_NAMES = ("Gamma1", "Gamma2", "Gamma3", "Kappa1", "Kappa2", "Kappa3")
#: nodal vectors read in place from the result (global frame), when stored
NODE_VECTORS = (("velocity", "nodes/velocity"), ("angular_velocity", "nodes/angular_velocity"))


@dataclass(frozen=True)
class XdmfExport:
    """What :func:`export_xdmf` wrote: the two files, the steps exported (indices of the
    result's stored steps) and the grid sizes."""

    xdmf: Path
    derived: Path
    steps: list[int]
    nodes: int
    cells: int


def rotation_axes(q: np.ndarray) -> np.ndarray:
    """Columns of R(q) for quaternions ``q`` (..., 4) = (w, x, y, z), body to global: the
    node's body axes e1, e2, e3 in the global frame, shape (..., 3, 3) with ``[..., k, :]``
    the axis e_{k+1} (normalised quaternions assumed, as stored)."""
    w, x, y, z = (q[..., i] for i in range(4))
    e1 = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], -1)
    e2 = np.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], -1)
    e3 = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], -1)
    return np.stack([e1, e2, e3], axis=-2)


def _number_type(dtype: np.dtype) -> tuple[str, str]:
    if dtype.kind in "iu":
        return ("UInt" if dtype.kind == "u" else "Int"), str(dtype.itemsize)
    if dtype.kind == "f":
        return "Float", str(dtype.itemsize)
    if dtype.kind == "b":
        return "UChar", "1"
    raise OptionError(f"cannot describe dtype {dtype} in XDMF")


def _dims(shape: tuple[int, ...]) -> str:
    return " ".join(str(int(d)) for d in shape)


def _hdf_item(parent: ET.Element, file: str, path: str, shape: tuple[int, ...],
              dtype: np.dtype) -> ET.Element:
    number, precision = _number_type(np.dtype(dtype))
    item = ET.SubElement(parent, "DataItem", Dimensions=_dims(shape), NumberType=number,
                         Precision=precision, Format="HDF")
    item.text = f"{file}:/{path.strip('/')}"
    return item


def _slab(parent: ET.Element, file: str, path: str, shape: tuple[int, ...], dtype: np.dtype,
          start: tuple[int, ...], count: tuple[int, ...]) -> ET.Element:
    """A HyperSlab DataItem: ``count`` values from ``start`` (stride 1) of ``file:path``.
    Its Dimensions drop the step axis and, for one component of a (s, m, 6) dataset, the
    component axis: (n, 3) for a vector per node, (m,) for a scalar per cell."""
    result_dims = tuple(count[1:])
    if len(result_dims) == 2 and result_dims[1] == 1:
        result_dims = result_dims[:1]
    slab = ET.SubElement(parent, "DataItem", ItemType="HyperSlab", Dimensions=_dims(result_dims),
                         Type="HyperSlab")
    selection = ET.SubElement(slab, "DataItem", Dimensions=f"3 {len(shape)}", NumberType="Int",
                              Format="XML")
    selection.text = "  ".join([_dims(start), _dims((1,) * len(shape)), _dims(count)])
    _hdf_item(slab, file, path, shape, dtype)
    return slab


def _attribute(grid: ET.Element, name: str, kind: str, center: str) -> ET.Element:
    return ET.SubElement(grid, "Attribute", Name=name, AttributeType=kind, Center=center)


def _steps_to_export(result: Result, every: int) -> list[int]:
    count = result.steps
    if every < 1:
        raise OptionError(f"--every must be at least 1, got {every}")
    steps = list(range(0, count, every))
    if count and steps[-1] != count - 1:
        steps.append(count - 1)
    return steps


def _write_derived(result: Result, path: Path, steps: list[int]) -> None:
    """``/displacement``, ``/frame/e1``, ``/frame/e2``, ``/frame/e3``, each (k, n, 3) over the
    k exported steps, global frame; written whole or not at all."""
    x0 = np.asarray(result["model/nodes/x0"], dtype=float)
    n = x0.shape[0]
    with replaced_atomically(path) as tmp, h5py.File(tmp, "w") as out:
        out.attrs["program"] = "mecano_py"
        out.attrs["source"] = os.path.basename(result.path)
        out.attrs["steps"] = np.asarray(steps, dtype=np.int64)
        shape = (len(steps), n, 3)
        displacement = out.create_dataset("displacement", shape=shape, dtype="f8")
        frames = [out.create_dataset(f"frame/e{k + 1}", shape=shape, dtype="f8")
                  for k in range(3)]
        position = result._dataset("nodes/position")
        rotation = result._dataset("nodes/rotation") if "nodes/rotation" in result else None
        block = 256  # steps per read: bounded memory for long runs
        for lo in range(0, len(steps), block):
            chunk = steps[lo:lo + block]
            displacement[lo:lo + len(chunk)] = position[chunk] - x0
            if rotation is not None:
                axes = rotation_axes(rotation[chunk])
                for k in range(3):
                    frames[k][lo:lo + len(chunk)] = axes[..., k, :]
            else:
                for k in range(3):
                    frames[k][lo:lo + len(chunk)] = np.eye(3)[k]


def export_xdmf(result_path: PathLike, output: PathLike | None = None, *, every: int = 1,
                strains: bool = False) -> XdmfExport:
    """Write the XDMF sidecar of ``result_path`` (default ``<result>.xdmf`` beside it) and the
    derived-array file ``<xdmf stem>.xdmf.h5``; every ``every``-th stored step and the last.
    Cell attributes: the six resultants, and with ``strains`` the six strains too."""
    source = Path(result_path)
    xdmf = Path(output) if output is not None else source.with_suffix(XDMF_SUFFIX)
    if xdmf.suffix.lower() != XDMF_SUFFIX:
        raise OptionError(f"XDMF file {xdmf}: the name must end in {XDMF_SUFFIX}")
    derived = xdmf.with_name(xdmf.stem + DERIVED_SUFFIX)
    if xdmf.resolve() == source.resolve() or derived.resolve() == source.resolve():
        raise OptionError(f"XDMF file {xdmf} would overwrite the result file {source}")
    if not xdmf.parent.is_dir():
        raise OptionError(f"XDMF file {xdmf}: folder {xdmf.parent} does not exist")
    with open_result(source) as result:
        steps = _steps_to_export(result, every)
        if not steps:
            raise OptionError(f"{source}: no steps stored, nothing to export")
        for needed in ("model/nodes/x0", "nodes/position"):
            if needed not in result:
                raise OptionError(f"{source}: no /{needed}, cannot describe the geometry")
        _write_derived(result, derived, steps)
        root, cells = _document(result, source, xdmf, derived, steps, strains)
        n = len(result.node_names) or int(result._dataset("model/nodes/x0").shape[0])
    ET.indent(root, space=" ")
    with replaced_atomically(xdmf) as tmp, open(tmp, "wb") as handle:
        handle.write(b'<?xml version="1.0" encoding="utf-8"?>\n')
        handle.write(b'<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n')
        ET.ElementTree(root).write(handle, encoding="utf-8", xml_declaration=False)
        handle.write(b"\n")
    return XdmfExport(xdmf=xdmf, derived=derived, steps=steps, nodes=n, cells=cells)


def _relative(target: Path, xdmf: Path) -> str:
    """``target`` as XDMF wants it: relative to the folder of the XDMF file."""
    return os.path.relpath(target.resolve(), xdmf.resolve().parent).replace(os.sep, "/")


def _document(result: Result, source: Path, xdmf: Path, derived: Path, steps: list[int],
              strains: bool) -> tuple[ET.Element, int]:
    h5 = _relative(source, xdmf)
    side = _relative(derived, xdmf)
    positions = result._dataset("nodes/position")
    s, n = int(positions.shape[0]), int(positions.shape[1])
    times = result.times
    has_elements = "model/elements/nodes" in result
    connectivity = result._dataset("model/elements/nodes") if has_elements else None
    m = int(connectivity.shape[0]) if connectivity is not None else 0
    cell_fields = [(names, f"elements/{what}") for names, what in
                   ((RESULTANT_NAMES, "resultant"), (STRAIN_NAMES, "strain"))
                   if f"elements/{what}" in result and m and (strains or what != "strain")]
    node_vectors = [(name, path) for name, path in NODE_VECTORS if path in result]
    k_steps = len(steps)

    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    collection = ET.SubElement(domain, "Grid", Name=result.title or source.stem,
                               GridType="Collection", CollectionType="Temporal")
    for k, step in enumerate(steps):
        grid = ET.SubElement(collection, "Grid", Name=f"step {step}", GridType="Uniform")
        ET.SubElement(grid, "Time", Value=repr(float(times[step])))
        if m:
            topology = ET.SubElement(grid, "Topology", TopologyType="Polyline",
                                     NodesPerElement="2", NumberOfElements=str(m))
            _hdf_item(topology, h5, "model/elements/nodes", (m, 2), connectivity.dtype)
        else:  # no beams: the nodes as points
            topology = ET.SubElement(grid, "Topology", TopologyType="Polyvertex",
                                     NodesPerElement="1", NumberOfElements=str(n))
            item = ET.SubElement(topology, "DataItem", Dimensions=str(n), NumberType="Int",
                                 Precision="8", Format="XML")
            item.text = " ".join(str(i) for i in range(n))
        geometry = ET.SubElement(grid, "Geometry", GeometryType="XYZ")
        _slab(geometry, h5, "nodes/position", (s, n, 3), positions.dtype, (step, 0, 0),
              (1, n, 3))
        attribute = _attribute(grid, "displacement", "Vector", "Node")
        _slab(attribute, side, "displacement", (k_steps, n, 3), np.dtype("f8"), (k, 0, 0),
              (1, n, 3))
        for axis in ("e1", "e2", "e3"):
            attribute = _attribute(grid, f"frame_{axis}", "Vector", "Node")
            _slab(attribute, side, f"frame/{axis}", (k_steps, n, 3), np.dtype("f8"),
                  (k, 0, 0), (1, n, 3))
        for name, path in node_vectors:
            dataset = result._dataset(path)
            attribute = _attribute(grid, name, "Vector", "Node")
            _slab(attribute, h5, path, tuple(dataset.shape), dataset.dtype, (step, 0, 0),
                  (1, n, 3))
        for names, path in cell_fields:
            dataset = result._dataset(path)
            for c, name in enumerate(names):
                attribute = _attribute(grid, name, "Scalar", "Cell")
                _slab(attribute, h5, path, tuple(dataset.shape), dataset.dtype, (step, 0, c),
                      (1, m, 1))
    return root, m if m else n
