"""A suite's reference renders on a Dask cluster; the report is then assembled as ever.

``volumelight report --workers N`` (a local cluster of N worker processes) or ``--scheduler
ADDRESS`` (an existing cluster whose workers see the same ``$VOLUMELIGHT_CACHE``):

1. The suite's plan (:func:`reports.suites.plan.plan`) lists, without rendering, every
   reference request the build will make (:meth:`~reports.suites.plan.Plan.references`), from
   the same functions the studies render them with.
2. :func:`tasks` resolves each into its passes (max_depth, unit sky) and splits each pass's K
   seeds into blocks of ``seeds_per_task``; passes already cached are left out, and a pass
   shared by two requests is rendered once.
3. Each task (:func:`render_task`) renders its seed block on a worker and writes one per-seed
   cache entry per seed (``reference.rendering.render_seeds``: atomic, checksummed), exactly the
   float32 image Mitsuba returned.
4. The client runs the ordinary serial build (:func:`reports.suites.build.build`) of the same
   plan; ``reference.render_modes`` finds every
   per-seed entry and combines them with the same code a serial render uses (the mean and
   ``std(ddof=1)/√K`` in float64), so the report's numbers and images are bit-identical.

Granularity is per seed (not per whole request) so that one scene's K seeds spread over the
workers and a dead worker costs one block. A worker killed mid-task leaves only complete
entries (each is renamed into place whole); the task is re-run elsewhere and skips the seeds
already stored.

Settings (flag, else environment variable): ``--scheduler`` / ``$VOLUMELIGHT_SCHEDULER``,
``--workers`` / ``$VOLUMELIGHT_WORKERS``, ``--worker-threads`` / ``$VOLUMELIGHT_WORKER_THREADS``
(Dr.Jit threads per worker; default the host's cores ÷ its workers, at least 2: measured here,
Dr.Jit's LLVM backend with one thread renders a few pixels differently from two or more, and
the serial run uses every core), ``--seeds-per-task`` / ``$VOLUMELIGHT_SEEDS_PER_TASK``.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

from reference import cache as cache_mod
from reference import rendering as render_mod
from reports.publish.output import check_output_dir
from reports.studies.requests import Request
from reports.suites.build import build as serial_build
from reports.suites.plan import plan
from scenes import SettingsError

ENV = {
    "scheduler": "VOLUMELIGHT_SCHEDULER",
    "workers": "VOLUMELIGHT_WORKERS",
    "threads": "VOLUMELIGHT_WORKER_THREADS",
    "seeds_per_task": "VOLUMELIGHT_SEEDS_PER_TASK",
}
RETRIES = 3  # a task that raised; a worker that died is re-run by the scheduler too
MIN_THREADS = 2  # see the module docstring


def prepare(request: Request, variant=None):
    """The reference's resolved plan of ``request`` (``reference.render.prepare``), remembered for
    the last two requests of this process (a worker renders many seed blocks of one request;
    the grids are classified once)."""
    memo = request.identity() + (variant,)
    if memo not in _PLANS:
        while len(_PLANS) >= 2:  # each holds its classified grids
            _PLANS.pop(next(iter(_PLANS)))
        _PLANS[memo] = render_mod.prepare(
            request.scene,
            request.modes,
            request.spp,
            request.seeds,
            request.seed,
            variant,
            integrator=request.integrator,
            integrator_options=request.integrator_options,
        )
    return _PLANS[memo]


_PLANS: dict = {}


@dataclass(frozen=True)
class Task:
    """One pass of one request over a block of seeds."""

    request: Request
    depth: int
    sky: bool
    seeds: tuple  # seed values
    keys: tuple  # their per-seed cache keys (as the client computed them)
    variant: str

    def describe(self) -> str:
        return (
            f"{self.request.scene.name} depth {self.depth} seeds {self.seeds[0]}..{self.seeds[-1]}"
        )


def tasks(requests, seeds_per_task: int = 1, variant: str | None = None) -> list:
    """The seed-block tasks of ``requests`` whose images are not cached yet (deduplicated)."""
    out, seen = [], set()
    for req in requests:
        plan = prepare(req, variant)
        missing = [
            m
            for m in plan.modes
            if cache_mod.get(plan.keys[m], {**plan.request, "mode": m, "cache_key": plan.keys[m]})
            is None
        ]
        passes = sorted(
            {p for m in missing for p in render_mod.passes_of(m)}, key=lambda p: (p[0] < 0, p)
        )
        for depth, sky in passes:
            todo = []
            for s in plan.opts["seed_values"]:
                k = render_mod.seed_key(plan, depth, sky, s)
                if k not in seen and render_mod.get_seed(plan, depth, sky, s) is None:
                    todo.append((s, k))
                seen.add(k)
            for i in range(0, len(todo), seeds_per_task):
                block = todo[i : i + seeds_per_task]
                out.append(
                    Task(
                        req,
                        depth,
                        sky,
                        tuple(s for s, _ in block),
                        tuple(k for _, k in block),
                        plan.variant,
                    )
                )
    return out


def default_threads(cores: int, workers_here: int) -> int:
    return max(MIN_THREADS, (cores or 1) // max(1, workers_here))


def render_task(task: Task, cache_root: str, threads: int | None, host_workers: dict) -> tuple:
    """Run on a worker: render the block, store each seed; return the keys written."""
    os.environ[cache_mod.CACHE_ENV] = cache_root
    plan = prepare(task.request, task.variant)  # chooses the variant before Mitsuba loads
    import drjit as dr

    if threads is None:
        from distributed import get_worker

        host = get_worker().address.rsplit(":", 1)[0]
        threads = default_threads(os.cpu_count(), host_workers.get(host, 1))
    if dr.thread_count() != threads:
        dr.set_thread_count(threads)
    keys = tuple(render_mod.render_seeds(plan, task.depth, task.sky, task.seeds))
    if keys != task.keys:
        raise RuntimeError(
            f"{task.describe()}: this worker's cache keys differ from the client's "
            "(another Mitsuba version or variant?)"
        )
    return keys


def max_workers() -> int:
    """The most local Dask workers a run may start: the cores this process may run on
    (``os.sched_getaffinity``, else ``os.cpu_count()``), and never fewer than 2."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(cores, 2)


