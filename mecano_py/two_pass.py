"""Error-controlled runs whose rtol bounds the *global* error (``accuracy: {target: global}``).

A first pass runs at rtol with the global error estimate (solvers/global_error.py). Where
its largest estimate exceeds rtol, a second pass runs at the rtol that estimate advises
(solvers/adaptive.py, ``rtol_for_global_error``, aiming at SAFETY x rtol), written beside
the results file and renamed over it once it completes; a second pass that does not
complete leaves the first pass's file in place and its own steps in ``OUT.second-pass.h5``.
Both files carry ``accuracy_passes`` (JSON: the target, the rtol that file ran at, the
pass, and the first pass's figures), from which a restart takes the rtol to go on at.
docs/deck.md, "Global error target".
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


def pass_summary(result, rtol: float, number: int) -> dict[str, Any]:
    """One pass's figures: its rtol, status, accepted steps, rejected attempts (error
    rejections and Newton failures of the stored steps), largest global error estimate
    (max over its steps of the estimate's norm: max over nodes of |dx| / L, |dtheta| rad),
    Newton iterations and wall time (s)."""
    steps = [r for r in result.records if r.index > 0]
    carry = getattr(result.state, "carry", None) or {}
    accepted = int(carry["controller"][3]) if "controller" in carry else len(steps)
    estimates = [float(r.global_error) for r in steps]
    return {"pass": number, "rtol": float(rtol), "status": result.status,
            "accepted": accepted, "rejected": sum(r.rejected + r.cuts for r in steps),
            "largest_estimate": max(estimates, default=0.0),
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
                          on_pass: Callable[[int, float, float], None] | None):
    """``api.solve`` of a deck with ``accuracy: {target: global}`` (one or two passes; see
    the module's docstring). ``on_pass(2, rtol, largest)`` is called before a second pass.
    The result is the last pass's, with the iterations and wall time of both, and
    ``passes`` (pass_summary of each)."""
    from mecano_py import api

    acc = deck.analysis.accuracy
    target = float(acc.rtol)
    first = api.solve(model, with_rtol(deck, target), output=output, progress=progress,
                      open_writer=open_writer,
                      passes={"target": target, "rtol": target, "pass": 1})
    one = pass_summary(first, target, 1)
    largest = one["largest_estimate"]
    if not first.ok or not largest > target or not math.isfinite(largest):
        # done: the first pass bounds its global error (or did not complete: its file says)
        first.passes = [one]
        return first
    rtol, bounded = second_rtol(target, largest, acc.accumulation)
    if on_pass is not None:
        on_pass(2, rtol, largest)
    passes = {"target": target, "rtol": rtol, "pass": 2, "bounded": bounded,
              "first": {k: one[k] for k in ("rtol", "accepted", "rejected",
                                            "largest_estimate")}}
    second_deck = with_rtol(deck, rtol)
    if output is None:
        second = api.solve(model, second_deck, output=None, progress=progress, passes=passes)
    else:
        out = Path(output)
        # beside the first pass's file (same folder: the rename is atomic), hidden until done
        temporary = out.with_name(f".{out.name}.second-pass-{os.getpid()}.h5")
        try:
            second = api.solve(model, second_deck, output=temporary, progress=progress,
                               passes=passes)
        except BaseException as exc:
            kept = _keep(temporary, out)
            if kept is not None:
                exc.add_note(f"the second pass (rtol {rtol:g}) stopped: its steps are in "
                             f"{kept}; {out} holds the completed first pass (rtol "
                             f"{target:g})")
            raise
        if second.ok:
            os.replace(temporary, out)
            second.output = out
        else:
            kept = _keep(temporary, out)
            second.message = (f"second pass (rtol {rtol:g}): {second.message}; its steps are "
                              f"in {kept}; {out} holds the completed first pass (rtol "
                              f"{target:g}, largest global error estimate {largest:.3g})")
            second.output = kept
    second.passes = [one, pass_summary(second, rtol, 2)]
    second.iterations += first.iterations
    second.wall_time += first.wall_time
    return second


def pass_warnings(passes: dict[str, Any], records) -> list[str]:
    """What a completed second pass (``passes``: its file's attribute; ``records``: its
    steps) warns of: an rtol at the MAX_TIGHTENING bound, an estimate still over 1.5 x the
    target."""
    if passes.get("pass") != 2:
        return []
    target, first = passes["target"], passes["first"]
    out = []
    if passes.get("bounded"):
        out.append(f"the first pass's largest global error estimate was "
                   f"{first['largest_estimate'] / target:.3g} x the target {target:g}; the "
                   f"second pass ran at rtol {passes['rtol']:.3g}, the tightest allowed "
                   f"({MAX_TIGHTENING:g} x below the target): the estimate is too high where "
                   "stiff members ring between joints (docs/deck.md, \"Global error "
                   "estimate\")")
    largest = max((float(r.global_error) for r in records), default=0.0)
    if largest > 1.5 * target:
        out.append(f"the second pass's largest global error estimate is still "
                   f"{largest / target:.3g} x the target {target:g}")
    return out


def _keep(temporary: Path, output: Path) -> Path | None:
    """The second pass's file renamed to kept_name(output); None if it was not made."""
    if not temporary.exists():
        return None
    kept = kept_name(output)
    os.replace(temporary, kept)
    return kept


def restarted(deck, source: str | os.PathLike):
    """(``deck`` at the rtol the run stored in ``source`` ran at, its passes attribute): a
    restart goes on at that rtol, in one pass."""
    import h5py

    try:
        with h5py.File(source, "r", locking=False) as f:
            text = f.attrs.get(PASSES_ATTR)
    except OSError:
        return deck, None          # load_restart says what is wrong with the file
    if text is None:
        raise OptionError(f"restart: {source} does not say at which rtol its run went (no "
                          f"`{PASSES_ATTR}` attribute), which `accuracy: {{target: global}}` "
                          "needs")
    passes = json.loads(text)
    return with_rtol(deck, float(passes["rtol"])), passes
