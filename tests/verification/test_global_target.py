"""`accuracy: {rtol, target: global}` (mecano_py/two_pass.py): rtol bounds the run's global
error. A first pass carries the global error estimate; where its largest value exceeds rtol
a second pass runs at the rtol it advises. Checked against the true error (a fine fixed-step
run, interpolated), and for what the files say, a restart, and a second pass that stops."""

from __future__ import annotations

import json
import re
from pathlib import Path

import h5py
import numpy as np
import pytest

from mecano_py import api
from mecano_py.errors import DeckError

ROOT = Path(__file__).resolve().parents[2]
GA = "{scheme: generalized-alpha, rho_inf: 0.9}"

from test_global_error import controlled_errors, run  # noqa: E402


def top_text(name: str, accuracy: str | None, step: float = 0.001, end: float = 0.05) -> str:
    """inputs/NAME.yaml (a heavy top) to ``end`` under generalized-alpha 0.9, with fixed
    ``step`` or, given ``accuracy`` (YAML mapping text), error-controlled steps."""
    text = (ROOT / "inputs" / f"{name}.yaml").read_text()
    text = re.sub(r"\n  end: [0-9.]+\n", f"\n  end: {end}\n", text, count=1)
    text = re.sub(r"\n  step: [0-9.]+\n", f"\n  step: {step}\n", text, count=1)
    extra = "" if accuracy is None else f"\n  accuracy: {accuracy}"
    return re.sub(r"\n  integrator: .*\n", f"\n  integrator: {GA}{extra}\n", text, count=1)


def passes_attr(path: Path) -> dict:
    with h5py.File(path) as f:
        return json.loads(f.attrs["accuracy_passes"])


@pytest.fixture(scope="module")
def pivot_reference(tmp_path_factory):
    """The pivot top to t = 0.05 with h = 5e-5 (its error ~ (5e-5 / 2.3e-4)^2 = 5 % of the
    1e-4 target's run at most, 0.5 % of the 1e-3 one's)."""
    fine = tmp_path_factory.mktemp("reference") / "fine.h5"
    assert run(top_text("heavy_top", None, step=5e-5), fine).ok
    return fine


