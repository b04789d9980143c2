"""`mecano run` with `analysis: {global_error: true}`: the closing line with the estimate,
and the clear error of a key that cannot apply."""

from __future__ import annotations

import re
from pathlib import Path

import h5py

ROOT = Path(__file__).resolve().parents[2]


def test_run_prints_the_estimated_global_error(mecano, tmp_path):
    text = (ROOT / "inputs" / "spin_up.yaml").read_text()
    text = re.sub(r"end: 30\n", "end: 0.2\n", text).replace("step: 0.01\n", "step: 0.02\n")
    deck = tmp_path / "spin.yaml"
    deck.write_text(text.replace("rho_inf: 0.9}", "rho_inf: 0.9}\n  global_error: true"),
                    encoding="utf-8")
    out = tmp_path / "spin.h5"
    result = mecano("run", deck, "-o", out)
    assert result.exit_code == 0, result.stderr
    last = result.stdout.splitlines()[-1]
    with h5py.File(out) as f:
        values = f["steps/global_error"][:]
    assert last.startswith(f"estimated global error: {values[-1]:.3g} at the end, "
                           f"{values.max():.3g} at most"), last
    # `mecano inspect` says it too, and the node's table carries the estimated error
    shown = mecano("inspect", out, "--node", "tip")
    assert shown.exit_code == 0, shown.stderr
    assert f"estimate: global error {values[-1]:.3g} at the end" in shown.stdout
    with h5py.File(out) as f:
        tip = list(f["model/nodes/name"].asstr()[:]).index("tip")
        error = f["nodes/position_error"][-1, tip]
    assert f"estimated position error: ({error[0]:g}, {error[1]:g}, {error[2]:g})" in \
        shown.stdout
    header = [line for line in shown.stdout.splitlines() if " ex " in f" {line} "]
    assert header and "ey" in header[0] and "ez" in header[0]


def test_global_error_in_a_static_deck_is_a_clear_error(mecano, tmp_path):
    deck = tmp_path / "static.yaml"
    deck.write_text("mecano: 1\nnodes: {a: [0, 0, 0]}\n"
                    "analysis: {type: static, global_error: true}\n", encoding="utf-8")
    result = mecano("run", deck, "-o", tmp_path / "static.h5")
    assert result.exit_code == 2
    assert "static.yaml" in result.stderr and "global_error" in result.stderr
    assert "only for dynamic" in result.stderr
    assert not (tmp_path / "static.h5").exists()


def test_run_prints_the_estimate_of_an_error_controlled_run(mecano, tmp_path):
    """`accuracy` with `start: jerk` carries the estimate too; the guessed start is refused
    (exit 2, the deck named, no file)."""
    text = (ROOT / "inputs" / "heavy_top_joint.yaml").read_text().replace("end: 1.0",
                                                                          "end: 0.05")
    deck = tmp_path / "top.yaml"
    deck.write_text(text.replace("rho_inf: 0.9}", "rho_inf: 0.9}\n  global_error: true\n"
                                 "  accuracy: {rtol: 1.0e-3, start: jerk}"), encoding="utf-8")
    out = tmp_path / "top.h5"
    result = mecano("run", deck, "-o", out)
    assert result.exit_code == 0, result.stderr
    with h5py.File(out) as f:
        values = f["steps/global_error"][:]
        assert "steps/error_estimate" in f and values[-1] > 0
    estimate, advice = result.stdout.splitlines()[-2:]
    assert estimate.startswith(f"estimated global error: {values[-1]:.3g} at the end")
    from mecano_py.solvers.adaptive import rtol_for_global_error

    again = rtol_for_global_error(1e-3, values.max())
    assert advice.startswith("to reach a global error of 0.001 (this run's rtol; the largest "
                             f"estimate is {values.max() / 1e-3:.3g} x that), set "
                             f"analysis.accuracy.rtol = {again:.3g}"), advice
    # the line's key works as written with --set, and the rerun lands near 1e-3
    rerun = mecano("run", deck, "-o", tmp_path / "again.h5", "--set",
                   f"analysis.accuracy.rtol={again:.3g}")
    assert rerun.exit_code == 0, rerun.stderr
    with h5py.File(tmp_path / "again.h5") as f:
        assert 0.8e-3 <= f["steps/global_error"][:].max() <= 1.2e-3   # measured 0.97e-3
    deck.write_text(deck.read_text().replace("start: jerk", "start: guess"), encoding="utf-8")
    refused = mecano("run", deck, "-o", tmp_path / "guess.h5")
    assert refused.exit_code == 2
    assert "top.yaml" in refused.stderr and "start: jerk" in refused.stderr
    assert not (tmp_path / "guess.h5").exists()


