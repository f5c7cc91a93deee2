"""Many independent learning runs, in parallel, aggregated into learning curves.

The experiment runner behind ``scripts/experiment`` and ``scripts/bench`` (numpy, scipy,
scikit-learn, joblib; no rclpy). One *run* is exactly what the agent node does: a
:class:`~gdpsr_agent.learner.GoalDirectedLearner` fed by
:func:`~gdpsr_agent.learner.run_learning` on a world, evaluated along the way. A *curve* is one
method (and epsilon) on one world over ``runs`` independent runs; an *experiment* is a few curves
on one world with one trajectory budget and one evaluation schedule.

Seeding
-------
Run ``i`` of every curve is seeded with ``numpy.random.SeedSequence(seed, spawn_key=(i,))``: the
same ``(seed, i)`` gives the same run bit for bit wherever it executes (this process, a joblib
worker, a Dask worker), and runs of different curves with the same index share their seed
(common random numbers: the first, uniformly random batch is the same for every method).

Registries (the plug-in API)
----------------------------
``register_method(name, fn)`` adds a learning method. ``fn`` is called once per run as::

    fn(world, budget, eval_every, seed, options) -> list[tuple[int, float]]

with ``world`` a :class:`~gdpsr_env.pomdp.POMDP`, ``budget`` the total number of training
trajectories, ``eval_every`` the evaluation period (in trajectories; an evaluation is also due
at the budget), ``seed`` the run's :class:`numpy.random.SeedSequence` (spawn children from it;
never use a global RNG) and ``options`` a plain dict: ``epsilon`` (float or None),
``first_batch``, ``batch``, ``n_eval`` and ``learner`` (keyword arguments for
:class:`GoalDirectedLearner`), plus whatever keys the method itself documents (pass them with
``ExperimentSpec(options={...})``). It returns ``(trajectories so far, success rate)`` at each
evaluation, in increasing order of trajectories. ``fn`` must be a module-level function
(it is pickled to worker processes) and deterministic given ``seed``.

``register_preset(name, spec)`` adds a named experiment: ``spec`` is an :class:`ExperimentSpec`
or a dict of its fields (``world``, ``curves`` as ``[(method, epsilon or None), ...]``,
``budget``, ``eval_every``, ``runs``, ``seed``, ``options``, ``description``).
``get_preset(name)`` returns a fresh :class:`ExperimentSpec`; ``presets()`` lists the names.
The built-in methods are ``"adaptive"`` and ``"regular"`` (both
:func:`~gdpsr_agent.learner.run_learning`); the built-in presets are the paper's ``fig2a`` ..
``fig2d`` and ``fig3`` (see ``EXPERIMENTS.md`` for the settings assumed) and ``quick``. A module
``gdpsr_agent.lab.beyond``, if present, is imported at the end of this module so that its methods
and presets register themselves.

Outputs
-------
:func:`run_experiment` returns an :class:`ExperimentResult`; :func:`write_results` writes
``results.csv`` (one row per run x evaluation) and ``summary.json`` of the shape::

    {"world": str, "oracle": {"mdp": float, "pomdp": float},
     "curves": [{"mode": str, "epsilon": float | null, "trajectories": [int], "mean": [float],
                 "std": [float], "runs": int, "seconds_per_run": float}]}
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CSV_FIELDS",
    "CurveResult",
    "ExperimentResult",
    "ExperimentSpec",
    "RunResult",
    "RunTask",
    "csv_rows",
    "execute_task",
    "get_method",
    "get_preset",
    "load_problem",
    "markdown_table",
    "methods",
    "oracle_values",
    "presets",
    "register_method",
    "register_preset",
    "run_experiment",
    "read_csv",
    "run_seed",
    "summarise",
    "uses_epsilon",
    "write_results",
]

MethodFn = Callable[[Any, int, int, np.random.SeedSequence, dict], list[tuple[int, float]]]

_METHODS: dict[str, MethodFn] = {}
_USES_EPSILON: dict[str, bool] = {}
_PRESETS: dict[str, dict] = {}


# ------------------------------------------------------------------------------------ registries
def register_method(name: str, fn: MethodFn, uses_epsilon: bool = True) -> None:
    """Register (or replace) a learning method under ``name``.

    Parameters
    ----------
    name : str
        The method's name, used as ``mode`` in results and on the command line.
    fn : callable
        ``fn(world, budget, eval_every, seed, options) -> [(trajectories, success), ...]``;
        see the module docstring.
    uses_epsilon : bool, default=True
        Whether the method has an epsilon; the command line makes one curve per
        ``--epsilon`` for such methods and one curve with epsilon None for the others.

    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"method name must be a non-empty string, got {name!r}")
    if not callable(fn):
        raise ValueError(f"method {name!r} is not callable")
    _METHODS[name] = fn
    _USES_EPSILON[name] = bool(uses_epsilon)


