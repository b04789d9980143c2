"""A fresh process that writes a result file through a writer process (or in-process), for
tests/robustness/test_writer_process.py: ``python writer_driver.py MODE OUT STEPS``.

MODE: ``process`` / ``inline`` write STEPS steps of :func:`step` and close ``completed``;
``hang`` (process) writes STEPS steps one block each, prints ``ready <writer pid>`` and
sleeps (to be killed); ``lose-writer`` (process) writes STEPS steps, prints ``ready <writer
pid>``, waits for a line on stdin (the writer killed meanwhile), appends once more and
prints the error raised, then closes; ``disk-full`` (process) has the writer fail from
its 11th block on, prints the error the solver gets and closes with status ``failed``.
"""

from __future__ import annotations

import sys
import time

FIELDS = {"steps/time": ((), "f8"), "nodes/position": ((4, 3), "f8"),
          "steps/iterations": ((), "i4"), "steps/converged": ((), "bool"),
          "joints/force": ((0, 3), "f8"), "beams/strain": ((2, 600), "f8")}
MODEL = {"nodes/names": ["A", "B", "C", "D"], "joints/names": [],
         "nodes/initial_position": [[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]],
         "beams/connectivity": [[0, 1], [1, 2]]}
ATTRS = {"title": "writer driver", "deck": "nodes: {}\n", "tolerance": 1e-8, "count": 3}


def step(k: int) -> dict:
    import numpy as np

    return {"steps/time": 0.01 * k, "nodes/position": np.arange(12.0).reshape(4, 3) * k,
            "steps/iterations": k % 5, "steps/converged": k % 2 == 0,
            "joints/force": np.zeros((0, 3)),
            "beams/strain": np.sin(np.arange(1200.0) + k).reshape(2, 600)}


def main() -> None:
    mode, out, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
    if mode == "disk-full":
        # the writer, forked from this process, inherits a writer that fails at its 11th
        # block: what a full disk does to HDF5 (OSError from the write)
        from mecano_py.output import hdf5

        real, calls = hdf5._append_block, []

        def failing(dataset, start, block):
            calls.append(start)
            if start >= 10:
                raise OSError(28, "No space left on device")
            real(dataset, start, block)

        hdf5._append_block = failing
    if mode == "inline":
        from mecano_py.output.hdf5 import ResultWriter

        writer = ResultWriter(out, attrs=ATTRS, model=MODEL, fields=FIELDS, write_interval=0.5)
        process = None
    else:
        from mecano_py.output.writer_process import WriterProcess

        process = WriterProcess.start()
        interval = 0.0 if mode in ("hang", "lose-writer", "disk-full") else 0.5
        writer = process.open(out, attrs=ATTRS, model=MODEL, fields=FIELDS,
                              write_interval=interval)
    for k in range(steps):
        try:
            writer.append(step(k))
        except OSError as exc:
            print(f"raised at step {k}: {type(exc).__name__}: {exc}", flush=True)
            writer.close("failed", str(exc))
            process.abandon()
            return
    if mode == "hang":
        time.sleep(0.5)   # the writer has written the blocks: every step is on disk
        print("ready", process.pid, flush=True)
        time.sleep(60)
        return
    if mode == "lose-writer":
        time.sleep(0.5)
        print("ready", process.pid, flush=True)
        sys.stdin.readline()
        try:
            writer.append(step(steps))
        except Exception as exc:  # noqa: BLE001 - what the solver sees, printed for the test
            print(f"raised {type(exc).__name__}: {exc}", flush=True)
        writer.close("failed", "the writer was lost")
        print("closed", flush=True)
        return
    writer.close("completed")
    print("h5py in the solving process:", "h5py" in sys.modules, flush=True)


if __name__ == "__main__":
    main()
