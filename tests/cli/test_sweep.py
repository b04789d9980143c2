"""`mecano sweep`: the product (or a table) of overrides, one file per case, local or on dask.

A small dynamic cantilever (2 to 4 elements, 2 to 4 time steps) keeps each case well under a
second. The local pool and a dask LocalCluster run the same code on the same inputs in
separate processes, so their files must agree bit for bit (no tolerance).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from mecano_py.batch import case_names, read_table, sweep_cases, sweep_sets
from mecano_py.errors import OptionError

DECK = """\
mecano: 1
title: small dynamic cantilever
materials: {steel: {E: 1.0e4, nu: 0.3, density: 1.0}}
sections: {sq: {material: steel, rectangle: {width: 0.1, height: 0.1}}}
nodes: {root: [0, 0, 0], tip: [1, 0, 0]}
beams:
  arm: {section: sq, from: root, to: tip, elements: 2, orientation: [0, 0, 1]}
supports: {root: clamp}
loads: [{node: tip, force: [0, 0, 1.0e-3]}]
analysis: {type: dynamic, end: 0.2, step: 0.05}
"""
ELEMENTS = ["2", "3", "4"]
STEPS = ["0.05", "0.1"]


@pytest.fixture
def deck(tmp_path: Path) -> Path:
    path = tmp_path / "deck.yaml"
    path.write_text(DECK)
    return path


def sweep_args(deck: Path, out: Path) -> list[str]:
    return ["sweep", str(deck), "--set", f"beams.arm.elements={','.join(ELEMENTS)}",
            "--set", f"analysis.step={','.join(STEPS)}", "--output-dir", str(out),
            "--index", str(out / "index"), "--quantity", "node:tip.position"]


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def datasets(path: Path) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, item: out.__setitem__(name, item[()])
                     if isinstance(item, h5py.Dataset) else None)
    return out


def test_sweep_3x2_files_match_their_overrides(mecano, deck: Path, tmp_path: Path) -> None:
    out = tmp_path / "local"
    r = mecano(*sweep_args(deck, out), "-j", "2")
    assert r.exit_code == 0, r.stderr
    files = sorted(p.name for p in out.glob("deck__*.h5"))
    assert files == sorted(f"deck__elements={e}__step={s}.h5" for e in ELEMENTS for s in STEPS)
    rows = read_rows(out / "index.csv")
    assert len(rows) == 6 and {row["status"] for row in rows} == {"completed"}
    for row in rows:
        e, s = row["set:beams.arm.elements"], row["set:analysis.step"]
        assert json.loads(row["overrides"]) == {"beams.arm.elements": e, "analysis.step": s}
        assert Path(row["output"]).name == f"deck__elements={e}__step={s}.h5"
        with h5py.File(row["output"], "r") as f:
            assert f.attrs["status"] == "completed"
            assert json.loads(f.attrs["overrides"]) == {"beams.arm.elements": e,
                                                        "analysis.step": s}
            analysis = json.loads(f.attrs["analysis"])
            assert analysis["step"] == float(s) and analysis["steps"] == round(0.2 / float(s))
            assert list(f["model/beams/element_count"][()]) == [int(e)]
            assert len(f["steps/time"]) == round(0.2 / float(s)) + 1
            names = list(f["model/nodes/name"].asstr()[()])
            tip = f["nodes/position"][-1, names.index("tip")]
        assert [float(row[f"node:tip.position[{i}]"]) for i in range(3)] == list(tip)
        assert float(row["final_time"]) == pytest.approx(0.2, rel=1e-12)
    assert deck.read_text() == DECK                    # the deck is never modified


@pytest.mark.slow      # ~15 s: starting a LocalCluster of 2 processes is most of it
def test_sweep_on_a_dask_local_cluster_gives_identical_results(mecano, deck: Path,
                                                               tmp_path: Path) -> None:
    distributed = pytest.importorskip("dask.distributed")
    local = tmp_path / "local"
    r = mecano(*sweep_args(deck, local), "-j", "2")
    assert r.exit_code == 0, r.stderr
    remote = tmp_path / "dask"
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        r = mecano(*sweep_args(deck, remote), "--scheduler", cluster.scheduler_address)
        assert r.exit_code == 0, r.stderr
        assert "dask cluster" in r.stdout
        # the same through a scheduler file
        sfile = tmp_path / "scheduler.json"
        sfile.write_text(json.dumps({"address": cluster.scheduler_address}))
        one = tmp_path / "one"
        r = mecano("sweep", deck, "--set", "beams.arm.elements=3", "--output-dir", one,
                   "--index", one / "index", "--scheduler-file", sfile)
        assert r.exit_code == 0, r.stderr
    names = sorted(p.name for p in local.glob("deck__*.h5"))
    assert names == sorted(p.name for p in remote.glob("deck__*.h5")) and len(names) == 6
    for name in names:
        a, b = datasets(local / name), datasets(remote / name)
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name}: {key}")
    rows_a, rows_b = read_rows(local / "index.csv"), read_rows(remote / "index.csv")
    for ra, rb in zip(rows_a, rows_b, strict=True):
        for key in ra:
            if key not in ("output", "wall_time"):
                assert ra[key] == rb[key], key
    assert np.array_equal(datasets(one / "deck__elements=3.h5")["nodes/position"],
                          datasets(local / "deck__elements=3__step=0.05.h5")["nodes/position"])


def test_sweep_validates_every_override_first(mecano, deck: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    r = mecano("sweep", deck, "--set", "beams.arm.elements=2,3", "--set",
               "analysis.step=0.05,0.03", "--output-dir", out, "--index", tmp_path / "i")
    assert r.exit_code == 2
    assert "--set analysis.step=0.03: the step 0.03 does not divide `end: 0.2`" in r.stderr
    r = mecano("sweep", deck, "--set", "beams.arm.elemnts=2,3", "--output-dir", out)
    assert r.exit_code == 2 and "unknown key `elemnts`" in r.stderr
    assert not out.exists() and not list(tmp_path.glob("i.*"))      # nothing written
    r = mecano("sweep", deck, "--output-dir", out)
    assert r.exit_code == 2 and "nothing to sweep" in r.stderr


def test_sweep_values_with_commas_and_a_table(mecano, deck: Path, tmp_path: Path) -> None:
    table = tmp_path / "sweep.csv"
    table.write_text('beams.arm.orientation,analysis.step\n"[0,1,0]",0.1\n"[0, 0, 1]",0.2\n')
    r = mecano("sweep", deck, "--table", table, "--set", "beams.arm.elements=2",
               "--output-dir", tmp_path / "t", "--index", tmp_path / "t" / "index")
    assert r.exit_code == 0, r.stderr
    rows = read_rows(tmp_path / "t" / "index.csv")
    assert [(row["set:beams.arm.orientation"], row["set:analysis.step"]) for row in rows] == \
        [("[0,1,0]", "0.1"), ("[0, 0, 1]", "0.2")]
    assert sorted(p.name for p in (tmp_path / "t").glob("*.h5")) == [
        "deck__orientation=0_0_1__step=0.2.h5", "deck__orientation=0_1_0__step=0.1.h5",
        "index.h5"]
    with h5py.File(tmp_path / "t" / "deck__orientation=0_0_1__step=0.2.h5", "r") as f:
        assert len(f["steps/time"]) == 2


def test_sweep_sets_and_names() -> None:
    sets = sweep_sets(["beams.arm.orientation=[0,0,1],[0,1,0]", "analysis.step=0.1"])
    assert sets == {"beams.arm.orientation": ["[0,0,1]", "[0,1,0]"], "analysis.step": ["0.1"]}
    with pytest.raises(OptionError):
        sweep_sets(["a=1", "a=2"])
    combos = [{"beams.a.elements": "8", "beams.b.elements": "4", "x": "1"},
              {"beams.a.elements": "16", "beams.b.elements": "4", "x": "1"}]
    # keys sharing their last part are shown in full; keys that do not vary are left out
    assert case_names("d", combos) == ["d__beams.a.elements=8", "d__beams.a.elements=16"]
    assert case_names("d", [{"k": "a b"}, {"k": "a/b"}]) == ["d__k=a_b", "d__k=a_b__2"]


def test_sweep_cases_product_and_table(tmp_path: Path) -> None:
    deck = tmp_path / "deck.yaml"
    deck.write_text(DECK)
    cases = sweep_cases(deck, {"beams.arm.elements": ["2", "4"], "analysis.step": ["0.1"]},
                        table=[{"analysis.end": "0.2"}, {"analysis.end": "0.4"}])
    assert [c.settings for c in cases] == [
        {"analysis.end": e, "beams.arm.elements": n, "analysis.step": "0.1"}
        for e in ("0.2", "0.4") for n in ("2", "4")]
    assert all(Path(c.output).parent == tmp_path for c in cases)   # beside the deck
    with pytest.raises(OptionError, match="also a column"):
        sweep_cases(deck, {"analysis.end": ["1"]}, table=[{"analysis.end": "0.2"}])
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1\n")
    with pytest.raises(OptionError, match="row 2"):
        read_table(bad)
