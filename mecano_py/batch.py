"""Batches and parameter sweeps: many cases (deck + overrides + output file) run in parallel.

A :class:`Case` is one run: a deck path, its overrides (``--set`` key -> YAML text) and the
output file. :func:`run_cases` runs them in worker processes (a local
``ProcessPoolExecutor`` with the ``forkserver`` start method where available, else
``spawn``), or on an existing ``dask.distributed`` cluster, and returns one
:class:`CaseResult` each, in the order of the cases, whatever happened: a deck error, a
divergence, an exception or a worker process that died (``os._exit``, SIGKILL, a crash in a
C library) marks that case ``failed`` with its reason, and the others go on. A worker crash
breaks a local pool; the cases it had not finished are then run again, each in a process
of its own, so that the crash is pinned on the case that causes it.

:func:`write_index` writes ``index.csv`` and ``index.h5``: one row per case with the deck,
overrides, output file, status, message, wall time, steps, Newton iterations and the final
values of chosen result quantities (:func:`parse_quantity`). The command-line front ends are
``mecano batch`` and ``mecano sweep`` (docs/batch.md).
"""

from __future__ import annotations

import csv
import glob
import itertools
import json
import math
import multiprocessing
import os
import re
import signal
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import (
    FIRST_COMPLETED,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
    as_completed,
    wait,
)
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mecano_py.errors import MecanoError, OptionError

__all__ = ["Case", "CaseResult", "Quantity", "batch_cases", "index_paths", "parse_quantity",
           "read_table", "run_case", "run_cases", "sweep_cases", "validate_cases",
           "write_index"]

STATUSES = ("completed", "diverged", "interrupted", "failed", "not run")
NODE_FIELDS = ("position", "rotation", "velocity", "angular_velocity", "angular_velocity_body")
COMPONENTS = {"x": 0, "y": 1, "z": 2}
QUAT_COMPONENTS = {"w": 0, "x": 1, "y": 2, "z": 3}
#: modules the forkserver imports once, so that each worker starts in milliseconds
PRELOAD = ["mecano_py.batch", "mecano_py.api", "mecano_py.assembly", "mecano_py.output.hdf5",
           "mecano_py.recording", "mecano_py.state", "mecano_py.solvers.static",
           "mecano_py.solvers.dynamic", "h5py"]


# ----------------------------------------------------------------------------------------------
# cases
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """One run: ``deck`` (a path), ``overrides`` (key -> YAML text) and ``output`` (the result
    file; None: where the deck's own output setting puts it). ``name`` labels it."""

    deck: str
    overrides: tuple[tuple[str, str], ...] = ()
    output: str | None = None
    name: str = ""

    @property
    def settings(self) -> dict[str, str]:
        return dict(self.overrides)


