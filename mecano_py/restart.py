"""Restart: the solver state stored with every step, and reading it back to continue a run.

A result file holds, per stored step, everything a solver needs to go on from that step
exactly as an uninterrupted run would (docs/output.md, "/state"; docs/reliability.md):

- in the ordinary datasets: time (``/steps/time``), positions (``/nodes/position``),
  quaternions with their continuous sign (``/nodes/rotation``), and in dynamics the
  velocity (``/nodes/velocity`` global, ``/nodes/angular_velocity_body`` material);
- under ``/state``: the solver step index, Newton's force scale, the accelerations and the
  generalized-alpha variable (dynamics), the step size of a halved increment in progress
  (statics), the Lagrange multipliers and continuous hinge angles (joints), and the
  converged-step data of the paper's beam formulation.

The files are float64 copies of the solver's arrays, so a restart is bitwise.
"""

from __future__ import annotations

import dataclasses
import json
import math
import operator
import os
from pathlib import Path

import numpy as np

from mecano_py._fastclass import dataclass
from mecano_py.errors import OptionError

#: analysis settings a restart may change (they only say how far the run goes / what is kept)
RESTART_MAY_CHANGE = ("end", "steps", "times", "output_every")
#: and `integrator.kernel` (solvers/compiled.py), whose results agree to round-off
#: deck entries that do not describe the model or the analysis
_NOT_COMPARED = ("title", "output", "text", "path", "line", "overrides")


#: ``state.carry`` arrays of an error-controlled run (solvers/adaptive.py packs them)
CONTROLLER_CARRY = ("controller", "error_history", "previous_rate")


def state_fields(model, system, dynamic: bool, adaptive: bool = False,
                 global_error: bool = False) -> dict[str, tuple[tuple[int, ...], str]]:
    """Per-step ``/state`` fields of a run (path -> (per-step shape, dtype)); ``adaptive``:
    an error-controlled dynamic run, whose step-size controller is stored too."""
    n = model.n_nodes
    out: dict[str, tuple[tuple[int, ...], str]] = {
        "state/step": ((), "i8"),
        "state/force_scale": ((), "f8"),
    }
    if dynamic:
        out["state/acceleration"] = ((n, 6), "f8")
        out["state/pseudo"] = ((n, 6), "f8")
        if adaptive:
            from mecano_py.solvers.adaptive import controller_shapes

            out |= {f"state/{k}": (shape, "f8")
                    for k, shape in controller_shapes(system).items()}
        if global_error:        # the carried estimate (solvers/global_error.py)
            from mecano_py.solvers.global_error import carry_shapes

            out |= {f"state/{k}": (shape, "f8") for k, shape in carry_shapes(system).items()}
    else:
        out["state/next_step"] = ((), "f8")
    if model.joints is not None:
        out["state/multipliers"] = ((int(system.rows.shape[0]),), "f8")
        out["state/joint_angle"] = ((int(model.joints.size),), "f8")
    for i, (group, _) in enumerate(model.groups):
        if group.formulation == "paper":
            out[f"state/history/{i}/rotation_gp"] = ((group.size, 3, 3), "f8")
            out[f"state/history/{i}/curvature"] = ((group.size, 3), "f8")
    return out


def state_row(state, fields: dict) -> dict[str, np.ndarray | float | int]:
    """The ``/state`` values of one converged ``state`` (the keys of ``state_fields``)."""
    row: dict[str, np.ndarray | float | int] = {
        "state/step": int(state.step),
        "state/force_scale": float(state.carry.get("force_scale", 0.0)),
    }
    if "state/next_step" in fields:
        row["state/next_step"] = float(state.carry.get("next_step", 0.0))
    if "state/acceleration" in fields:
        row["state/acceleration"] = state.acceleration
        row["state/pseudo"] = state.pseudo
    if "state/controller" in fields:
        for key in CONTROLLER_CARRY:    # zeros before the first step: nothing to resume
            value = state.carry.get(key)
            row[f"state/{key}"] = np.zeros(fields[f"state/{key}"][0]) if value is None \
                else value
    if "state/global_error" in fields:
        from mecano_py.solvers.global_error import CARRY_KEYS

        for key in CARRY_KEYS:      # before the first step: an empty estimate
            value = state.carry.get(key)
            row[f"state/{key}"] = np.zeros(fields[f"state/{key}"][0]) if value is None \
                else value
    if "state/multipliers" in fields:
        row["state/multipliers"] = state.multipliers
        row["state/joint_angle"] = state.joint_angle
    for i, hist in enumerate(state.histories):
        if hist is not None:
            row[f"state/history/{i}/rotation_gp"] = hist.rotation_gp
            row[f"state/history/{i}/curvature"] = hist.curvature
    return row