@pytest.mark.parametrize("rtol", [1e-3, 1e-4])
def test_global_target_bounds_the_true_error_of_the_pivot_top(tmp_path, pivot_reference,
                                                              rtol):
    """The pivot top (its first pass's largest true error 4.0 and 4.6 x rtol) gets a second
    pass at the advised rtol, aimed at 0.9 rtol: measured largest true error 0.93 and
    0.88 x rtol (32 + 67 and 95 + 213 steps), the estimate 0.92 and 0.91 x. Checked
    within [0.7, 1.0] x rtol: below the target, and not bought by far too many steps."""
    out = tmp_path / "top.h5"
    result = run(top_text("heavy_top", f"{{rtol: {rtol:g}, target: global}}"), out)
    assert result.ok, result.message
    first, second = result.passes
    assert first["largest_estimate"] > 3 * rtol             # the first pass misses it
    assert second["rtol"] < rtol and second["accepted"] > first["accepted"]
    length = api.build_model(api.loads_deck(top_text("heavy_top", None))).length_scale
    _, true, est = controlled_errors(out, pivot_reference, length)
    print(f"rtol {rtol:g}: largest true error {true.max() / rtol:.3f} x rtol "
          f"({first['accepted']} + {second['accepted']} steps)")
    assert 0.7 * rtol <= true.max() <= 1.0 * rtol, true.max()
    assert est.max() == pytest.approx(second["largest_estimate"], rel=1e-12)
    stored = passes_attr(out)
    assert stored["pass"] == 2 and stored["target"] == rtol
    assert stored["rtol"] == pytest.approx(second["rtol"], rel=1e-15)
    assert stored["earlier"][0]["largest_estimate"] == pytest.approx(first["largest_estimate"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["top.h5"]   # no file left over
    with h5py.File(out) as f:       # the settings as asked; the rtol run at: accuracy_passes
        assert json.loads(f.attrs["analysis"])["accuracy"]["rtol"] == rtol


def test_a_first_pass_within_the_target_is_kept(tmp_path):
    """The top on a spherical joint: its first pass at 1e-3 has a largest estimate of
    0.26 x rtol (true error 0.28 x): one pass, no second file."""
    out = tmp_path / "joint.h5"
    result = run(top_text("heavy_top_joint", "{rtol: 1.0e-3, target: global}"), out)
    assert result.ok and len(result.passes) == 1
    assert result.passes[0]["largest_estimate"] < 1e-3
    assert passes_attr(out) == {"target": 1e-3, "rtol": 1e-3, "pass": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["joint.h5"]


def test_without_a_file_both_passes_run_in_memory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    deck = api.loads_deck(top_text("heavy_top", "{rtol: 1.0e-3, target: global}"))
    seen = []
    result = api.solve(api.build_model(deck), deck, output=None, on_pass=seen.append)
    assert result.ok and result.output is None and len(result.passes) == 2
    first, second = result.passes
    assert seen[0] == {"pass": 1, "rtol": 1e-3, "target": 1e-3}
    assert seen[1]["pass"] == 2 and seen[1]["rtol"] == second["rtol"]
    assert seen[1]["largest_estimate"] == first["largest_estimate"]
    assert not seen[1]["bounded"] and seen[1]["accepted"] == first["accepted"]
    assert result.iterations == sum(p["iterations"] for p in result.passes)
    assert not list(tmp_path.iterdir())


def two_pass_summary(result, rtol):
    from mecano_py.two_pass import pass_summary

    return pass_summary(result, rtol, 2) | {"continued": True}


def test_restart_goes_on_at_the_rtol_of_the_stored_pass(tmp_path):
    """A restart of the two-pass run from its step 20 takes the second pass's rtol from the
    file and makes the same steps as the run itself (one pass): to round-off."""
    text = top_text("heavy_top", "{rtol: 1.0e-3, target: global}")
    full = tmp_path / "full.h5"
    assert run(text, full).ok
    deck = api.loads_deck(text)
    again = api.solve(api.build_model(deck), deck, output=tmp_path / "again.h5",
                      restart=(full, 20))
    assert again.ok
    assert again.passes == [two_pass_summary(again, passes_attr(full)["rtol"])]
    with h5py.File(full) as f, h5py.File(tmp_path / "again.h5") as g:
        assert f["steps/time"].shape == g["steps/time"].shape
        assert np.allclose(f["steps/time"][:], g["steps/time"][:], rtol=1e-12, atol=0)
        assert np.allclose(f["nodes/position"][:], g["nodes/position"][:], rtol=1e-10,
                           atol=1e-15)
    assert passes_attr(tmp_path / "again.h5") == passes_attr(full)


def test_restart_of_a_file_without_passes_is_a_clear_error(tmp_path):
    from mecano_py.errors import OptionError

    text = top_text("heavy_top", "{rtol: 1.0e-3, target: global}")
    plain = tmp_path / "plain.h5"
    assert run(text.replace(", target: global}", ", start: jerk}\n  global_error: true"),
               plain).ok
    with h5py.File(plain) as f:            # a file of a run without the passes
        assert "accuracy_passes" not in f.attrs
    deck = api.loads_deck(text)
    with pytest.raises(OptionError, match="accuracy_passes"):
        api.solve(api.build_model(deck), deck, output=tmp_path / "x.h5", restart=(plain, 5))


def test_a_second_pass_that_stops_keeps_the_first_pass_file(tmp_path):
    """min_step 1e-3 lets the first pass (rtol 1e-3) through but not the second: the run is
    `diverged`; OUT keeps the completed first pass's steps (to the end) but takes the
    status `diverged` and a message saying the target was not reached, and
    OUT.second-pass.h5 has the second's steps, status `diverged`; the message names both.
    A new run of the deck removes that stale companion file."""
    out = tmp_path / "top.h5"
    text = top_text("heavy_top", "{rtol: 1.0e-3, target: global, min_step: 1.0e-3}")
    result = run(text, out)
    assert result.status == "diverged"
    kept = tmp_path / "top.second-pass.h5"
    assert result.output == kept
    assert result.message.startswith("second pass (rtol 0.00021): ") and "below min_step" in \
        result.message
    assert f"its steps are in {kept}; {out} holds the completed first pass" in result.message
    with h5py.File(out) as f:
        assert f["steps/time"][-1] == pytest.approx(0.05)
        assert f.attrs["status"] == "diverged"
        assert f.attrs["message"].startswith("global error target 0.001 not reached: the "
                                             "second pass (rtol 0.00021) ended diverged")
    assert passes_attr(out)["later_pass"] == f"pass 2 diverged: its steps are in {kept}"
    with h5py.File(kept) as f:
        assert f.attrs["status"] == "diverged"
    assert passes_attr(kept)["pass"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["top.h5", "top.second-pass.h5"]
    assert run(text.replace(", min_step: 1.0e-3", ""), out).ok
    assert sorted(p.name for p in tmp_path.iterdir()) == ["top.h5"]
    assert "later_pass" not in passes_attr(out)


def test_ctrl_c_in_the_second_pass_keeps_both(tmp_path):
    """KeyboardInterrupt from the progress callback in the second pass's 10th step: OUT is
    the completed first pass, OUT.second-pass.h5 holds the second's converged steps with
    status `interrupted`, and the exception's note says where each is."""
    out = tmp_path / "top.h5"
    deck = api.loads_deck(top_text("heavy_top", "{rtol: 1.0e-3, target: global}"))
    passes = []

    def progress(record):
        if record.index == 0:
            passes.append(0)
        if len(passes) == 2 and record.index == 10:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as caught:
        api.solve(api.build_model(deck), deck, output=out, progress=progress)
    kept = tmp_path / "top.second-pass.h5"
    assert caught.value.__notes__ == [
        f"the second pass (rtol 0.00021) stopped: its steps are in {kept}; {out} holds the "
        "completed first pass (rtol 0.001), whose largest global error estimate is 3.97 x "
        "the target 0.001: not reached"]
    with h5py.File(out) as f:            # not taken for a run that met its target
        assert f.attrs["status"] == "interrupted"
        assert "not reached" in f.attrs["message"]
    with h5py.File(kept) as f:
        assert f.attrs["status"] == "interrupted" and f["steps/time"].shape[0] >= 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["top.h5", "top.second-pass.h5"]


@pytest.mark.parametrize("accuracy, extra, words", [
    ("{rtol: 1.0e-3, target: global, start: guess}", "", "needs `start: jerk`"),
    ("{rtol: 1.0e-3, target: global}", "\n  global_error: false", "drop `global_error: false`"),
    ("{rtol: 1.0e-3, target: both}", "", "target"),
])
def test_bad_target_keys(accuracy, extra, words):
    text = top_text("heavy_top", accuracy).replace("\n  accuracy:", extra + "\n  accuracy:")
    with pytest.raises(DeckError, match=re.escape(words)):
        api.loads_deck(text)


def test_target_global_refuses_the_compiled_kernel():
    text = top_text("heavy_top", "{rtol: 1.0e-3, target: global}").replace(
        "rho_inf: 0.9}", "rho_inf: 0.9, kernel: compiled}")
    with pytest.raises(DeckError, match="target: global.*kernel: compiled"):
        api.loads_deck(text)


def test_the_second_pass_rtol_is_bounded_and_says_so(tmp_path, monkeypatch):
    """next_rtol after one pass: rtol (0.9 rtol / G)^(k / 2), at most MAX_TIGHTENING below
    rtol; a run
    whose second pass hits the bound ends with a warning (the bound lowered to 2 here: the
    pivot top's advice is 4.75 x tighter)."""
    from mecano_py import two_pass
    from mecano_py.solvers.adaptive import ACCUMULATION

    k = 3.0 - ACCUMULATION
    rtol, bounded = two_pass.next_rtol(1e-3, [{"rtol": 1e-3, "largest_estimate": 4e-3}], None)
    assert rtol == pytest.approx(1e-3 * (0.9e-3 / 4e-3) ** (k / 2), rel=1e-12)
    assert not bounded
    assert two_pass.next_rtol(1e-3, [{"rtol": 1e-3, "largest_estimate": 1.0}], None) == \
        (1e-6, True)
    monkeypatch.setattr(two_pass, "MAX_TIGHTENING", 2.0)
    result = run(top_text("heavy_top", "{rtol: 1.0e-3, target: global}"), tmp_path / "t.h5")
    assert result.ok and result.passes[1]["rtol"] == 5e-4
    largest = result.passes[1]["largest_estimate"]
    assert largest > 1e-3          # measured 2.1e-3: not reached at the bound
    # the rtol of one more pass: the power the two passes showed (advised_rtol)
    first_largest = result.passes[0]["largest_estimate"]
    s = np.log(largest / first_largest) / np.log(5e-4 / 1e-3)
    again = 5e-4 * (0.9e-3 / largest) ** (1 / min(max(s, 0.3), 1.5))
    assert result.warnings == [
        f"global error target 0.001 not reached by the estimate: the second pass's largest "
        f"global error estimate is {largest / 1e-3:.3g} x the target, at rtol 0.0005, the "
        "tightest allowed (2 x below the target; the first pass's estimate was 3.97 x). "
        "Either the estimate is too high (where stiff members ring between joints: "
        "docs/deck.md, \"Global error estimate\") or the error does not follow rtol as the "
        "passes assumed (as when errors grow exponentially, in a spin about an "
        f"intermediate axis): `mecano study` measures it; one more pass would take rtol "
        f"{again:.3g}"]
    with h5py.File(tmp_path / "t.h5") as f:       # and the file says it (its message)
        assert f.attrs["message"] == "warning: " + result.warnings[0]
    assert passes_attr(tmp_path / "t.h5")["bounded"] is True


def test_next_rtol_after_two_passes_follows_their_power():
    """From two passes the third rtol follows the power G ~ rtol^s they showed, s kept in
    [0.3, 1.5], aimed at 0.9 x the target and bounded at MAX_TIGHTENING below it."""
    from mecano_py import two_pass

    done = [{"rtol": 1e-3, "largest_estimate": 30e-3}, {"rtol": 2.5e-5, "largest_estimate": 2.7e-3}]
    s = np.log(2.7e-3 / 30e-3) / np.log(2.5e-5 / 1e-3)           # 0.65
    rtol, bounded = two_pass.next_rtol(1e-3, done, None)
    assert rtol == pytest.approx(2.5e-5 * (0.9e-3 / 2.7e-3) ** (1 / s), rel=1e-12)
    assert not bounded
    flat = [done[0], {"rtol": 2.5e-5, "largest_estimate": 29e-3}]   # s ~ 0: kept at 0.3
    assert two_pass.next_rtol(1e-3, flat, None) == (1e-6, True)


@pytest.mark.slow
def test_a_third_pass_where_the_error_does_not_follow_rtol(tmp_path):
    """inputs/spinning_body.yaml (~30 s): errors grow as exp(5.77 t) between its flips, and
    its first pass (rtol 1e-3, 0.11 rad of true error at a flip) is beyond the estimate's
    linear range: the second pass (2.5e-5) still has 2.7 x the target estimated (3.2 x
    true), so a third runs at the power the two showed (4.6e-6). Measured: largest true
    error 0.62 x the target (estimate 0.59), no warning. Checked within [0.3, 1.0]
    (reference: h = 4e-4, 1/10 of the deck's step, 1/1.4 of the third pass's)."""
    text = (ROOT / "inputs" / "spinning_body.yaml").read_text()
    fine = tmp_path / "fine.h5"
    assert run(text.replace("step: 0.004", "step: 0.0004"), fine).ok
    out = tmp_path / "spin.h5"
    result = run(text.replace("integrator: newmark\n", "integrator: newmark\n  accuracy: "
                              "{rtol: 1.0e-3, target: global}\n"), out)
    assert result.ok and not result.warnings, result.warnings
    assert [p["pass"] for p in result.passes] == [1, 2, 3]
    first, second, third = result.passes
    assert second["largest_estimate"] > 1e-3 > third["largest_estimate"]
    from mecano_py import two_pass

    assert third["rtol"] == pytest.approx(two_pass.next_rtol(1e-3, [first, second], None)[0])
    length = api.build_model(api.loads_deck(text)).length_scale
    _, true, _ = controlled_errors(out, fine, length)
    print(f"third pass at {third['rtol']:.3g}: largest true error {true.max() / 1e-3:.3f} x")
    assert 0.3e-3 <= true.max() <= 1e-3, true.max()
    stored = passes_attr(out)
    assert stored["pass"] == 3 and [e["pass"] for e in stored["earlier"]] == [1, 2]
