"""Run a campaign: its chunks in this process, in local worker processes, or on a Dask cluster.

A chunk (``chunk_size`` consecutive samples) is the unit of work: ``run_chunk`` draws its
samples, flies them as one vectorized batch per controller and returns their rows; it is a
plain function of the campaign and the chunk number, so it runs the same in this process, in a
``ProcessPoolExecutor`` worker or on a Dask worker (``--scheduler tcp://HOST:PORT``; the
campaign, its scenario included, travels with the task). This process alone writes the
results, a chunk file as each chunk completes, and skips the chunks already on disk.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from ..progress import CountProgress
from ..scenario import scenario_from_data
from .results import ResultStore
from .sampling import draw_sample, sample_scenario
from .simulate import evaluate
from .spec import Campaign


def _sample_columns(c: Campaign, index: int, nominal=None) -> tuple[dict, object]:
    """A sample's identity and drawn values, and its scenario (or the exception that made
    building it fail); ``nominal``: the campaign's scenario, unsampled, if already built."""
    s = draw_sample(c, index)
    cols = {"sample": index, "scenario_seed": s.scenario_seed, **s.values}
    try:
        if nominal is None:
            nominal = scenario_from_data(c.scenario_data, c.scenario_name)
        return cols, sample_scenario(c, s, nominal)[0]
    except Exception as exc:  # a sampled plant the model refuses (e.g. no hover trim)
        return cols, exc


def evaluate_samples(c: Campaign, indices, controllers=None) -> tuple[list[dict], float]:
    """Rows for ``indices`` (one per sample and controller, sample-major), and the seconds
    spent flying them. Samples fly as one batch per controller; a sample whose scenario cannot
    be built, or whose evaluation raised, gets a row with status ERROR and the error."""
    controllers = list(controllers or c.controllers)
    try:  # built once for the chunk (its hover trim is a Newton solve)
        nominal = scenario_from_data(c.scenario_data, c.scenario_name)
    except Exception:  # then each sample records the error
        nominal = None
    built = [_sample_columns(c, i, nominal) for i in indices]
    ok = [k for k, (_, sc) in enumerate(built) if not isinstance(sc, Exception)]
    duration = (c.duration_s or built[ok[0]][1].duration_s) if ok else 0.0
    results: dict[tuple[int, str], dict] = {}
    sim_s = 0.0
    for ctrl in controllers:
        t0 = time.perf_counter()
        try:
            rows = evaluate([built[k][1] for k in ok], ctrl, duration, c.metrics.transient_s,
                            c.metrics.settling_band, c.loss) if ok else []
        except Exception as exc:
            msg = "".join(traceback.format_exception_only(exc)).strip()
            rows = [{"status": "ERROR", "message": msg} for _ in ok]
        sim_s += time.perf_counter() - t0
        for k, row in zip(ok, rows):
            results[(k, ctrl)] = row
    out = []
    for k, (cols, sc) in enumerate(built):
        for ctrl in controllers:
            if isinstance(sc, Exception):
                row = {"status": "ERROR",
                       "message": "".join(traceback.format_exception_only(sc)).strip()}
            else:
                row = results[(k, ctrl)]
            out.append({**cols, "controller": ctrl, **row})
    return out, sim_s


def run_chunk(c: Campaign, chunk: int, threads: int | None = None
              ) -> tuple[int, list[dict], float]:
    """Chunk ``chunk``'s rows and the seconds spent flying them (the task every backend runs).
    ``threads``: the compiled batch's threads in this task (a Dask task: one, since each
    worker thread runs a chunk; default: numba's, both cores in this process)."""
    if threads is not None:
        import numba

        numba.set_num_threads(threads)  # per calling thread: a Dask task sets it itself
    rows, sim_s = evaluate_samples(c, c.chunk_samples(chunk))
    return chunk, rows, sim_s


@dataclass
class RunSummary:
    chunks_run: int
    chunks_skipped: int
    rows_written: int
    error_rows: int
    wall_s: float
    sim_s: float  # seconds spent flying, summed over workers
    workers: int
    backend: str

    @property
    def outside_fraction(self) -> float:
        """Share of the workers' time not spent flying (start-up, scheduling, serialisation,
        writing, compiling)."""
        busy = self.wall_s * max(self.workers, 1)
        return max(0.0, 1.0 - self.sim_s / busy) if busy > 0 else 0.0


def _worker_init() -> None:
    import numba

    numba.set_num_threads(1)  # one core per worker process: workers are the parallelism


def run_campaign(c: Campaign, out_dir: str | Path | None = None, *, workers: int = 0,
                 scheduler=None, progress: bool = True) -> RunSummary:
    """Run every chunk of ``c`` not yet on disk under ``out_dir`` (default: the campaign's
    output). ``workers = 0``: in this process; ``N``: N local worker processes; ``scheduler``
    (a Dask scheduler address or a ``dask.distributed.Client``): on that cluster."""
    store = ResultStore(out_dir or c.output, c)
    done = store.finished()
    todo = [k for k in range(c.n_chunks) if k not in done]
    bar = CountProgress(c.name, c.samples, sum(len(c.chunk_samples(k)) for k in done)) \
        if progress else None
    wall0 = time.perf_counter()
    written = errors = 0
    sim_total = 0.0

    def record(chunk, rows, sim_s):
        nonlocal written, errors, sim_total
        store.write_chunk(chunk, rows)
        written += len(rows)
        errors += sum(r["status"] == "ERROR" for r in rows)
        sim_total += sim_s
        if bar:
            bar.advance(len(c.chunk_samples(chunk)))

    if scheduler is not None:
        backend, n_workers = "dask", _run_dask(c, todo, scheduler, record)
    elif workers > 0 and todo:
        backend, n_workers = "processes", workers
        ctx = multiprocessing.get_context("spawn")  # no inherited threads or sockets
        with cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init) as pool:
            futures = [pool.submit(run_chunk, c, k) for k in todo]
            try:
                for fut in cf.as_completed(futures):
                    record(*fut.result())
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
    else:
        backend, n_workers = "in-process", 1
        for k in todo:
            record(*run_chunk(c, k))
    return RunSummary(len(todo), len(done), written, errors, time.perf_counter() - wall0,
                      sim_total, n_workers, backend)


def _run_dask(c: Campaign, todo: list[int], scheduler, record) -> int:
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise RuntimeError("--scheduler needs dask.distributed: pip install "
                           "'heli-sitl[dask]'") from None
    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        n_workers = max(1, len(client.nthreads()))
        futures = [client.submit(run_chunk, c, k, 1, pure=False) for k in todo]
        try:
            for fut in as_completed(futures):
                record(*fut.result())
        except BaseException:
            client.cancel(futures)
            raise
    finally:
        if client is not scheduler:
            client.close()
    return n_workers
