"""numba's threading layer: mpfem's choice, unless the user made one.

numba runs ``prange`` loops on one of three layers, picked once per process when its threads
are first launched (the first parallel kernel, or the first ``numba.get_num_threads()``), and
never changed after. numba's own order is TBB, OpenMP, workqueue. With TBB, a finished run's
process can hang at exit: the main thread spins in ``tbb::finalize`` (numba's ``unload_tbb``,
numba issue 10556) beside a spinning worker, for as long as nobody kills it. mpfem therefore
asks for OpenMP first (GNU libgomp ships with the compilers and exits cleanly), then numba's
own workqueue, and TBB last; the three give the same bits (the assembly has no reductions
across threads).

A user who sets ``NUMBA_THREADING_LAYER`` (a layer or ``safe``/``threadsafe``/``forksafe``) or
``NUMBA_THREADING_LAYER_PRIORITY``, or assigns ``numba.config.THREADING_LAYER`` or
``THREADING_LAYER_PRIORITY``, keeps their choice.
"""

from __future__ import annotations

import os

#: mpfem's order of preference (numba's names: "omp" OpenMP, "workqueue", "tbb").
LAYER_PRIORITY = ("omp", "workqueue", "tbb")
#: numba's own order, in force unless someone changed it.
NUMBA_PRIORITY = ["tbb", "omp", "workqueue"]
#: The environment variables with which a user chooses the layer themselves.
USER_VARIABLES = ("NUMBA_THREADING_LAYER", "NUMBA_THREADING_LAYER_PRIORITY")


def choose_threading_layer() -> None:
    """Ask numba for ``LAYER_PRIORITY`` unless one of ``USER_VARIABLES`` is set or
    ``numba.config`` was changed from numba's defaults (the user's choice).

    Only takes effect before numba launches its threads (call it before the first parallel
    kernel); afterwards the layer in use stays. The priority also goes into the environment,
    so that numba's configuration reloads and child processes (benchmarks, campaign workers)
    make the same choice.
    """
    import numba

    if any(name in os.environ for name in USER_VARIABLES):
        return
    if numba.config.THREADING_LAYER != "default" or list(numba.config.THREADING_LAYER_PRIORITY) != NUMBA_PRIORITY:
        return  # chosen through numba.config, numba's other documented way
    os.environ["NUMBA_THREADING_LAYER_PRIORITY"] = " ".join(LAYER_PRIORITY)
    numba.config.THREADING_LAYER_PRIORITY = list(LAYER_PRIORITY)


def threading_layer() -> str:
    """The layer numba runs parallel kernels on ("omp", "workqueue" or "tbb"), launching its
    threads (with mpfem's choice) if no kernel has yet."""
    import numba

    choose_threading_layer()
    numba.get_num_threads()  # launches the threads, which fixes the layer
    return numba.threading_layer()


def available_layers() -> tuple[str, ...]:
    """The layers of ``LAYER_PRIORITY`` whose libraries load in this installation."""
    import importlib

    modules = {"omp": "numba.np.ufunc.omppool", "workqueue": "numba.np.ufunc.workqueue",
               "tbb": "numba.np.ufunc.tbbpool"}
    out = []
    for layer in LAYER_PRIORITY:
        try:
            if layer == "tbb":
                from numba.np.ufunc.parallel import _check_tbb_version_compatible

                _check_tbb_version_compatible()
            importlib.import_module(modules[layer])
        except ImportError:
            continue
        out.append(layer)
    return tuple(out)


def worker_threads(workers: int) -> int:
    """numba threads for each of ``workers`` runs side by side in local processes: this
    process's ``NUMBA_NUM_THREADS`` (numba's default: the cores) shared out, at least one, so
    that two workers on two cores do not run two threads each (on 2 cores a 2-thread run beside
    a busy core was 2.5-50x slower than one thread: docs/performance.md, "Threads")."""
    import numba

    return max(1, int(numba.config.NUMBA_NUM_THREADS) // max(1, int(workers)))


def limit_threads(threads: int) -> None:
    """Initializer of a worker process (``ProcessPoolExecutor(initializer=limit_threads,
    initargs=(worker_threads(workers),))``): its runs get at most ``threads`` numba threads
    unless a run asks for its own count (``solver.threads``). mpfem's threading layer is chosen
    first (setting the count launches numba's threads, which fixes the layer)."""
    import numba

    choose_threading_layer()
    numba.set_num_threads(max(1, min(int(threads), int(numba.config.NUMBA_NUM_THREADS))))


def worker_pool(workers: int):
    """A ``ProcessPoolExecutor`` of ``workers`` local processes for side-by-side runs (campaign,
    calibration), each limited to its share of the threads (``worker_threads``,
    ``limit_threads``). Spawned, not forked: a child forked from a process that launched GNU
    OpenMP threads (mpfem's preferred numba threading layer, docs/troubleshooting.md) is killed
    at its first kernel."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    workers = max(1, int(workers))
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=limit_threads, initargs=(worker_threads(workers),))