@dataclass
class RestartPoint:
    """A stored step read back: the state to go on from and the rows to copy."""

    source: Path
    step: int                       # K: the stored step continued from
    state: object                   # State at step K (step, carry set)
    previous: object                # State at step K - 1 (statics' predictor), or None
    rows: dict[str, np.ndarray]     # every field, steps 0..K
    external_work: float            # /energy/external_work at K (the recorder's sum)
    drive_work: float = 0.0         # /energy/drive_work at K (models with joints)


def _plain(value):
    """A deck entry as plain, comparable data (dataclasses without line numbers)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.name not in _NOT_COMPARED}
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if hasattr(value, "describe") and callable(value.describe):   # a time function
        return f"{type(value).__name__}: {value.describe()}"
    return value


def _difference(a, b, path: str) -> str | None:
    """Dotted path of the first entry where ``a`` and ``b`` differ, or None."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in list(a) + [k for k in b if k not in a]:
            if key not in a or key not in b:
                return f"{path}.{key}".lstrip(".")
            found = _difference(a[key], b[key], f"{path}.{key}")
            if found:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return path.lstrip(".") + f" (length {len(a)} -> {len(b)})"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            found = _difference(x, y, f"{path}[{i}]")
            if found:
                return found
        return None
    same = a == b or (isinstance(a, float) and isinstance(b, float)
                      and math.isnan(a) and math.isnan(b))
    return None if same else path.lstrip(".") or "(deck)"


def check_same_model(stored_text: str, deck, source: str | os.PathLike,
                     overrides: dict[str, str] | None = None) -> None:
    """OptionError unless ``deck`` describes the model and analysis of the run stored in
    ``source`` (deck text ``stored_text`` with its ``overrides``); only RESTART_MAY_CHANGE,
    title and output may differ."""
    from mecano_py.deck import loads_deck
    from mecano_py.errors import MecanoError

    try:
        stored = loads_deck(stored_text, source=f"{source} (stored deck)",
                            **({"overrides": overrides} if overrides else {}))
    except MecanoError as exc:
        raise OptionError(f"restart: the deck stored in {source} cannot be read back "
                          f"({exc})") from None
    a, b = _plain(stored), _plain(deck)
    for settings in (a["analysis"], b["analysis"]):
        for key in RESTART_MAY_CHANGE:
            settings.pop(key, None)
        if isinstance(settings.get("integrator"), dict):
            # how the steps are computed, not what: the kernels agree to round-off
            settings["integrator"].pop("kernel", None)
    where = _difference(a, b, "")
    if where:
        raise OptionError(
            f"restart: the deck differs from the one that wrote {source} in `{where}`; a "
            f"restart continues the same model and analysis (only analysis "
            f"{', '.join(RESTART_MAY_CHANGE)}, title and output may change)")


def _open(source: Path):
    import h5py

    from mecano_py.output.hdf5 import PROGRAM

    if not source.is_file():
        raise OptionError(f"restart file {source} does not exist")
    if not h5py.is_hdf5(source):
        raise OptionError(f"restart file {source} is not an HDF5 file")
    try:
        f = h5py.File(source, "r", locking=False)
    except OSError as exc:
        raise OptionError(f"cannot read restart file {source}: {exc}") from None
    if f.attrs.get("program") != PROGRAM:
        f.close()
        raise OptionError(f"restart file {source} is not a {PROGRAM} result")
    from mecano_py.output.status import LAYOUT_VERSION

    layout = f.attrs.get("layout_version")
    if isinstance(layout, int | np.integer) and layout > LAYOUT_VERSION:
        f.close()   # its /state may mean what this program cannot tell: not continued
        raise OptionError(f"restart file {source} has result layout {layout}, newer than "
                          f"this program's ({LAYOUT_VERSION}); continue it with the "
                          f"{PROGRAM} version that wrote it")
    return f


def _written_steps(f, fields: dict) -> int:
    """How many leading steps of the open file ``f`` every field holds, written.

    A run killed (SIGKILL, power loss) while it wrote a block of steps can leave fields of
    unequal lengths, or every field grown over rows whose chunks never reached the disk
    (HDF5's fill value: zeros). The common length, less a tail of rows that cannot be a
    step (time not increasing, a quaternion not of unit length)."""
    count = min(int(f[p].shape[0]) for p in fields)
    if count == 0:
        return 0
    time = np.asarray(f["steps/time"][:count], dtype=float)
    rotation = f["nodes/rotation"] if "nodes/rotation" in fields else None

    def written(i: int) -> bool:
        if not math.isfinite(time[i]) or (i > 0 and time[i] <= time[i - 1]):
            return False
        if rotation is not None and rotation.shape[1]:
            norm = np.linalg.norm(np.asarray(rotation[i], dtype=float), axis=-1)
            return bool(np.all(np.abs(norm - 1.0) < 1e-6))
        return True

    while count > 0 and not written(count - 1):
        count -= 1
    return count