def _pivot_top(tmp_path: Path, accuracy: str) -> Path:
    text = (ROOT / "inputs" / "heavy_top.yaml").read_text()
    text = text.replace("end: 5.0", "end: 0.05").replace("step: 0.05", "step: 0.001").replace(
        "integrator: {scheme: damped-newmark, alpha: 0.05}",
        "integrator: {scheme: generalized-alpha, rho_inf: 0.9}\n  accuracy: " + accuracy)
    deck = tmp_path / "pivot.yaml"
    deck.write_text(text, encoding="utf-8")
    return deck


def f_steps(path: Path):
    with h5py.File(path) as f:
        return f["steps/time"][:]


def test_run_with_a_global_error_target_says_what_each_pass_did(mecano, tmp_path):
    """`accuracy: {target: global}`: a line when the second pass starts, one closing line
    with both passes (the rtols and steps those of the file's `accuracy_passes`), and the
    same in `mecano inspect`; the key also works through --set."""
    import json

    deck = _pivot_top(tmp_path, "{rtol: 1.0e-3}")
    out = tmp_path / "pivot.h5"
    result = mecano("run", deck, "-o", out, "--set", "analysis.accuracy.target=global")
    assert result.exit_code == 0, result.stderr
    with h5py.File(out) as f:
        passes = json.loads(f.attrs["accuracy_passes"])
        largest = f["steps/global_error"][:].max()
    first = passes["earlier"][0]
    lines = result.stdout.splitlines()
    starts = [line for line in lines if line.startswith("pass ")]
    steps = len(f_steps(out)) - 1
    assert starts[0] == ("pass 1: rtol 0.001, with the global error estimate (a second pass "
                         "follows if its largest value exceeds the target 0.001)"), lines
    assert starts[1] == (f"pass 2: rtol {passes['rtol']:.3g} (the first pass's largest global "
                         f"error estimate is {first['largest_estimate'] / 1e-3:.3g} x the "
                         f"target 0.001; it took {first['accepted']} steps at an rtol "
                         f"{1e-3 / passes['rtol']:.3g} x looser)"), lines
    assert len(starts) == 2
    assert lines[-1] == (f"global error target 0.001: pass 1 at rtol 0.001, "
                         f"{first['accepted']} steps, largest estimate "
                         f"{first['largest_estimate'] / 1e-3:.3g} x the target; pass 2 at rtol "
                         f"{passes['rtol']:.3g}, {steps} steps, "
                         f"{largest / 1e-3:.3g} x"), lines[-1]
    shown = mecano("inspect", out)
    assert shown.exit_code == 0, shown.stderr
    assert (f"passes:   global error target 0.001: pass 2 at rtol {passes['rtol']:.3g}, largest "
            f"estimate {largest / 1e-3:.3g} x the target (pass 1 at rtol 0.001: "
            f"{first['accepted']} steps, largest estimate "
            f"{first['largest_estimate'] / 1e-3:.3g} x)") in shown.stdout, shown.stdout
    as_json = json.loads(mecano("inspect", out, "--json").stdout)
    assert as_json["accuracy_passes"] == passes
    # a restart goes on at the second pass's rtol and says so (no rtol advice: rtol is the
    # target here)
    again = mecano("run", deck, "-o", tmp_path / "again.h5", "--set",
                   "analysis.accuracy.target=global", "--restart", out, "--from-step", "10")
    assert again.exit_code == 0, again.stderr
    tail = again.stdout.splitlines()[-1]
    assert tail.startswith(f"global error target 0.001: pass 2 continued at rtol "
                           f"{passes['rtol']:.3g}, "), tail
    assert "to reach a global error" not in again.stdout


def test_a_second_pass_that_stops_exits_1_naming_both_files(mecano, tmp_path):
    deck = _pivot_top(tmp_path, "{rtol: 1.0e-3, target: global, min_step: 1.0e-3}")
    out = tmp_path / "pivot.h5"
    result = mecano("run", deck, "-o", out)
    assert result.exit_code == 1
    kept = tmp_path / "pivot.second-pass.h5"
    assert "diverged: second pass (rtol" in result.stderr and "below min_step" in result.stderr
    assert f"{out} holds the completed first pass" in result.stderr
    assert f"steps stored in {kept}" in result.stderr
    with h5py.File(out) as f:
        assert f.attrs["status"] == "diverged"
    shown = mecano("inspect", out)
    assert f"; pass 2 diverged: its steps are in {kept}" in shown.stdout