def _setting(value, name, kind=int):
    if value is None and os.environ.get(ENV[name]):
        text = os.environ[ENV[name]]
        try:
            value = kind(text)
        except ValueError:
            raise SettingsError(
                f"must be {'an integer' if kind is int else 'text'}, got {text!r}", ENV[name]
            ) from None
    if kind is str and value is not None and not value.strip():  # never "serial" in silence
        raise SettingsError("the Dask scheduler's address is empty", name)
    if kind is int and value is not None and (isinstance(value, bool) or value < 1):
        raise SettingsError(f"must be a positive integer, got {value!r}", name.replace("_", "-"))
    return value


def settings(workers=None, scheduler=None, threads=None, seeds_per_task=None) -> dict:
    """The four settings, each from its argument, else its environment variable (:data:`ENV`).
    Local workers are at most :func:`max_workers` (the machine's cores)."""
    from_env = workers is None and bool(os.environ.get(ENV["workers"]))
    workers = _setting(workers, "workers")
    if workers is not None and workers > max_workers():
        raise SettingsError(
            f"must be at most {max_workers()} (the cores this process may use, at least 2: one "
            f"local worker process per core), got {workers}",
            ENV["workers"] if from_env else "--workers",
        )
    return {
        "workers": workers,
        "scheduler": _setting(scheduler, "scheduler", str),
        "threads": _setting(threads, "threads"),
        "seeds_per_task": _setting(seeds_per_task, "seeds_per_task") or 1,
    }