def _check_end(times: np.ndarray, deck, source: Path) -> None:
    """OptionError when the last of ``times`` (steps 0..K) lies past the end of ``deck``'s
    run: an earlier stored step already reached it, so step K is not one of that run's."""
    from mecano_py.solvers.static import load_levels

    a = deck.analysis
    end = a.end if a.type == "dynamic" else max(load_levels(a.steps, a.end, a.times))
    reached = np.flatnonzero(times[:-1] >= end - 1e-12 * max(1.0, abs(end)))
    if reached.size:
        k = times.shape[0] - 1
        raise OptionError(f"restart: step {k} of {source} (t = {times[-1]:.6g}) is past the "
                          f"deck's analysis end {end:g}; continue from a step up to "
                          f"{int(reached[0])} (--from-step) or raise analysis.end")


def load_restart(source: str | os.PathLike, step: int | None, deck, model, system,
                 fields: dict[str, tuple[tuple[int, ...], str]]) -> RestartPoint:
    """Read stored step ``step`` (None or -1: the last) of ``source`` back as a State.

    ``fields`` are the per-step fields the continuation writes (model and state ones);
    raises OptionError when the file cannot be continued with ``deck`` / ``model``.
    """
    from mecano_py import rotations as so3
    from mecano_py.elements.beam import BeamHistory, end_triads
    from mecano_py.state import State

    source = Path(source)
    dynamic = deck.analysis.type == "dynamic"
    with _open(source) as f:
        stored = f.attrs.get("deck", "")
        try:
            overrides = json.loads(f.attrs.get("overrides", "{}")) or None
        except (TypeError, ValueError):
            overrides = None
        check_same_model(stored.decode() if isinstance(stored, bytes) else str(stored),
                         deck, source, overrides)
        missing = [p for p in fields if p not in f]
        if missing:
            state = [p for p in missing if p.startswith("state/")]
            what = ("no restart state (`/state`; written by an older version?)" if state
                    else "other output fields")
            raise OptionError(f"restart file {source} has {what}: missing "
                              f"{', '.join('/' + p for p in missing[:4])}")
        for p, (shape, _) in fields.items():
            if tuple(f[p].shape[1:]) != tuple(shape):
                raise OptionError(f"restart file {source}: /{p} has per-step shape "
                                  f"{tuple(f[p].shape[1:])}, the model gives {tuple(shape)}")
        # a run killed while it wrote a block: fields of unequal lengths, rows never written
        count = _written_steps(f, fields)
        if count == 0:
            raise OptionError(f"restart file {source} holds no step")
        if step is not None and (isinstance(step, bool) or not hasattr(step, "__index__")):
            raise OptionError(f"restart: --from-step must be a whole step number, not {step!r}")
        k = count - 1 if step is None or step == -1 else operator.index(step)
        if not 0 <= k < count:
            raise OptionError(f"restart: --from-step {step} is out of range; {source} holds "
                              f"steps 0 .. {count - 1}")
        _check_end(f["steps/time"][:k + 1], deck, source)
        rows = {p: f[p][:k + 1] for p in fields}

    def at(path: str, i: int = k) -> np.ndarray:
        return np.array(rows[path][i])

    q = at("nodes/rotation")
    rot = so3.quat_to_matrix(q)
    histories = []
    for i, (group, _) in enumerate(model.groups):
        if group.formulation == "paper":
            histories.append(BeamHistory(at(f"state/history/{i}/rotation_gp"),
                                         at(f"state/history/{i}/curvature"),
                                         end_triads(group, rot)))
        else:
            histories.append(None)
    carry = {"force_scale": float(at("state/force_scale")), "index": k}
    if "state/controller" in fields:
        carry |= {key: at(f"state/{key}") for key in CONTROLLER_CARRY}
    if "state/global_error" in fields:
        from mecano_py.solvers.global_error import CARRY_KEYS

        carry |= {key: at(f"state/{key}") for key in CARRY_KEYS}
    if not dynamic:
        carry |= {"next_step": float(at("state/next_step")), "cuts": int(at("steps/cuts"))}
    state = State(float(at("steps/time")), at("nodes/position"), q, histories,
                  step=int(at("state/step")), carry=carry)
    if dynamic:
        state.velocity = np.concatenate([at("nodes/velocity"),
                                         at("nodes/angular_velocity_body")], axis=1)
        state.acceleration = at("state/acceleration")
        state.pseudo = at("state/pseudo")
    if model.joints is not None:
        state.multipliers = at("state/multipliers")
        state.joint_angle = at("state/joint_angle")
    previous = None
    if not dynamic and k > 0:   # the statics' secant predictor looks one increment back
        previous = State(float(at("steps/time", k - 1)), at("nodes/position", k - 1),
                         at("nodes/rotation", k - 1), histories)
    drive = float(at("energy/drive_work")) if "energy/drive_work" in rows else 0.0
    return RestartPoint(source, k, state, previous, rows,
                        float(at("energy/external_work")), drive)