def uses_epsilon(name: str) -> bool:
    """Whether the registered method ``name`` takes an epsilon."""
    get_method(name)
    return _USES_EPSILON[name]


def get_method(name: str) -> MethodFn:
    """The method registered under ``name``."""
    try:
        return _METHODS[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; known: {', '.join(methods())}") from None


def methods() -> list[str]:
    """Names of the registered methods."""
    return sorted(_METHODS)


def register_preset(name: str, spec: ExperimentSpec | dict) -> None:
    """Register (or replace) a named experiment.

    Parameters
    ----------
    name : str
        The preset's name (``--preset NAME``).
    spec : ExperimentSpec or dict
        The experiment, or a dict of :class:`ExperimentSpec` fields.

    """
    if isinstance(spec, ExperimentSpec):
        spec = dataclasses.asdict(spec)
    if not isinstance(spec, dict):
        raise ValueError(f"preset {name!r} must be an ExperimentSpec or a dict")
    ExperimentSpec(**spec).validate()  # fail now, not when the preset is used
    _PRESETS[name] = json.loads(json.dumps(spec))


def get_preset(name: str) -> ExperimentSpec:
    """A fresh :class:`ExperimentSpec` of the preset ``name``."""
    try:
        spec = _PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; known: {', '.join(presets())}") from None
    return ExperimentSpec(**json.loads(json.dumps(spec))).validate()


def presets() -> list[str]:
    """Names of the registered presets."""
    return sorted(_PRESETS)


# ------------------------------------------------------------------------------------- specs
@dataclass
class ExperimentSpec:
    """Curves on one world with one budget and one evaluation schedule.

    Parameters
    ----------
    world : str
        Builtin world name (gw25, gw47, tiger) or a map / ``.pomdp`` path.
    curves : list of (str, float or None)
        ``(method, epsilon)`` of each curve; epsilon is None for methods that ignore it.
    budget : int
        Training trajectories per run.
    eval_every : int
        Evaluation period, in trajectories.
    runs : int
        Independent runs per curve.
    seed : int
        Root seed; run ``i`` uses ``SeedSequence(seed, spawn_key=(i,))``.
    options : dict
        ``first_batch``, ``batch``, ``n_eval``, ``learner`` (GoalDirectedLearner keyword
        arguments) and method-specific keys.
    description : str
        One line for humans.

    """

    world: str = "gw25"
    curves: list = field(default_factory=lambda: [("adaptive", 0.2), ("regular", None)])
    budget: int = 600
    eval_every: int = 50
    runs: int = 10
    seed: int = 0
    options: dict = field(default_factory=dict)
    description: str = ""

    def validate(self) -> ExperimentSpec:
        """Check the fields; normalise ``curves`` to a list of ``(str, float | None)``."""
        curves = []
        for item in self.curves:
            if isinstance(item, str):
                item = (item, None)
            if len(item) != 2:
                raise ValueError(f"a curve is (method, epsilon), got {item!r}")
            name, eps = item
            if not isinstance(name, str) or not name:
                raise ValueError(f"bad method name {name!r}")
            if eps is not None:
                eps = float(eps)
                if not 0.0 <= eps <= 1.0:
                    raise ValueError(f"epsilon must lie in [0, 1], got {eps}")
            curves.append((name, eps))
        if not curves:
            raise ValueError("an experiment needs at least one curve")
        self.curves = curves
        for name in ("budget", "eval_every", "runs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer):
            raise ValueError(f"seed must be an integer, got {self.seed!r}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if not isinstance(self.options, dict):
            raise ValueError("options must be a dict")
        return self

    def tasks(self) -> list[RunTask]:
        """One :class:`RunTask` per curve and run, run-major.

        Run 0 of every curve comes first, then run 1, ...: an experiment stopped early has
        about as many runs of each curve.
        """
        self.validate()
        return [
            RunTask(
                self.world,
                name,
                eps,
                i,
                int(self.seed),
                int(self.budget),
                int(self.eval_every),
                dict(self.options),
            )
            for i in range(int(self.runs))
            for name, eps in self.curves
        ]


@dataclass(frozen=True)
class RunTask:
    """One run: picklable, self-contained (world name, method name, seed)."""

    world: str
    method: str
    epsilon: float | None
    run: int
    seed: int
    budget: int
    eval_every: int
    options: dict


@dataclass
class RunResult:
    """What one run produced: evaluation points and wall times."""

    world: str
    method: str
    epsilon: float | None
    run: int
    seed: int
    points: list  # [(trajectories, success)]
    elapsed: list  # seconds since the run's start at each point
    seconds: float


def run_seed(seed: int, run: int) -> np.random.SeedSequence:
    """The seed of run ``run`` of an experiment seeded with ``seed``."""
    return np.random.SeedSequence(int(seed), spawn_key=(int(run),))


_WORLD_CACHE: dict[str, Any] = {}


def load_problem(world: str):
    """The POMDP of a world name or path (cached per process)."""
    from gdpsr_env.worlds import load_world

    key = str(world)
    if key not in _WORLD_CACHE:
        _WORLD_CACHE[key] = load_world(key)
    return _WORLD_CACHE[key]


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
        from gdpsr_agent.learner import GoalDirectedLearner, run_learning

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


# ------------------------------------------------------------------------------------ results
@dataclass
class CurveResult:
    """One curve aggregated over its runs."""

    mode: str
    epsilon: float | None
    trajectories: list
    mean: list
    std: list
    runs: int
    seconds_per_run: float

    def as_dict(self) -> dict:
        """The summary.json entry of this curve."""
        return {
            "mode": self.mode,
            "epsilon": None if self.epsilon is None else float(self.epsilon),
            "trajectories": [int(n) for n in self.trajectories],
            "mean": [float(v) for v in self.mean],
            "std": [float(v) for v in self.std],
            "runs": int(self.runs),
            "seconds_per_run": float(self.seconds_per_run),
        }


@dataclass
class ExperimentResult:
    """All runs of an experiment, with its spec and the world's oracle values."""

    spec: ExperimentSpec
    runs: list  # of RunResult, in task order
    oracle: dict
    seconds: float = 0.0

    @property
    def curves(self) -> list[CurveResult]:
        """Curves in the spec's order."""
        return summarise(self.runs, self.spec.curves)

    def summary(self) -> dict:
        """The summary.json content."""
        return {
            "world": str(self.spec.world),
            "oracle": {"mdp": float(self.oracle["mdp"]), "pomdp": float(self.oracle["pomdp"])},
            "curves": [c.as_dict() for c in self.curves],
        }


def summarise(runs: Iterable[RunResult], curves: Sequence | None = None) -> list[CurveResult]:
    """Mean and standard deviation over runs at every evaluation point of each curve.

    An evaluation point missing from some runs is averaged over the runs that have it.
    """
    groups: dict[tuple, list[RunResult]] = {}
    for r in runs:
        groups.setdefault((r.method, r.epsilon), []).append(r)
    order = list(curves) if curves is not None else list(groups)
    out = []
    for key in order:
        key = tuple(key)
        group = groups.get(key, [])
        if not group:
            continue
        ns = sorted({n for r in group for n, _ in r.points})
        mean, std = [], []
        for n in ns:
            vals = np.array([s for r in group for m, s in r.points if m == n])
            mean.append(float(vals.mean()))
            std.append(float(vals.std()))
        out.append(
            CurveResult(
                key[0],
                key[1],
                ns,
                mean,
                std,
                len(group),
                float(np.mean([r.seconds for r in group])),
            )
        )
    return out


def oracle_values(world: str, random: bool = False) -> dict:
    """MDP bound and POMDP optimum of ``world`` (and the uniform random policy's, if asked).

    All exact but a POMDP optimum too large to search (``pomdp_exact`` false: a point-based
    lower bound).
    """
    from gdpsr_env.oracle import mdp_success, pomdp_value, random_value

    pomdp = load_problem(world)
    opt = pomdp_value(pomdp)
    out = {
        "mdp": float(mdp_success(pomdp).value),
        "pomdp": float(opt),
        "pomdp_exact": bool(opt.exact),
    }
    if random:
        out["random"] = random_value(pomdp)
    return out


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


# ------------------------------------------------------------------------------------ writers
CSV_FIELDS = ("world", "mode", "epsilon", "run", "seed", "trajectories", "success", "wall_seconds")


def write_results(result: ExperimentResult, out: Path | str) -> dict[str, Path]:
    """Write ``results.csv``, ``summary.json`` and ``spec.json`` under ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "csv": out / "results.csv",
        "summary": out / "summary.json",
        "spec": out / "spec.json",
    }
    with open(paths["csv"], "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(CSV_FIELDS)
        for r in result.runs:
            writer.writerows(csv_rows(r))
    paths["summary"].write_text(json.dumps(result.summary(), indent=2) + "\n")
    spec = dataclasses.asdict(result.spec)
    spec["seconds"] = result.seconds
    spec["oracle"] = result.oracle
    paths["spec"].write_text(json.dumps(spec, indent=2) + "\n")
    return paths


def csv_rows(r: RunResult) -> list[list]:
    """The results.csv rows of one run (in :data:`CSV_FIELDS` order)."""
    eps = "" if r.epsilon is None else r.epsilon
    return [
        [r.world, r.method, eps, r.run, r.seed, n, f"{s:.6g}", f"{w:.4f}"]
        for (n, s), w in zip(r.points, r.elapsed, strict=True)
    ]


def reusable_runs(spec: ExperimentSpec, folder: Path | str) -> list[RunResult]:
    """The runs of an earlier output folder that belong to ``spec`` (for ``reuse=``).

    ``folder`` holds ``spec.json`` and ``results.csv`` (or, from an interrupted experiment,
    ``partial.csv``). Its experiment must match ``spec`` in world, budget, evaluation period,
    seed and options -- otherwise its runs would be other runs under the same names, and a
    ValueError says which field differs. Of its runs, those of ``spec``'s curves with a run
    index below ``spec.runs`` are returned.

    """
    folder = Path(folder)
    spec.validate()
    spec_path = folder / "spec.json"
    csv_path = folder / "results.csv"
    if not csv_path.is_file():
        csv_path = folder / "partial.csv"
    if not spec_path.is_file() or not csv_path.is_file():
        raise ValueError(f"{folder} holds no spec.json and results.csv (or partial.csv)")
    try:
        earlier = json.loads(spec_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{spec_path} is not readable JSON: {error}") from None
    if not isinstance(earlier, dict):
        raise ValueError(f"{spec_path} does not hold an experiment spec")
    mine = json.loads(json.dumps(dataclasses.asdict(spec)))
    for key in ("world", "budget", "eval_every", "seed", "options"):
        if earlier.get(key) != mine[key]:
            raise ValueError(
                f"{folder} is another experiment: {key} {earlier.get(key)!r} there, "
                f"{mine[key]!r} here"
            )
    wanted = set(spec.curves)
    return [
        r
        for r in read_csv(csv_path)
        if r.world == spec.world and (r.method, r.epsilon) in wanted and r.run < spec.runs
    ]


def read_csv(path: Path | str) -> list[RunResult]:
    """Read ``results.csv`` back into RunResults (for re-plotting and merging)."""
    rows: dict[tuple, RunResult] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            eps = None if row["epsilon"] == "" else float(row["epsilon"])
            key = (row["world"], row["mode"], eps, int(row["run"]))
            r = rows.get(key)
            if r is None:
                r = rows[key] = RunResult(
                    row["world"], row["mode"], eps, int(row["run"]), int(row["seed"]), [], [], 0.0
                )
            r.points.append((int(row["trajectories"]), float(row["success"])))
            r.elapsed.append(float(row["wall_seconds"]))
            r.seconds = max(r.seconds, r.elapsed[-1])
    return list(rows.values())


def markdown_table(summary: dict, at: Sequence[int] | None = None) -> str:
    """Success (mean ± std) of every curve at the given trajectory counts, as Markdown.

    Parameters
    ----------
    summary : dict
        A summary.json content.
    at : sequence of int, optional
        Trajectory counts (columns); default every 100 up to the largest evaluated.

    """
    curves = summary["curves"]
    if at is None:
        top = max((max(c["trajectories"]) for c in curves), default=0)
        at = list(range(100, top + 1, 100)) or sorted(
            {n for c in curves for n in c["trajectories"]}
        )
    head = "| curve | runs | " + " | ".join(str(n) for n in at) + " | s / run |"
    lines = [head, "|---" * (len(at) + 3) + "|"]
    for c in curves:
        vals = dict(zip(c["trajectories"], zip(c["mean"], c["std"], strict=True), strict=True))
        name = c["mode"] + ("" if c["epsilon"] is None else f" ε={c['epsilon']:g}")
        cells = [f"{vals[n][0]:.3f} ± {vals[n][1]:.3f}" if n in vals else "" for n in at]
        lines.append(
            f"| {name} | {c['runs']} | " + " | ".join(cells) + f" | {c['seconds_per_run']:.0f} |"
        )
    o = summary["oracle"]
    lines.append("| POMDP optimum | | " + " | ".join(f"{o['pomdp']:.3f}" for _ in at) + " | |")
    lines.append("| MDP bound | | " + " | ".join(f"{o['mdp']:.3f}" for _ in at) + " | |")
    return "\n".join(lines)


def paired_differences(
    runs: Iterable[RunResult], a: tuple, b: tuple, at: Sequence[int]
) -> list[tuple[int, float, float, int]]:
    """Success of curve ``a`` minus curve ``b``, run by run, at the given trajectory counts.

    Run ``r`` of every curve of an experiment starts from the same seed (the same first
    batch), so the paired difference has a much smaller spread than the two curves.

    Parameters
    ----------
    runs : iterable of RunResult
    a, b : (method, epsilon)
        The two curves.
    at : sequence of int
        Trajectory counts.

    Returns
    -------
    list of (trajectories, mean, standard error, pairs)
        Mean difference and its standard error over the runs evaluated at that count in both
        curves (standard error NaN with fewer than two pairs).

    """
    by_curve: dict[tuple, dict[int, dict[int, float]]] = {}
    for r in runs:
        by_curve.setdefault((r.method, r.epsilon), {})[r.run] = dict(r.points)
    ra, rb = by_curve.get(tuple(a), {}), by_curve.get(tuple(b), {})
    out = []
    for n in at:
        d = np.array(
            [ra[i][n] - rb[i][n] for i in sorted(set(ra) & set(rb)) if n in ra[i] and n in rb[i]]
        )
        se = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size >= 2 else float("nan")
        out.append((int(n), float(d.mean()) if d.size else float("nan"), se, int(d.size)))
    return out


def markdown_paired(runs: Sequence[RunResult], curves: Sequence, at: Sequence[int]) -> str:
    """Markdown table of every curve minus the first, paired by run (mean ± standard error)."""
    curves = [tuple(c) for c in curves]

    def name(c: tuple) -> str:
        return c[0] + ("" if c[1] is None else f" ε={c[1]:g}")

    first = curves[0]
    cols = curves[1:]
    lines = [
        "| trajectories | " + " | ".join(f"{name(c)} − {name(first)}" for c in cols) + " |",
        "|---" * (len(cols) + 1) + "|",
    ]
    diffs = [paired_differences(runs, c, first, at) for c in cols]
    for i, n in enumerate(at):
        cells = [f"{d[i][1]:+.3f} ± {d[i][2]:.3f}" if d[i][3] else "" for d in diffs]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------ presets
# The paper's settings as read in EXPERIMENTS.md: trajectories of length 11, 100 in the first
# batch then 10 per iteration, 600 in all, greedy evaluation on 100 test episodes; 100 runs per
# curve in Figure 2 and 40 in Figure 3.
_PAPER = {"budget": 600, "eval_every": 50, "seed": 0}
register_preset(
    "fig2a",
    {
        **_PAPER,
        "world": "gw25",
        "runs": 100,
        "curves": [("adaptive", 0.2), ("regular", None)],
        "description": "Figure 2(a): GW-25, goal-directed (eps 0.2) vs regular (uniform random)",
    },
)
register_preset(
    "fig2b",
    {
        **_PAPER,
        "world": "gw47",
        "runs": 100,
        "curves": [("adaptive", 0.2), ("regular", None)],
        "description": "Figure 2(b): GW-47, goal-directed (eps 0.2) vs regular",
    },
)
# Figure 2(b) and (d) run on to 2000 trajectories (40 runs, Figure 3's number): on our GW-47
# little is learned by 600 (EXPERIMENTS.md).
_LONG = {"world": "gw47", "budget": 2000, "eval_every": 100, "seed": 0, "runs": 40}
register_preset(
    "fig2b-long",
    {
        **_LONG,
        "curves": [("adaptive", 0.2), ("regular", None)],
        "description": "Figure 2(b) extended: GW-47, goal-directed (eps 0.2) vs regular, "
        "to 2000 trajectories",
    },
)
register_preset(
    "fig2c",
    {
        **_PAPER,
        "world": "gw25",
        "runs": 100,
        "curves": [("adaptive", 0.5), ("adaptive", 0.2), ("regular", None)],
        "description": "Figure 2(c): GW-25, eps 0.5 vs eps 0.2 vs regular",
    },
)
register_preset(
    "fig2d",
    {
        **_PAPER,
        "world": "gw47",
        "runs": 100,
        "curves": [("adaptive", 0.5), ("adaptive", 0.2), ("regular", None)],
        "description": "Figure 2(d): GW-47, eps 0.5 vs eps 0.2 vs regular",
    },
)
register_preset(
    "fig2d-long",
    {
        **_LONG,
        "curves": [("adaptive", 0.5), ("adaptive", 0.2), ("regular", None)],
        "description": "Figure 2(d) extended: GW-47, eps 0.5 vs eps 0.2 vs regular, "
        "to 2000 trajectories",
    },
)
register_preset(
    "fig3",
    {
        **_PAPER,
        "world": "gw25",
        "runs": 40,
        "curves": [("adaptive", e) for e in (0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)],
        "description": "Figure 3: GW-25, goal-directed learning over a sweep "
        "of epsilon (eps 1.0 = uniform random behaviour, replanned online)",
    },
)
register_preset(
    "quick",
    {
        "world": "gw25",
        "runs": 2,
        "budget": 150,
        "eval_every": 50,
        "seed": 0,
        "curves": [("adaptive", 0.2), ("regular", None)],
        "options": {"learner": {"fqi_iterations": 20}},
        "description": "smoke test: 2 runs, 150 trajectories, 20 FQI iterations",
    },
)

try:  # methods and presets of other modules register themselves on import
    import gdpsr_agent.lab.beyond  # noqa: F401
except ModuleNotFoundError as _error:  # absent: fine; present but broken: say so
    if _error.name != "gdpsr_agent.lab.beyond":
        raise