def run_tasks(todo, client, *, threads=None, progress=None, func=render_task) -> dict:
    """Submit ``todo`` to ``client``; progress over tasks as they complete. Returns timings."""
    from distributed import as_completed
    from tqdm import tqdm

    root = str(cache_mod.check_dir().parent)
    host_workers = {}
    for info in client.scheduler_info(n_workers=-1)["workers"].values():
        host_workers[info["host"]] = host_workers.get(info["host"], 0) + 1
    futures = [
        client.submit(
            func,
            t,
            root,
            threads,
            host_workers,
            retries=RETRIES,
            pure=False,
            key=f"vl-{t.keys[0][:16]}-{len(t.keys)}",
        )
        for t in todo
    ]
    start = time.perf_counter()
    try:  # shown unless False, as report.build's
        for future in tqdm(
            as_completed(futures),
            total=len(futures),
            desc="reference renders",
            unit="task",
            disable=progress is False,
        ):
            future.result()  # re-raises a task's error (after retries)
    except BaseException:
        client.cancel(futures)
        raise
    return {"tasks": len(todo), "wall_s": time.perf_counter() - start}


def _client(workers, scheduler):
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError as err:
        raise SettingsError(
            f"needs Dask ({err}): pip install 'dask[distributed]'",
            "--scheduler" if scheduler else "--workers",
        ) from None
    if scheduler:
        try:
            return Client(scheduler, timeout=30), None
        except (OSError, ValueError) as err:
            raise SettingsError(
                f"cannot reach the Dask scheduler at {scheduler!r}: {err}", "--scheduler"
            ) from None
    with dask.config.set({"distributed.scheduler.allowed-failures": RETRIES}):
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        )
    return Client(cluster), cluster


def _restore_environ(saved: dict):
    """Undo what starting the cluster changed in this process's environment (Dask's nanny
    writes ``distributed.nanny.pre-spawn-environ`` into ``os.environ`` before each spawn), so
    the assembly runs as a serial build would."""
    for name in set(os.environ) | set(saved):
        if name not in saved:
            del os.environ[name]
        elif os.environ.get(name) != saved[name]:
            os.environ[name] = saved[name]


def _render_on_cluster(todo, s: dict, progress, func) -> None:
    saved = dict(os.environ)  # a local cluster's nannies set OMP_NUM_THREADS=1 … in ours
    try:
        client, cluster = _client(s["workers"], s["scheduler"])
        try:
            run_tasks(todo, client, threads=s["threads"], progress=progress, func=func)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    finally:
        _restore_environ(saved)
    lost = [t.describe() for t in todo if any(cache_mod.get(k) is None for k in t.keys)]
    if lost:
        raise cache_mod.CacheError(
            f"{len(lost)} task(s) finished but their renders are not in "
            f"{cache_mod.cache_dir()} (do the workers share $VOLUMELIGHT_CACHE?): "
            f"{lost[0]}"
        )


def build(
    suite,
    out: Path,
    *,
    workers=None,
    scheduler=None,
    threads=None,
    seeds_per_task=None,
    progress: bool | None = None,
    cache: bool = True,
    spp: int | None = None,
    integrator: str | None = None,
    func=render_task,
) -> Path:
    """:func:`reports.suites.build.build` of the suite's plan, its reference renders first run
    as tasks on a Dask cluster (``workers`` local processes, or the one at ``scheduler``)."""
    s = settings(workers, scheduler, threads, seeds_per_task)
    if s["workers"] and s["scheduler"]:
        raise SettingsError(
            "give --workers (a local cluster) or --scheduler (an existing one), not both",
            "--workers",
        )
    if (s["workers"] or s["scheduler"]) and not cache:
        raise SettingsError(
            "the workers hand their renders back through the reference cache; "
            "drop --no-cache (or clear the cache) to run distributed",
            "--no-cache",
        )
    check_output_dir(out)
    the_plan = plan(suite, spp, integrator)
    if s["workers"] or s["scheduler"]:
        cache_mod.check_dir()
        todo = tasks(the_plan.references(), s["seeds_per_task"])
        if todo:
            _render_on_cluster(todo, s, progress, func)
    return serial_build(the_plan, out, progress=progress, cache=cache)
