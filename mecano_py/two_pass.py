"""Error-controlled runs whose rtol bounds the *global* error (``accuracy: {target: global}``).

A first pass runs at rtol with the global error estimate (solvers/global_error.py). Where
its largest estimate exceeds rtol, a second pass runs at the rtol that estimate advises
(solvers/adaptive.py, ``rtol_for_global_error``, aiming at SAFETY x rtol), written beside
the results file and renamed over it once it completes. A second pass that does not
complete leaves its own steps in ``OUT.second-pass.h5``, and the results file (the
completed first pass) is given that pass's status and a message saying the target was not
reached. Both files carry ``accuracy_passes`` (JSON: the target, the rtol that file ran
at, the pass, and in the second pass's the first pass's figures), from which a restart
takes the rtol to go on at. docs/deck.md, "Global error target".
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mecano_py.errors import OptionError

#: the second pass aims at SAFETY x rtol: the estimate's own error is 1-13 % (measured), and
#: one rerun at the advised rtol landed at 1.00-1.04 x the aim on the tops
SAFETY = 0.9
#: the second pass's rtol is at most this much tighter than the first's (an estimate far
#: above the truth, as on stiff members ringing between joints, would otherwise ask for
#: a run of many times the steps)
MAX_TIGHTENING = 100.0
#: the results file's attribute naming the passes (JSON)
PASSES_ATTR = "accuracy_passes"


def is_two_pass(deck) -> bool:
    """Whether ``deck`` asks for a global error target (dynamic, ``accuracy.target``)."""
    a = deck.analysis
    return a.type == "dynamic" and a.accuracy is not None and a.accuracy.target == "global"


def with_rtol(deck, rtol: float):
    """``deck`` with ``analysis.accuracy.rtol`` = ``rtol`` (the rest as given)."""
    a = deck.analysis
    return dataclasses.replace(deck, analysis=dataclasses.replace(
        a, accuracy=dataclasses.replace(a.accuracy, rtol=float(rtol)), global_error=True))


def largest_estimate(records) -> float:
    """The largest global error estimate over ``records`` (max over nodes of |dx| / L and
    |dtheta| rad, as steps/global_error)."""
    return max((float(r.global_error) for r in records), default=0.0)


def pass_summary(result, rtol: float, number: int) -> dict[str, Any]:
    """One pass's figures: its rtol, status, accepted steps, rejected attempts (error
    rejections and Newton failures of the stored steps), largest global error estimate
    (absolute, as steps/global_error), Newton iterations and wall time (s)."""
    steps = [r for r in result.records if r.index > 0]
    carry = getattr(result.state, "carry", None) or {}
    accepted = int(carry["controller"][3]) if "controller" in carry else len(steps)
    return {"pass": number, "rtol": float(rtol), "status": result.status,
            "accepted": accepted, "rejected": sum(r.rejected + r.cuts for r in steps),
            "largest_estimate": largest_estimate(steps),
            "iterations": int(result.iterations), "wall_time": float(result.wall_time)}


def second_rtol(target: float, largest: float, accumulation) -> tuple[float, bool]:
    """(rtol of the second pass, whether MAX_TIGHTENING bounded it) for a first pass at
    ``target`` whose largest global error estimate was ``largest`` (> target)."""
    from mecano_py.solvers.adaptive import ACCUMULATION, rtol_for_global_error

    rtol = rtol_for_global_error(target, largest, target=SAFETY * target,
                                 accumulation=ACCUMULATION if accumulation is None
                                 else accumulation)
    bounded = rtol < target / MAX_TIGHTENING
    return (target / MAX_TIGHTENING if bounded else rtol), bounded


def kept_name(output: Path) -> Path:
    """Where a second pass that did not complete leaves its steps: ``OUT.second-pass.h5``."""
    return output.with_name(f"{output.stem}.second-pass{output.suffix or '.h5'}")


def solve_to_global_error(model, deck, *, output: str | Path | None,
                          progress: Callable[[object], None] | None,
                          open_writer: Callable[..., Any] | None,
                          on_pass: Callable[[dict[str, Any]], None] | None):
    """``api.solve`` of a deck with ``accuracy: {target: global}`` (one or two passes; see
    the module's docstring). ``on_pass(info)`` is called before each pass: info has
    ``pass``, ``rtol`` and ``target``, and for the second the first pass's
    ``largest_estimate`` and ``accepted`` steps, ``bounded`` and ``tightest``
    (MAX_TIGHTENING). The result is the last pass's, with the iterations and wall time of
    both, and ``passes`` (pass_summary of each)."""
    from mecano_py import api

    acc = deck.analysis.accuracy
    target = float(acc.rtol)
    out = None if output is None else Path(output)
    if out is not None and kept_name(out).is_file():
        # the companion of the results file this run replaces: it would be taken for ours
        kept_name(out).unlink()
    if on_pass is not None:
        on_pass({"pass": 1, "rtol": target, "target": target})
    first = api.solve(model, deck, output=output, progress=progress, open_writer=open_writer,
                      passes={"target": target, "rtol": target, "pass": 1})
    one = pass_summary(first, target, 1)
    largest = one["largest_estimate"]
    if not first.ok or not largest > target or not math.isfinite(largest):
        # done: the first pass bounds its global error (or did not complete: its file says)
        first.passes = [one]
        return first
    rtol, bounded = second_rtol(target, largest, acc.accumulation)
    if on_pass is not None:
        on_pass({"pass": 2, "rtol": rtol, "target": target, "largest_estimate": largest,
                 "accepted": one["accepted"], "bounded": bounded, "tightest": MAX_TIGHTENING})
    passes = {"target": target, "rtol": rtol, "pass": 2, "bounded": bounded,
              "first": {k: one[k] for k in ("rtol", "accepted", "rejected",
                                            "largest_estimate")}}
    if out is None:
        second = api.solve(model, deck, output=None, progress=progress, passes=passes)
    else:
        # a hard kill from here on leaves the results file saying so
        _mark(out, {"second_pass": "started (a run that was killed leaves it so)"})
        # beside the first pass's file (same folder: the rename is atomic), hidden until done
        temporary = out.with_name(f".{out.name}.second-pass-{os.getpid()}.h5")
        try:
            second = api.solve(model, deck, output=temporary, progress=progress,
                               passes=passes)
        except BaseException as exc:
            from mecano_py.output.status import final_status

            status = final_status(exc)[0]
            kept = _keep(temporary, out)
            exc.add_note(f"the second pass (rtol {rtol:.3g}) stopped: "
                         + _not_reached(out, kept, status, target, rtol, largest))
            raise
        if second.ok:
            os.replace(temporary, out)
            second.output = out
        else:
            kept = _keep(temporary, out)
            second.message = (f"second pass (rtol {rtol:.3g}): {second.message}; "
                              + _not_reached(out, kept, second.status, target, rtol, largest))
            second.output = kept
    second.passes = [one, pass_summary(second, rtol, 2)]
    second.iterations += first.iterations
    second.wall_time += first.wall_time
    return second


def _not_reached(out: Path, kept: Path | None, status: str, target: float, rtol: float,
                 largest: float) -> str:
    """Mark the results file (the completed first pass) with the second pass's ``status``
    and say where each pass's steps are."""
    where = f"its steps are in {kept}" if kept is not None else "it stored no step"
    text = (f"{where}; {out} holds the completed first pass (rtol {target:g}), whose largest "
            f"global error estimate is {largest / target:.3g} x the target {target:g}: not "
            "reached")
    _mark(out, {"second_pass": f"{status}: {where}"}, status=status,
          message=f"global error target {target:g} not reached: the second pass (rtol "
                  f"{rtol:.3g}) ended {status}: {text}")
    return text


def _mark(out: Path, extra: dict[str, Any], status: str | None = None,
          message: str | None = None) -> None:
    """Add ``extra`` to the first pass's ``accuracy_passes`` in ``out`` (and set its status
    and message); nothing where the file cannot be opened (the run's own error says why)."""
    import h5py

    try:
        with h5py.File(out, "r+") as f:
            passes = json.loads(f.attrs.get(PASSES_ATTR, "{}")) | extra
            f.attrs[PASSES_ATTR] = json.dumps(passes)
            if status is not None:
                f.attrs["status"] = status
            if message is not None:
                f.attrs["message"] = message
    except (OSError, ValueError):
        pass


def pass_warnings(passes: dict[str, Any], records) -> list[str]:
    """What a completed second pass (``passes``: its file's attribute; ``records``: its
    steps) warns of: a largest estimate above the target (with why, where the rtol was held
    at the MAX_TIGHTENING bound)."""
    if passes.get("pass") != 2:
        return []
    target, first = passes["target"], passes["first"]
    largest = largest_estimate(records)
    if not largest > target:
        return []
    from mecano_py.solvers.adaptive import rtol_for_global_error

    text = (f"global error target {target:g} not reached by the estimate: the second pass's "
            f"largest global error estimate is {largest / target:.3g} x the target")
    if passes.get("bounded"):
        text += (f", at rtol {passes['rtol']:.3g}, the tightest allowed ({MAX_TIGHTENING:g} x "
                 f"below the target; the first pass's estimate was "
                 f"{first['largest_estimate'] / target:.3g} x)")
    again = rtol_for_global_error(passes["rtol"], largest, target=SAFETY * target)
    text += (f". Either the estimate is too high (where stiff members ring between joints: "
             f"docs/deck.md, \"Global error estimate\") or the error does not follow rtol "
             f"as the second pass assumed (as when errors grow exponentially, in a spin about "
             f"an intermediate axis): `mecano study` measures it; one more pass would take "
             f"rtol {again:.3g}")
    return [text]


def _keep(temporary: Path, output: Path) -> Path | None:
    """The second pass's file renamed to kept_name(output); None if it was not made."""
    if not temporary.exists():
        return None
    kept = kept_name(output)
    os.replace(temporary, kept)
    return kept


def stored_passes(source: str | os.PathLike) -> dict[str, Any] | None:
    """The ``accuracy_passes`` of the run stored in ``source`` (a restart goes on at its
    rtol, in one pass); OptionError where the file has none, None where it cannot be read."""
    import h5py

    try:
        with h5py.File(source, "r", locking=False) as f:
            text = f.attrs.get(PASSES_ATTR)
    except OSError:
        return None                       # load_restart says what is wrong with the file
    if text is None:
        raise OptionError(f"restart: {source} does not say at which rtol its run went (no "
                          f"`{PASSES_ATTR}` attribute), which `accuracy: {{target: global}}` "
                          "needs")
    passes = json.loads(text)
    passes.pop("second_pass", None)       # of the run stored there, not of its continuation
    return passes