@dataclass
class CaseResult:
    """How one case ended. ``quantities`` maps a quantity to its final values (flattened;
    empty when the case produced no file); ``steps`` counts stored steps (initial included)."""

    case: Case
    status: str
    message: str = ""
    output: str = ""
    wall_time: float = 0.0
    steps: int = 0
    iterations: int = 0
    final_time: float = math.nan
    quantities: dict[str, list[float]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "completed"


def _failed(case: Case, message: str, *, output: str = "", wall_time: float = 0.0,
            status: str = "failed") -> CaseResult:
    return CaseResult(case=case, status=status, message=message,
                      output=output or (case.output or ""), wall_time=wall_time)


def expand_decks(patterns: Sequence[str]) -> list[str]:
    """Deck paths from glob patterns and/or paths, in the given order, sorted within each
    pattern, without repeats. A pattern that matches nothing is an OptionError."""
    decks: list[str] = []
    for pattern in patterns:
        if glob.has_magic(pattern):
            found = sorted(p for p in glob.glob(pattern, recursive=True) if Path(p).is_file())
            if not found:
                raise OptionError(f"no deck matches `{pattern}`")
        else:
            if not Path(pattern).is_file():
                raise OptionError(f"deck file not found: {pattern}")
            found = [pattern]
        for p in found:
            p = os.path.abspath(p)
            if p not in decks:
                decks.append(p)
    return decks


def batch_cases(patterns: Sequence[str], overrides: Mapping[str, str] | None = None
                ) -> list[Case]:
    """One case per deck matched by ``patterns``, each with the same ``overrides``; output
    files where each deck's own output setting puts them."""
    settings = tuple((overrides or {}).items())
    return [Case(deck=d, overrides=settings, name=Path(d).stem) for d in expand_decks(patterns)]


def read_table(path: str | Path) -> list[dict[str, str]]:
    """The combinations of a sweep table: a CSV file whose header is the override keys and
    whose rows are the values (YAML text; quote a value that holds commas)."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as err:
        raise OptionError(f"cannot read the sweep table {path}: {err}") from None
    except (UnicodeDecodeError, csv.Error) as err:
        raise OptionError(f"sweep table {path}: not a UTF-8 CSV file ({err})") from None
    rows = [r for r in rows if any(c.strip() for c in r)
            and not r[0].lstrip().startswith("#")]
    if len(rows) < 2:
        raise OptionError(f"sweep table {path}: expected a header of override keys and at "
                          "least one row of values")
    header = [h.strip() for h in rows[0]]
    if any(not h for h in header) or len(set(header)) != len(header):
        raise OptionError(f"sweep table {path}: empty or repeated key in the header")
    out = []
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise OptionError(f"sweep table {path}, row {i}: {len(row)} values for "
                              f"{len(header)} keys")
        out.append({k: v.strip() for k, v in zip(header, row, strict=True)})
    return out


_UNSAFE = re.compile(r"[^A-Za-z0-9.+-]+")


def _label(value: str) -> str:
    text = _UNSAFE.sub("_", value).strip("_")
    return text or "_"


def case_names(stem: str, combos: Sequence[Mapping[str, str]]) -> list[str]:
    """File-name stems that encode each combination: ``deck__elements=8__step=0.01``.

    Only the keys whose value varies are shown (all of them if none varies), each by its
    last part unless two of the keys share it; values are reduced to ``[A-Za-z0-9.+-_]``; a stem
    that would repeat gets ``__2``, ``__3``, ...
    """
    keys = list(dict.fromkeys(k for c in combos for k in c))
    varying = [k for k in keys if len({c.get(k) for c in combos}) > 1] or keys
    last = [k.split(".")[-1] for k in keys]
    shown = {k: (t if last.count(t) == 1 else k) for k, t in zip(keys, last, strict=True)}
    names: list[str] = []
    for combo in combos:
        parts = [f"{shown[k]}={_label(combo[k])}" for k in varying if k in combo]
        name = "__".join([stem, *parts])
        base, n = name, 1
        while name in names:
            n += 1
            name = f"{base}__{n}"
        names.append(name)
    return names


def sweep_cases(deck: str | Path, sets: Mapping[str, Sequence[str]], *,
                table: Sequence[Mapping[str, str]] = (), output_dir: str | Path | None = None
                ) -> list[Case]:
    """The cases of a sweep over one deck: every row of ``table`` (or one empty row) times the
    cartesian product of the values in ``sets`` (key -> values, e.g. ``{"beams.arm.elements":
    ["8", "16"]}``). Outputs go to ``output_dir`` (default: where the deck's output would go),
    named by :func:`case_names`."""
    from mecano_py import api

    path = os.path.abspath(deck)
    rows = list(table) or [{}]
    clash = [k for k in sets if any(k in r for r in rows)]
    if clash:
        raise OptionError(f"--set {clash[0]} is also a column of the sweep table")
    keys = list(sets)
    combos = [{**row, **dict(zip(keys, values, strict=True))}
              for row in rows for values in itertools.product(*(sets[k] for k in keys))]
    if output_dir is None:
        try:
            folder = api.output_path(api.load_deck(path)).parent
        except MecanoError:
            folder = Path(path).parent      # a broken deck: each case will say why
    else:
        folder = Path(output_dir)
    names = case_names(Path(path).stem, combos)
    return [Case(deck=path, overrides=tuple(c.items()), name=n,
                 output=os.path.abspath(folder / f"{n}.h5"))
            for c, n in zip(combos, names, strict=True)]


def validate_cases(cases: Sequence[Case], *, create: str | Path | None = None,
                   reserved: Sequence[str | Path] = ()) -> dict[int, CaseResult]:
    """Read every case's deck with its overrides before anything runs.

    An override error (:class:`~mecano_py.deck.OverrideError`: unknown key, bad value) and two
    cases with the same output file raise (nothing is run or written); a case whose deck is
    broken for other reasons is returned as a ``failed`` result (index -> result), to be
    listed. The folder ``create`` (a sweep's ``--output-dir``) is made once the overrides
    are known to be valid. No case may write one of the files ``reserved`` (the index), nor
    may those be a deck.
    """
    from mecano_py import api
    from mecano_py.deck import OverrideError

    failed: dict[int, CaseResult] = {}
    decks = {}
    for i, case in enumerate(cases):
        try:
            decks[i] = api.load_deck(case.deck, overrides=case.settings)
        except OverrideError:
            raise
        except MecanoError as err:
            failed[i] = _failed(case, str(err))
    targets: dict[str, int] = {}
    for i in decks:
        key = os.path.realpath(cases[i].output) if cases[i].output else None
        if key is not None and key in targets:
            raise OptionError(f"cases `{cases[targets[key]].name}` and `{cases[i].name}` would "
                              f"both write {cases[i].output}; give them different outputs")
        if key is not None:
            targets[key] = i
    if create is not None:
        try:
            Path(create).mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OptionError(f"cannot create the output folder {create}: {err}") from None
    outputs: dict[str, int] = {}
    for i, deck in decks.items():
        case = cases[i]
        try:
            target = str(api.output_path(deck, case.output))
        except MecanoError as err:
            failed[i] = _failed(case, str(err))
            continue
        key = os.path.realpath(target)
        if key in outputs:
            other = cases[outputs[key]]
            raise OptionError(f"cases `{other.name}` and `{case.name}` would both write "
                              f"{target}; give them different output files")
        outputs[key] = i
    decks_at = {os.path.realpath(c.deck): c for c in cases}
    for key, i in outputs.items():
        if key in decks_at and decks_at[key] is not cases[i]:  # itself: `run` says so
            raise OptionError(f"case `{cases[i].name}` would write its results onto the deck "
                              f"{decks_at[key].deck} of case `{decks_at[key].name}`")
    for path in reserved:
        key = os.path.realpath(path)
        if key in outputs:
            raise OptionError(f"the index file {path} would overwrite the results of case "
                              f"`{cases[outputs[key]].name}`; choose another --index")
        if key in decks_at:
            raise OptionError(f"the index file {path} would overwrite the deck "
                              f"{decks_at[key].deck}; choose another --index")
    return failed


# ----------------------------------------------------------------------------------------------
# result quantities
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Quantity:
    """A result quantity whose final value goes to the index: ``text`` as given, the dataset
    ``path``, the ``group``/``name`` of the entity whose row is taken, and a component."""

    text: str
    path: str
    group: str = ""          # "nodes" or "supports": the row is that entity's; "" whole
    name: str = ""
    component: int | None = None


def parse_quantity(text: str) -> Quantity:
    """Read a quantity: ``node:NAME.FIELD[.x|y|z]`` (``FIELD`` one of position, rotation,
    velocity, angular_velocity, angular_velocity_body; ``node:tip.z`` is the position's z),
    ``joint:NAME.FIELD`` (angle, travel, reaction), ``support:NODE.reaction``,
    ``energy:KIND`` or ``energy.KIND``, ``momentum:linear``, or a dataset path such as
    ``steps/time``. Values are those of the last stored step. OptionError if malformed."""
    q = text.strip()
    bad = OptionError(f"--quantity {text}: expected node:NAME.FIELD, joint:NAME.FIELD, "
                      "support:NODE.reaction, energy:KIND or a dataset path like steps/time")
    kind, colon, rest = q.partition(":")
    if not colon:
        if "/" in q:
            return Quantity(q, q.strip("/"))
        kind, dot, rest = q.partition(".")
        if not dot or kind not in ("energy", "momentum", "steps"):
            raise bad
    if not rest:
        raise bad
    if kind in ("energy", "momentum", "steps"):
        return Quantity(q, f"{kind}/{rest}")
    if kind == "node":
        parts = rest.split(".")
        comp = None
        if len(parts) >= 2 and parts[-1] in QUAT_COMPONENTS and parts[-1] not in NODE_FIELDS:
            letter = parts.pop()
            if parts[-1] in NODE_FIELDS and len(parts) >= 2:
                fld = parts.pop()
            else:
                fld = "position"
            table = QUAT_COMPONENTS if fld == "rotation" else COMPONENTS
            if letter not in table:
                raise OptionError(f"--quantity {text}: no component `{letter}` for {fld}")
            comp = table[letter]
        elif len(parts) >= 2 and parts[-1] in NODE_FIELDS:
            fld = parts.pop()
        else:
            raise OptionError(f"--quantity {text}: expected node:NAME.FIELD with FIELD one of "
                              f"{', '.join(NODE_FIELDS)} (optionally .x, .y, .z)")
        return Quantity(q, f"nodes/{fld}", "nodes", ".".join(parts), comp)
    if kind == "joint":
        name, dot, fld = rest.rpartition(".")
        if not dot or not name or not fld:
            raise bad
        return Quantity(q, f"joints/{name}/{fld}")
    if kind == "support":
        name, dot, fld = rest.rpartition(".")
        if fld != "reaction" or not name:
            raise OptionError(f"--quantity {text}: expected support:NODE.reaction")
        return Quantity(q, "supports/reaction", "supports", name)
    raise bad


def final_values(path: str | Path, quantities: Sequence[Quantity]
                 ) -> tuple[dict[str, list[float]], list[str], float]:
    """The last stored values of ``quantities`` in the result file ``path`` (flattened), the
    problems met (unknown names: that quantity is left out), and the final time."""
    import h5py

    values: dict[str, list[float]] = {}
    problems: list[str] = []
    with h5py.File(path, "r", locking=False) as f:
        times = f["steps/time"]
        if len(times) == 0:
            return values, problems, math.nan
        final_time = float(times[-1])
        for q in quantities:
            if q.path not in f:
                problems.append(f"{q.text}: no dataset {q.path} in the file")
                continue
            data = f[q.path]
            if data.shape[:1] != times.shape:
                problems.append(f"{q.text}: {q.path} is not a time history")
                continue
            row = np.asarray(data[-1], dtype=float)
            if q.group:
                names = list(f["model/nodes/name"].asstr()[()])
                if q.name not in names:
                    problems.append(f"{q.text}: no node `{q.name}`")
                    continue
                index = names.index(q.name)
                if q.group == "supports":
                    supported = [int(i) for i in f["model/supports/node"][()]]
                    if index not in supported:
                        problems.append(f"{q.text}: node `{q.name}` has no support")
                        continue
                    index = supported.index(index)
                row = row[index]
            if q.component is not None:
                row = row[q.component]
            values[q.text] = [float(v) for v in np.ravel(row)]
    return values, problems, final_time


# ----------------------------------------------------------------------------------------------
# running one case (in a worker)
# ----------------------------------------------------------------------------------------------

def run_case(case: Case, quantities: Sequence[Quantity] = ()) -> CaseResult:
    """Load, build and solve one case (no progress output) and read its final quantities.

    Never raises for a bad deck or a failed run: those come back as a ``failed``,
    ``diverged`` or ``interrupted`` result with the message.
    """
    from mecano_py import api

    start = time.perf_counter()
    target = ""
    result = None
    solving = False
    previous = None
    if threading.current_thread() is threading.main_thread():
        # SIGTERM (how a stopped batch ends its workers) closes the file as Ctrl-C does
        previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        deck = api.load_deck(case.deck, overrides=case.settings)
        model = api.build_model(deck)
        target = str(api.output_path(deck, case.output))
        solving = True
        result = api.solve(model, deck, output=target, progress=None)
        # a completed run's doubts (monitor.py, the controller, the scheme) go in the index,
        # as they go in its file's message: a batch prints nothing per case
        status, message = result.status, result.message or "; ".join(
            f"warning: {w}" for w in result.warnings)
    except MecanoError as err:
        status, message, solving = "failed", str(err), False
    except KeyboardInterrupt as err:
        status, message = "interrupted", str(err) or "interrupted"
    except Exception as err:  # a defect: report it on the case, go on with the others
        status, message = "failed", f"internal failure ({type(err).__name__}: {err})"
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    out = CaseResult(case=case, status=status, message=message, output=target,
                     wall_time=time.perf_counter() - start)
    if result is not None:
        out.steps, out.iterations = result.steps, result.iterations
    if not solving:
        return out
    try:
        # a run stopped by Ctrl-C or an exception still has its converged steps in the file
        if result is None:
            out.steps, out.iterations = _stored(target, status)
        if out.steps:
            out.quantities, problems, out.final_time = final_values(target, quantities)
        else:
            problems = []
    except (OSError, KeyError) as err:
        problems = [f"cannot read the quantities: {err}"]
    if problems:
        out.message = "; ".join(filter(None, [out.message, *problems]))
    return out


def _stored(path: str, status: str) -> tuple[int, int]:
    """Stored steps and their Newton iterations in the file of a run that ended with
    ``status`` (0, 0 if the file is not that run's)."""
    import h5py

    if not (os.path.exists(path) and h5py.is_hdf5(path)):
        return 0, 0
    with h5py.File(path, "r", locking=False) as f:
        if f.attrs.get("status") != status or "steps/time" not in f:
            return 0, 0
        iterations = int(f["steps/iterations"][()].sum()) if "steps/iterations" in f else 0
        return len(f["steps/time"]), iterations


Runner = Callable[[Case, Sequence[Quantity]], CaseResult]


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"terminated by signal {signum}")


def _isolated_entry(conn, runner: Runner, case: Case, quantities: Sequence[Quantity]) -> None:
    try:
        result = runner(case, quantities)
    except BaseException as err:  # noqa: B036 - report anything, the parent decides
        result = _failed(case, f"internal failure ({type(err).__name__}: {err})")
    conn.send(result)
    conn.close()


def _exit_reason(code: int | None) -> str:
    if code is None:
        return "worker process did not end"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"worker process crashed (killed by {name})"
    return f"worker process crashed (exit code {code})"


#: serialises Process.start() and the reading of an exit status across the threads of
#: _run_isolated. A forkserver child's status is 8 bytes that the server writes once on the
#: process's sentinel pipe, and Popen.poll() reads them without a lock; start() polls every
#: live child (multiprocessing.process._cleanup). Two threads polling one process at once:
#: one reads the status, the other reads EOF and stores 255 ("exit code 255" for a worker
#: killed by SIGKILL). With the spawn method the loser of the race gets ECHILD from waitpid.
_STATUS_LOCK = threading.Lock()
#: the live processes of _run_isolated, for _stop_isolated when the batch is stopped
_ISOLATED: set = set()


def _run_isolated(ctx, runner: Runner, case: Case, quantities: Sequence[Quantity]
                  ) -> CaseResult:
    """Run one case in a process of its own; a process that dies is reported as such."""
    from multiprocessing.connection import wait as wait_ready

    start = time.perf_counter()
    receiver, sender = ctx.Pipe(duplex=False)
    process = ctx.Process(target=_isolated_entry, args=(sender, runner, case, quantities))
    with _STATUS_LOCK:
        process.start()
        _ISOLATED.add(process)
    sender.close()
    try:
        result = receiver.recv()
    except EOFError:
        result = None
    finally:
        receiver.close()
    wait_ready([process.sentinel])   # the process has ended (its status is ready): no read
    with _STATUS_LOCK:               # one reader at a time (see _STATUS_LOCK)
        process.join()
        code = process.exitcode
        _ISOLATED.discard(process)
    if result is None:
        return _failed(case, _exit_reason(code), wall_time=time.perf_counter() - start)
    return result


def _stop_isolated(grace: float = 5.0) -> None:
    """Stop the processes of _run_isolated on Ctrl-C / SIGTERM: SIGTERM (a run then closes
    its file as ``interrupted`` and reports so), SIGKILL after ``grace`` seconds."""
    with _STATUS_LOCK:
        processes = list(_ISOLATED)
    for p in processes:
        if p.pid is not None:
            try:
                os.kill(p.pid, signal.SIGTERM)
            except OSError:
                pass
    from multiprocessing.connection import wait as wait_ready

    deadline = time.monotonic() + grace
    for p in processes:          # the sentinel, not join(): its thread reads the status
        if not wait_ready([p.sentinel], max(0.0, deadline - time.monotonic())):
            try:
                os.kill(p.pid, signal.SIGKILL)
            except OSError:
                pass


def _outcome(case: Case, fut) -> CaseResult:
    """The result of a finished pool future; an exception (the runner raised, or the case
    cannot be pickled) is a ``failed`` result."""
    try:
        return fut.result()
    except Exception as err:
        return _failed(case, f"internal failure ({type(err).__name__}: {err})")


def _context():
    """The multiprocessing context of the local pool: forkserver (workers fork from a server
    that imported the program once) where the platform has it, else spawn."""
    methods = multiprocessing.get_all_start_methods()
    if "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)
        return ctx
    return multiprocessing.get_context("spawn")


def _stop(pool: ProcessPoolExecutor, grace: float = 5.0) -> None:
    """Stop a pool on Ctrl-C / SIGTERM: cancel what has not started, send SIGTERM to the
    workers (a run then closes its file with status ``interrupted``), kill the ones still
    alive after ``grace`` seconds."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive() and p.pid is not None:
            try:
                os.kill(p.pid, signal.SIGTERM)
            except OSError:
                pass
    deadline = time.monotonic() + grace
    for p in processes:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()


def _run_local(cases: Sequence[Case], todo: Sequence[int], quantities: Sequence[Quantity],
               jobs: int, runner: Runner, done: Callable[[int, CaseResult], None]) -> None:
    ctx = _context()
    pool = ProcessPoolExecutor(max_workers=max(1, min(jobs, len(todo))), mp_context=ctx)
    futures = {}
    finished: set[int] = set()
    broken = False
    try:
        # all workers first: a pool starting a worker in submit() while another dies can
        # lose it (never stopped: it hangs the shutdown) or pass a closed queue to it (EBADF)
        launch = getattr(pool, "_launch_processes", None)    # CPython 3.10 to 3.13 have it
        if launch is not None:
            launch()
        for i in todo:
            try:
                futures[pool.submit(runner, cases[i], quantities)] = i
            except BrokenProcessPool:    # a worker died while the cases were being queued
                broken = True
                break
        pending = set() if broken else set(futures)
        while pending and not broken:
            ready, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            for fut in ready:
                if isinstance(fut.exception(), BrokenProcessPool):
                    broken = True
                    break
                i = futures[fut]
                finished.add(i)
                done(i, _outcome(cases[i], fut))
            # a broken pool ends no more futures (one queued as it broke may never end)
            broken = broken or bool(getattr(pool, "_broken", False))
    except BaseException:
        _stop(pool)
        for fut, i in futures.items():     # the runs stopped by _stop: their own status
            if i not in finished and fut.done() and not fut.cancelled() \
                    and fut.exception() is None:
                done(i, fut.result())
        raise
    if not broken:
        pool.shutdown(wait=True)
        return
    # A worker died and took the pool down. The pool may have lost a worker it was starting
    # meanwhile (never stopped: shutdown(wait=True) would wait for it forever) and a case
    # queued meanwhile (its future never ends): stop every worker and keep what had finished.
    _stop(pool)
    for fut, i in futures.items():
        if i not in finished and fut.done() and not fut.cancelled() \
                and not isinstance(fut.exception(), BrokenProcessPool):
            finished.add(i)
            done(i, _outcome(cases[i], fut))
    unresolved = [i for i in todo if i not in finished]
    # run what did not finish one case per process, so that a crash is pinned on the case
    # that causes it and the others complete
    threads = ThreadPoolExecutor(max_workers=max(1, min(jobs, len(unresolved))))
    futures = {threads.submit(_run_isolated, ctx, runner, cases[i], quantities): i
               for i in sorted(unresolved)}
    try:
        for fut in as_completed(futures):
            finished.add(futures[fut])
            done(futures[fut], fut.result())
    except BaseException:      # Ctrl-C / SIGTERM: stop the runs, list what they closed as
        threads.shutdown(wait=False, cancel_futures=True)
        _stop_isolated()
        threads.shutdown(wait=True)
        for fut, i in futures.items():
            if i not in finished and fut.done() and not fut.cancelled() \
                    and fut.exception() is None:
                done(i, fut.result())
        raise
    threads.shutdown(wait=True)


def _check_scheduler_file(path: str | Path) -> None:
    """OptionError unless ``path`` is a dask scheduler file: JSON with an ``address``."""
    where = f"--scheduler-file {path}"
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise OptionError(f"{where}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise OptionError(f"{where}: cannot read it: {exc}") from None
    try:
        info = json.loads(text)
    except ValueError:
        raise OptionError(f"{where}: not JSON (a dask scheduler file holds "
                          '{"address": "tcp://HOST:PORT", ...})') from None
    address = info.get("address") if isinstance(info, dict) else None
    if not isinstance(address, str) or "://" not in address:
        raise OptionError(f'{where}: no "address": "tcp://HOST:PORT" entry')


def _run_dask(cases: Sequence[Case], todo: Sequence[int], quantities: Sequence[Quantity],
              runner: Runner, done: Callable[[int, CaseResult], None], *,
              scheduler: str | None, scheduler_file: str | None) -> None:
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise OptionError("--scheduler needs dask.distributed: pip install "
                          "'mecano_py[cluster]'") from None
    if scheduler_file is not None:
        _check_scheduler_file(scheduler_file)    # dask waits forever for a missing file
    try:
        if scheduler_file is not None:
            client = Client(scheduler_file=str(scheduler_file), timeout="20s")
        else:
            client = Client(scheduler, timeout="20s")
    except (OSError, TimeoutError, ValueError) as err:
        where = scheduler_file or scheduler
        raise OptionError(f"cannot connect to the dask scheduler {where}: {err}") from None
    futures = {}
    try:
        futures = {client.submit(runner, cases[i], quantities, pure=False,
                                 key=f"mecano-case-{i}-{os.getpid()}-{time.time_ns()}"): i
                   for i in todo}
        for fut in dask_completed(list(futures)):
            i = futures[fut]
            try:
                result = fut.result()
                fut.release()      # forgotten by the scheduler: never recomputed
            except Exception as err:  # KilledWorker (a crashing case), lost connection ...
                name = type(err).__name__
                why = ("worker process crashed (dask KilledWorker)" if name == "KilledWorker"
                       else f"{name}: {err}")
                result = _failed(cases[i], why)
            done(i, result)
    except BaseException:
        client.cancel(list(futures))
        raise
    finally:
        client.close()


def run_cases(cases: Sequence[Case], *, jobs: int | None = None,
              quantities: Sequence[Quantity] = (), scheduler: str | None = None,
              scheduler_file: str | Path | None = None, runner: Runner = run_case,
              progress: Callable[[int, int, CaseResult], None] | None = None,
              skip: Mapping[int, CaseResult] | None = None) -> list[CaseResult]:
    """Run ``cases`` and return their results in order.

    ``jobs`` worker processes (default: the number of CPUs) on this machine, or the
    ``dask.distributed`` cluster at ``scheduler`` (``tcp://HOST:8786``) or described by
    ``scheduler_file``; paths must then be visible to the workers (a shared file system).
    ``skip`` holds results already known (e.g. decks that failed validation): those cases are
    not run. ``progress(done, total, result)`` is called as each case ends. ``runner`` runs
    one case in a worker (a module-level function, for pickling). Ctrl-C stops the batch:
    the cases not finished are returned as ``interrupted`` / ``not run``.
    """
    results: list[CaseResult | None] = [None] * len(cases)
    count = 0

    def done(i: int, result: CaseResult) -> None:
        nonlocal count
        results[i] = result
        count += 1
        if progress is not None:
            progress(count, len(cases), result)

    for i, result in (skip or {}).items():
        done(i, result)
    todo = [i for i in range(len(cases)) if results[i] is None]
    cases = [_absolute(c) for c in cases]
    try:
        if todo and (scheduler is not None or scheduler_file is not None):
            _run_dask(cases, todo, quantities, runner, done, scheduler=scheduler,
                      scheduler_file=None if scheduler_file is None else str(scheduler_file))
        elif todo:
            _run_local(cases, todo, quantities, jobs or os.cpu_count() or 1, runner, done)
    except KeyboardInterrupt:
        for i, r in enumerate(results):
            if r is None:
                results[i] = _failed(cases[i], "the batch was interrupted", status="not run")
        raise BatchInterrupted([r for r in results if r is not None]) from None
    return [r for r in results if r is not None]


def _absolute(case: Case) -> Case:
    """``case`` with absolute deck and output paths (workers may run elsewhere)."""
    return Case(deck=os.path.abspath(case.deck), overrides=case.overrides,
                output=None if case.output is None else os.path.abspath(case.output),
                name=case.name or Path(case.deck).stem)


class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C during a batch; ``results`` has every case, finished or not."""

    def __init__(self, results: list[CaseResult]) -> None:
        super().__init__("the batch was interrupted")
        self.results = results


# ----------------------------------------------------------------------------------------------
# the index
# ----------------------------------------------------------------------------------------------

def index_paths(index: str | Path | None, *, check: bool = True) -> tuple[Path, Path]:
    """Where the index goes: ``index.csv`` and ``index.h5`` in the current folder, in the
    folder ``index`` if it is one (or ends with a slash), else ``index`` with the suffixes
    ``.csv`` and ``.h5``."""
    if index is None:
        base = Path.cwd() / "index"
    else:
        p = Path(index)
        if p.is_dir() or str(index).endswith(("/", os.sep)):
            base = p / "index"
        else:
            base = p.with_suffix("") if p.suffix in (".csv", ".h5") else p
    if check and not base.parent.exists():
        raise OptionError(f"index folder {base.parent} does not exist")
    paths = base.with_name(base.name + ".csv"), base.with_name(base.name + ".h5")
    for path in paths:
        if path.is_dir():
            raise OptionError(f"index file {path} is a folder; choose another --index")
    return paths


def _columns(results: Sequence[CaseResult], quantities: Sequence[Quantity]
             ) -> tuple[list[str], dict[str, int]]:
    keys = list(dict.fromkeys(k for r in results for k, _ in r.case.overrides))
    sizes = {}
    for q in quantities:
        sizes[q.text] = max((len(r.quantities.get(q.text, [])) for r in results), default=0)
    return keys, sizes


def write_index(results: Sequence[CaseResult], quantities: Sequence[Quantity],
                index: str | Path | None = None) -> tuple[Path, Path]:
    """Write the index of a batch, one row per case, as CSV and HDF5; returns both paths.

    Columns: case, deck, overrides (JSON), one ``set:KEY`` column per override key, output,
    status, message, wall_time (s), steps (stored, initial state included), iterations
    (Newton, whole run), final_time, then each quantity's final values (``NAME`` for a
    scalar, ``NAME[i]`` per component; empty / NaN when the case has none). index.h5 holds
    the same columns as datasets under ``/cases`` and ``/quantities`` (see docs/batch.md).
    Both are written to a temporary name and renamed, so a reader never sees half an index.
    """
    import h5py

    csv_path, h5_path = index_paths(index)
    keys, sizes = _columns(results, quantities)
    rows = []
    for r in results:
        settings = r.case.settings
        row = {"case": r.case.name, "deck": r.case.deck, "overrides": json.dumps(settings),
               **{f"set:{k}": settings.get(k, "") for k in keys}, "output": r.output,
               "status": r.status, "message": r.message, "wall_time": f"{r.wall_time:.6g}",
               "steps": r.steps, "iterations": r.iterations,
               "final_time": "" if math.isnan(r.final_time) else repr(r.final_time)}
        for q in quantities:
            v = r.quantities.get(q.text, [])
            if sizes[q.text] == 1:
                row[q.text] = repr(v[0]) if v else ""
            else:
                for j in range(sizes[q.text]):
                    row[f"{q.text}[{j}]"] = repr(v[j]) if j < len(v) else ""
        rows.append(row)
    header = ["case", "deck", "overrides", *(f"set:{k}" for k in keys), "output", "status",
              "message", "wall_time", "steps", "iterations", "final_time"]
    for q in quantities:
        header += [q.text] if sizes[q.text] == 1 else [f"{q.text}[{j}]"
                                                       for j in range(sizes[q.text])]
    from mecano_py.output.files import replaced_atomically

    with replaced_atomically(csv_path) as tmp, \
            open(tmp, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=header)
        writer.writeheader()
        writer.writerows(rows)

    text = h5py.string_dtype()
    with replaced_atomically(h5_path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["program"] = "mecano_py"
        f.attrs["kind"] = "batch index"
        f.attrs["cases"] = len(results)
        f.attrs["failed"] = sum(not r.ok for r in results)
        g = f.create_group("cases")
        for name, values in (("case", [r.case.name for r in results]),
                             ("deck", [r.case.deck for r in results]),
                             ("overrides", [json.dumps(r.case.settings) for r in results]),
                             ("output", [r.output for r in results]),
                             ("status", [r.status for r in results]),
                             ("message", [r.message for r in results])):
            g.create_dataset(name, data=np.array(values, dtype=object), dtype=text)
        g.create_dataset("wall_time", data=np.array([r.wall_time for r in results], float))
        g.create_dataset("steps", data=np.array([r.steps for r in results], np.int64))
        g.create_dataset("iterations", data=np.array([r.iterations for r in results], np.int64))
        g.create_dataset("final_time", data=np.array([r.final_time for r in results], float))
        s = f.create_group("settings")
        for k in keys:
            d = s.create_dataset(k.replace("/", "|"), data=np.array(
                [r.case.settings.get(k, "") for r in results], dtype=object), dtype=text)
            d.attrs["key"] = k
        qg = f.create_group("quantities")
        for q in quantities:
            n = sizes[q.text]
            data = np.full((len(results), n), np.nan)
            for i, r in enumerate(results):
                v = r.quantities.get(q.text, [])
                data[i, :len(v)] = v
            d = qg.create_dataset(q.text.replace("/", "|"), data=data[:, 0] if n == 1 else data)
            d.attrs["quantity"] = q.text
    return csv_path, h5_path


# ----------------------------------------------------------------------------------------------
# the command-line front end (cli.py only parses the options)
# ----------------------------------------------------------------------------------------------

def sweep_sets(items: Iterable[str]) -> dict[str, list[str]]:
    """``--set KEY=V1,V2,...`` options -> ``{KEY: [V1, V2, ...]}`` (commas inside brackets or
    quotes do not split)."""
    from mecano_py.deck.overrides import parse_assignment, split_values

    sets: dict[str, list[str]] = {}
    for item in items:
        key, text = parse_assignment(item)
        if key in sets:
            raise OptionError(f"--set {key} given twice")
        sets[key] = split_values(text)
    return sets


def command(cases: Sequence[Case], *, jobs: int | None, index: str | Path | None,
            quantities: Sequence[str], scheduler: str | None, scheduler_file: str | None,
            echo: Callable[..., None], create: str | Path | None = None) -> int:
    """Validate, run, index and report ``cases``; returns the exit code (0 all completed,
    1 some case did not, 130 interrupted). Bad input raises MecanoError (exit code 2)
    before any case runs or any file is written."""
    qs = [parse_quantity(q) for q in quantities]
    if jobs is not None and jobs < 1:
        raise OptionError(f"-j {jobs}: expected at least 1 job")
    if not cases:
        raise OptionError("no case to run")
    csv_path, _ = index_paths(index, check=False)     # a bad --index fails before anything
    if create is None or csv_path.parent.resolve() != Path(create).resolve():   # runs, unless
        index_paths(index)                             # it goes to the new --output-dir
    skip = validate_cases(cases, create=create, reserved=index_paths(index, check=False))
    where = (f"the dask cluster {scheduler or scheduler_file}"
             if scheduler or scheduler_file else f"{jobs or os.cpu_count() or 1} processes")
    echo(f"{len(cases)} cases on {where}")

    def progress(done: int, total: int, r: CaseResult) -> None:
        what = f"{r.status}" + (f": {r.message}" if r.message and not r.ok else "")
        echo(f"  [{done}/{total}] {r.case.name}: {what} ({r.wall_time:.2f} s)")

    interrupted = False
    try:
        results = run_cases(cases, jobs=jobs, quantities=qs, scheduler=scheduler,
                            scheduler_file=scheduler_file, progress=progress, skip=skip)
    except BatchInterrupted as stop:
        results, interrupted = stop.results, True
    csv_path, h5_path = write_index(results, qs, index)
    bad = [r for r in results if not r.ok]
    total_time = sum(r.wall_time for r in results)
    echo(f"{len(results) - len(bad)} of {len(results)} cases completed "
         f"({total_time:.3g} s of run time); index: {csv_path}, {h5_path}")
    if bad:
        echo(f"{len(bad)} cases did not complete:", err=True)
        for r in bad:
            echo(f"  {r.case.name}: {r.status}: {r.message}", err=True)
    if interrupted:
        return 130
    return 1 if bad else 0
