"""Error-controlled runs whose rtol bounds the *global* error (``accuracy: {target: global}``).

A first pass runs at rtol with the global error estimate (solvers/global_error.py). Where
its largest estimate exceeds rtol, a second pass runs at the rtol that estimate advises
(solvers/adaptive.py, ``rtol_for_global_error``, aiming at SAFETY x rtol), and where that
one's still does, a third at the power the two showed (next_rtol); each is written beside
the results file and renamed over it once it completes. A later pass that does not
complete leaves its own steps in ``OUT.second-pass.h5`` (``OUT.third-pass.h5``), and the
results file (the completed previous pass) is given that pass's status and a message
saying the target was not reached. Every file carries ``accuracy_passes`` (JSON: the
target, the rtol that file ran at, the pass, and the earlier passes' figures), from which
a restart takes the rtol to go on at. docs/deck.md, "Global error target".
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
#: a later pass's rtol is at most this much below the target (an estimate far above the
#: truth, as on stiff members ringing between joints, would otherwise ask for a run of many
#: times the steps)
MAX_TIGHTENING = 1000.0
#: the results file's attribute naming the passes (JSON)
PASSES_ATTR = "accuracy_passes"
#: passes at most: a third where the second missed the target (its error did not follow rtol
#: as assumed), sized on the power the first two showed
MAX_PASSES = 3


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


ORDINALS = {1: "first", 2: "second", 3: "third"}


def kept_name(output: Path, number: int = 2) -> Path:
    """Where pass ``number`` (2 or 3) leaves its steps if it does not complete:
    ``OUT.second-pass.h5``, ``OUT.third-pass.h5``."""
    return output.with_name(f"{output.stem}.{ORDINALS[number]}-pass{output.suffix or '.h5'}")


def advised_rtol(target: float, done: list[dict[str, Any]], accumulation) -> float:
    """The rtol for a pass after the passes ``done`` (pass_summary: their rtol and largest
    estimate), the last of which missed the target, aimed at SAFETY x the target: from one
    pass, the error model G ~ rtol^(2 / k) (``rtol_for_global_error``); from two or more,
    the power G ~ rtol^s that the last two showed (s kept in [0.3, 1.5])."""
    from mecano_py.solvers.adaptive import ACCUMULATION, rtol_for_global_error

    b = done[-1]
    if len(done) == 1:
        return rtol_for_global_error(b["rtol"], b["largest_estimate"], target=SAFETY * target,
                                     accumulation=ACCUMULATION if accumulation is None
                                     else accumulation)
    a = done[-2]
    s = math.log(b["largest_estimate"] / a["largest_estimate"]) / math.log(b["rtol"] / a["rtol"])
    s = min(max(s, 0.3), 1.5) if math.isfinite(s) else 1.0
    return b["rtol"] * (SAFETY * target / b["largest_estimate"]) ** (1.0 / s)


def next_rtol(target: float, done: list[dict[str, Any]], accumulation) -> tuple[float, bool]:
    """(rtol of the next pass, whether MAX_TIGHTENING bounded it): advised_rtol, at most
    MAX_TIGHTENING below the target."""
    rtol = advised_rtol(target, done, accumulation)
    bounded = rtol < target / MAX_TIGHTENING
    return (target / MAX_TIGHTENING if bounded else rtol), bounded


def solve_to_global_error(model, deck, *, output: str | Path | None,
                          progress: Callable[[object], None] | None,
                          open_writer: Callable[..., Any] | None,
                          on_pass: Callable[[dict[str, Any]], None] | None):
    """``api.solve`` of a deck with ``accuracy: {target: global}`` (up to MAX_PASSES passes;
    see the module's docstring). ``on_pass(info)`` is called before each pass: info has
    ``pass``, ``rtol`` and ``target``, and for a later pass the previous pass's
    ``largest_estimate``, ``accepted`` steps and ``last_rtol``, ``bounded`` and ``tightest``
    (MAX_TIGHTENING). The result is the last pass's, with the iterations and wall time of
    all, and ``passes`` (pass_summary of each)."""
    from mecano_py import api

    acc = deck.analysis.accuracy
    target = float(acc.rtol)
    out = None if output is None else Path(output)
    if out is not None:
        for number in range(2, MAX_PASSES + 1):
            # the companions of the results file this run replaces: taken for ours otherwise
            if kept_name(out, number).is_file():
                kept_name(out, number).unlink()
    if on_pass is not None:
        on_pass({"pass": 1, "rtol": target, "target": target})
    result = api.solve(model, deck, output=output, progress=progress, open_writer=open_writer,
                       passes={"target": target, "rtol": target, "pass": 1})
    done = [pass_summary(result, target, 1)]
    iterations, wall = result.iterations, result.wall_time
    bounded = False
    while len(done) < MAX_PASSES:
        last = done[-1]
        largest = last["largest_estimate"]
        if not result.ok or not largest > target or not math.isfinite(largest) or bounded:
            break       # the last pass bounds its error, did not complete, or can go no finer
        rtol, bounded = next_rtol(target, done, acc.accumulation)
        if not rtol < last["rtol"]:
            break       # the passes' error did not fall with rtol: a finer one would not help
        number = len(done) + 1
        if on_pass is not None:
            on_pass({"pass": number, "rtol": rtol, "target": target,
                     "largest_estimate": largest, "accepted": last["accepted"],
                     "last_rtol": last["rtol"], "bounded": bounded,
                     "tightest": MAX_TIGHTENING})
        passes = {"target": target, "rtol": rtol, "pass": number, "bounded": bounded,
                  "earlier": [{k: d[k] for k in ("pass", "rtol", "accepted", "rejected",
                                                 "largest_estimate")} for d in done]}
        result = _later_pass(api, model, deck, out, progress, passes, last, target)
        done.append(pass_summary(result, rtol, number))
        iterations += result.iterations
        wall += result.wall_time
    result.passes = done
    result.iterations, result.wall_time = iterations, wall
    return result


def _later_pass(api, model, deck, out: Path | None, progress, passes: dict[str, Any],
                last: dict[str, Any], target: float):
    """Pass ``passes["pass"]`` at ``passes["rtol"]``: into a hidden file beside ``out``,
    renamed over it once it completes; otherwise kept beside it (kept_name) and ``out``
    (the completed pass ``last``) marked as not having reached the target."""
    number, rtol = passes["pass"], passes["rtol"]
    word = ORDINALS[number]
    if out is None:
        return api.solve(model, deck, output=None, progress=progress, passes=passes)
    # a hard kill from here on leaves the results file saying so
    _mark(out, {"later_pass": f"pass {number} started (a run that was killed leaves it so)"})
    # beside the results file (same folder: the rename is atomic), hidden until done
    temporary = out.with_name(f".{out.name}.{word}-pass-{os.getpid()}.h5")
    try:
        result = api.solve(model, deck, output=temporary, progress=progress, passes=passes)
    except BaseException as exc:
        from mecano_py.output.status import final_status

        status = final_status(exc)[0]
        kept = _keep(temporary, out, number)
        exc.add_note(f"the {word} pass (rtol {rtol:.3g}) stopped: "
                     + _not_reached(out, kept, number, status, target, rtol, last))
        raise
    if result.ok:
        os.replace(temporary, out)
        result.output = out
    else:
        kept = _keep(temporary, out, number)
        result.message = (f"{word} pass (rtol {rtol:.3g}): {result.message}; "
                          + _not_reached(out, kept, number, result.status, target, rtol, last))
        result.output = kept
    return result


def _not_reached(out: Path, kept: Path | None, number: int, status: str, target: float,
                 rtol: float, last: dict[str, Any]) -> str:
    """Mark the results file (the completed pass ``last``) with pass ``number``'s
    ``status`` and say where each pass's steps are."""
    where = f"its steps are in {kept}" if kept is not None else "it stored no step"
    text = (f"{where}; {out} holds the completed {ORDINALS[last['pass']]} pass (rtol "
            f"{last['rtol']:.3g}), whose largest global error estimate is "
            f"{last['largest_estimate'] / target:.3g} x the target {target:g}: not reached")
    _mark(out, {"later_pass": f"pass {number} {status}: {where}"}, status=status,
          message=f"global error target {target:g} not reached: the {ORDINALS[number]} pass "
                  f"(rtol {rtol:.3g}) ended {status}: {text}")
    return text


def _mark(out: Path, extra: dict[str, Any], status: str | None = None,
          message: str | None = None) -> None:
    """Add ``extra`` to the ``accuracy_passes`` of the results file ``out`` (and set its
    status and message); nothing where it cannot be opened (the run's own error says why)."""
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
    """What a completed later pass (``passes``: its file's attribute; ``records``: its
    steps) warns of: a largest estimate above the target, with why, where the rtol was held
    at the MAX_TIGHTENING bound, and the rtol one more pass would take (advised_rtol)."""
    if passes.get("pass", 1) < 2:
        return []
    target, earlier = passes["target"], passes["earlier"]
    largest = largest_estimate(records)
    if not largest > target:
        return []
    word = ORDINALS.get(passes["pass"], str(passes["pass"]))
    text = (f"global error target {target:g} not reached by the estimate: the {word} pass's "
            f"largest global error estimate is {largest / target:.3g} x the target")
    if passes.get("bounded"):
        text += (f", at rtol {passes['rtol']:.3g}, the tightest allowed ({MAX_TIGHTENING:g} x "
                 f"below the target; the first pass's estimate was "
                 f"{earlier[0]['largest_estimate'] / target:.3g} x)")
    again = advised_rtol(target, earlier + [{"rtol": passes["rtol"],
                                             "largest_estimate": largest}], None)
    text += (f". Either the estimate is too high (where stiff members ring between joints: "
             f"docs/deck.md, \"Global error estimate\") or the error does not follow rtol "
             f"as the passes assumed (as when errors grow exponentially, in a spin about "
             f"an intermediate axis): `mecano study` measures it; one more pass would take "
             f"rtol {again:.3g}")
    return [text]


def _keep(temporary: Path, output: Path, number: int) -> Path | None:
    """Pass ``number``'s file renamed to kept_name(output, number); None if not made."""
    if not temporary.exists():
        return None
    kept = kept_name(output, number)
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
    passes.pop("later_pass", None)        # of the run stored there, not of its continuation
    return passes
