"""Running experiments: many independent learning runs, locally in parallel or on Dask.

The runner behind ``scripts/experiment`` and ``scripts/bench`` (numpy, scipy, scikit-learn,
joblib; no rclpy). It registers the built-in methods ``"adaptive"`` and ``"regular"`` (the
paper's learner) and ``"suffix"`` and ``"suffix-regular"``
(:class:`~gdpsr_agent.suffix_learner.SuffixLearner`, keyword arguments in option ``suffix``),
all through :func:`~gdpsr_agent.loop.run_learning`, and imports the modules whose methods and
presets register themselves (:mod:`gdpsr_agent.lab.presets`, :mod:`gdpsr_agent.lab.beyond`),
so that every name is known here and in every worker process.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable

from gdpsr_agent.lab.registry import (
    ExperimentSpec,
    MethodFn,
    RunResult,
    RunTask,
    get_method,
    load_problem,
    register_method,
    run_seed,
)
from gdpsr_agent.lab.results import ExperimentResult, oracle_values

__all__ = ["execute_task", "run_experiment"]


def execute_task(task: RunTask) -> RunResult:
    """Run one task in this process (what every worker executes)."""
    from gdpsr_agent.brand_svd import limit_blas_threads
    from gdpsr_agent.fqi import import_trees

    fn = get_method(task.method)
    world = load_problem(task.world)
    options = {"epsilon": task.epsilon, **task.options}
    marks: list[float] = []
    import_trees()  # once per process: the run's time is the run's
    t0 = time.perf_counter()
    options["_clock"] = (t0, marks)
    with limit_blas_threads(1):
        points = fn(world, task.budget, task.eval_every, run_seed(task.seed, task.run), options)
    seconds = time.perf_counter() - t0
    points = [(int(n), float(s)) for n, s in points]
    if len(marks) != len(points):  # the method did not report its own timings
        marks = [seconds * n / max(task.budget, 1) for n, _ in points]
    return RunResult(
        task.world,
        task.method,
        task.epsilon,
        task.run,
        task.seed,
        points,
        [float(m) for m in marks],
        seconds,
    )


# --------------------------------------------------------------------------- built-in methods
_LEARNER_DEFAULTS: dict = {}


def _learning_method(mode: str) -> MethodFn:
    def method(world, budget, eval_every, seed, options):
        from gdpsr_agent.learner import GoalDirectedLearner
        from gdpsr_agent.loop import run_learning

        kwargs = {**_LEARNER_DEFAULTS, **options.get("learner", {})}
        eps = options.get("epsilon")
        if eps is not None:
            kwargs["epsilon"] = float(eps)
        learner = GoalDirectedLearner(world.n_actions, world.n_observations, mode=mode, **kwargs)
        clock = options.get("_clock")

        def callback(_learner, _n, success):
            if clock is not None and success is not None:
                clock[1].append(time.perf_counter() - clock[0])

        return run_learning(
            world,
            learner,
            int(budget),
            int(eval_every),
            first_batch=int(options.get("first_batch", 100)),
            batch=int(options.get("batch", 10)),
            seed=seed,
            callback=callback,
            n_eval=int(options.get("n_eval", 100)),
        )

    method.__name__ = method.__qualname__ = f"_{mode}_method"
    return method


_adaptive_method = _learning_method("adaptive")
_regular_method = _learning_method("regular")
register_method("adaptive", _adaptive_method)
register_method("regular", _regular_method, uses_epsilon=False)


def _suffix_learning_method(mode: str) -> MethodFn:
    def method(world, budget, eval_every, seed, options):
        from gdpsr_agent.loop import run_learning
        from gdpsr_agent.suffix_learner import SuffixLearner

        kwargs = dict(options.get("suffix", {}))
        eps = options.get("epsilon")
        if eps is not None:
            kwargs["epsilon"] = float(eps)
        learner = SuffixLearner(world.n_actions, world.n_observations, mode=mode, **kwargs)
        clock = options.get("_clock")

        def callback(_learner, _n, success):
            if clock is not None and success is not None:
                clock[1].append(time.perf_counter() - clock[0])

        # replanning is cheap: the first batch is one ordinary batch, not the paper's 100
        return run_learning(
            world,
            learner,
            int(budget),
            int(eval_every),
            first_batch=int(options.get("first_batch", options.get("batch", 10))),
            batch=int(options.get("batch", 10)),
            seed=seed,
            callback=callback,
            n_eval=int(options.get("n_eval", 100)),
        )

    method.__name__ = method.__qualname__ = f"_suffix_{mode}_method"
    return method


_suffix_method = _suffix_learning_method("adaptive")
_suffix_regular_method = _suffix_learning_method("regular")
register_method("suffix", _suffix_method)
register_method("suffix-regular", _suffix_regular_method, uses_epsilon=False)


# ---------------------------------------------------------------------------------- execution
def _iterate_local(tasks: list[RunTask], jobs: int):
    if jobs == 1 or len(tasks) == 1:
        for task in tasks:
            yield execute_task(task)
        return
    from joblib import Parallel, delayed

    parallel = Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered")
    yield from parallel(delayed(execute_task)(t) for t in tasks)


def _iterate_dask(tasks: list[RunTask], scheduler: str):
    from dask.distributed import Client, as_completed

    with Client(scheduler) as client:
        futures = client.map(execute_task, tasks, pure=False)
        for future in as_completed(futures):
            yield future.result()


def run_experiment(
    spec: ExperimentSpec,
    *,
    jobs: int = 1,
    scheduler: str | None = None,
    progress: bool | Callable[[RunResult], None] = False,
    oracle: dict | None = None,
    on_result: Callable[[RunResult], None] | None = None,
    reuse: Iterable[RunResult] = (),
) -> ExperimentResult:
    """Run every curve x run of ``spec``, locally (joblib processes) or on a Dask cluster.

    Parameters
    ----------
    spec : ExperimentSpec
        The experiment.
    jobs : int, default=1
        Local worker processes (``-1``: one per core); ignored with ``scheduler``.
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:port``); runs go to its workers.
    progress : bool or callable, default=False
        True shows a tqdm bar (runs done, ETA); a callable is called with every RunResult.
    oracle : dict, optional
        Oracle values to use instead of computing them.
    on_result : callable, optional
        Called with every RunResult as it arrives (e.g. to save partial results).
    reuse : iterable of RunResult, optional
        Runs of this experiment done earlier (see :func:`reusable_runs`): the tasks they
        answer are not run again, and they take their place in the result. A run is the same
        bit for bit wherever and whenever it executes, so 20 runs can be grown to 100.

    Returns
    -------
    ExperimentResult
        Runs in task order, whatever order they finished in.

    """
    spec.validate()
    for name, _ in spec.curves:
        get_method(name)
    load_problem(spec.world)  # fail early on a bad world
    all_tasks = spec.tasks()
    done: dict[tuple, RunResult] = {}
    for r in reuse:
        if r.world != spec.world or r.seed != spec.seed:
            raise ValueError(
                f"run {r.method} eps={r.epsilon} #{r.run} is of world {r.world!r} seed {r.seed},"
                f" not of this experiment ({spec.world!r}, seed {spec.seed})"
            )
        done[(r.method, r.epsilon, r.run)] = r
    tasks = [t for t in all_tasks if (t.method, t.epsilon, t.run) not in done]
    t0 = time.perf_counter()
    bar = None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="run", desc=f"{spec.world}", dynamic_ncols=True)
    source = _iterate_dask(tasks, scheduler) if scheduler else _iterate_local(tasks, int(jobs))
    try:
        for result in source:
            done[(result.method, result.epsilon, result.run)] = result
            if bar is not None:
                last = result.points[-1][1] if result.points else float("nan")
                bar.set_postfix_str(
                    f"{result.method} eps={result.epsilon} run {result.run}: "
                    f"{last:.2f} in {result.seconds:.0f}s"
                )
                bar.update(1)
            elif callable(progress):
                progress(result)
            if on_result is not None:
                on_result(result)
    finally:
        if bar is not None:
            bar.close()
    runs = [done[(t.method, t.epsilon, t.run)] for t in all_tasks]
    if oracle is None:
        oracle = oracle_values(spec.world)
    return ExperimentResult(spec, runs, oracle, time.perf_counter() - t0)


# Methods and presets of other modules register themselves on import (after the built-ins).
from gdpsr_agent.lab import beyond, presets  # noqa: E402, F401, I001