def restore_recorder(recorder, system, point: RestartPoint) -> None:
    """Set a StepRecorder to where it stood after step K (its external-work sum)."""
    state = point.state
    ev = system.evaluate(state, state.time, with_tangent=False)
    ext = ev.external.reshape(-1, 6) - recorder._gravity_forces(state, ev)
    joint = recorder.joint_node_forces(ev)
    recorder._previous = (state.copy(), ext.copy(), None if joint is None else joint.copy())
    recorder.external_work = point.external_work
    recorder.drive_work = point.drive_work
    model = system.model
    if model.gravity and model.weight.size:
        # the gravity field's sum (recording.py): what `total` left out at K, 0 to the bit
        # for a constant gravity (the same sums in the same order), else to round-off
        rows, k = point.rows, point.step
        if "energy/total" in rows:
            recorder.field_work = float(
                rows["energy/kinetic"][k] + rows["energy/strain"][k]
                + rows["energy/potential"][k] - rows["energy/external_work"][k]
                - rows["energy/total"][k])
        recorder._field_step(model.weight, state.x, state.rotation_matrices(), ev.gravity)


def copy_rows(writer, point: RestartPoint) -> int:
    """Append the stored steps 0..K to ``writer``; returns how many."""
    count = point.step + 1
    for i in range(count):
        writer.append({p: values[i] for p, values in point.rows.items()})
    return count


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether paths ``a`` and ``b`` name one file: the same path once links are followed,
    or another name of it (a hard link, a bind mount), which writing ``a`` would overwrite."""
    if Path(a).resolve() == Path(b).resolve():
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:     # one of them does not exist (yet): not the same file
        return False


def restart_output(source: str | os.PathLike, output: str | os.PathLike | None,
                   in_place: bool) -> Path:
    """Where a restart of ``source`` writes: ``output``; with ``in_place`` the restart file
    itself (replaced when the run ends); by default ``OUT.restart.h5`` beside ``OUT.h5``."""
    source = Path(source)
    if in_place:
        if output is not None and not same_file(output, source):
            raise OptionError(f"--in-place writes {source} itself; do not also give -o {output}")
        return source
    if output is not None:
        target = Path(output)
    else:
        target = source.with_name(source.stem + ".restart" + (source.suffix or ".h5"))
    if not target.parent.exists():
        raise OptionError(f"output folder {target.parent} does not exist")
    return target


class InPlace:
    """Continue into the restart file itself, safely.

    The continuation is written to a temporary file in the same folder, and renamed over
    the original when the run ends (whatever its status); until then the original is
    untouched, and held open with an exclusive HDF5 lock so that no other run writes it.
    A hard kill leaves the original as it was (and the temporary file beside it).
    """

    def __init__(self, source: str | os.PathLike) -> None:
        from mecano_py.output.hdf5 import _WRITE_LOCKING, _is_in_use_error, _open_h5

        # a symbolic link: the file it names is replaced, the link stays a link
        self.source = Path(os.path.realpath(source))
        self.temporary = self.source.with_name(f".{self.source.name}.restart-{os.getpid()}.h5")
        # set by finish() when the original is kept: (what to tell the user, its steps)
        self.kept: tuple[str, int] | None = None
        try:
            self._guard = _open_h5(self.source, "r+", _WRITE_LOCKING)
        except OSError as exc:
            if _is_in_use_error(exc):
                raise OptionError(f"restart file {self.source} is in use by another run"
                                  ) from None
            raise OptionError(f"cannot open {self.source} for writing: {exc}") from None

    def finish(self, status: str = "completed") -> None:
        """Rename the continuation over the original and release the lock. A run that did
        not complete (Ctrl-C, divergence, a failure) and stored no more steps than the
        original keeps the original: its steps are the continuation's and more."""
        try:
            if self.temporary.exists():
                stored = self._stored(None)
                if status != "completed" and stored >= self._stored(self.temporary):
                    self.temporary.unlink()
                    self.kept = (f"{self.source} was left as it was: the continuation stored "
                                 f"no more steps than its {stored}", stored)
                else:
                    os.replace(self.temporary, self.source)
        finally:
            self._guard.close()

    def _stored(self, path: Path | None) -> int:
        """Steps stored in ``path`` (None: the original), -1 where it cannot be read."""
        import h5py

        try:
            if path is None:
                return int(self._guard["steps/time"].shape[0])
            with h5py.File(path, "r", locking=False) as f:
                return int(f["steps/time"].shape[0])
        except (OSError, KeyError):
            return -1

    def abandon(self) -> None:
        """Keep the original (the continuation could not even start)."""
        self._guard.close()
        self.temporary.unlink(missing_ok=True)
