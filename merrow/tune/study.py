"""The Optuna study of a tuning file: its storage, its sampler, and the loop that asks, runs and tells trials.

The study lives in a real database: ``sqlite:///OUT/study.db`` by default, any
SQLAlchemy URL (``postgresql://...``) for a shared one; ``optuna-dashboard URL`` opens it.
Trials are asked for in batches of ``search.batch``, run in parallel (worker processes
or a Dask cluster, :func:`run_batch`) and told back in trial order, and the sampler is
seeded afresh before each batch from the seed and the number of trials so far: the same
file and seed give the same study on any number of workers.

A trial's state says what happened: ``COMPLETE`` (every training case flew; its
constraint values, <= 0 met, are set with ``Trial.set_constraint`` under each
constraint's label, which TPE and NSGA-II read, and kept in file order in the user
attribute ``constraints``), ``PRUNED`` (stopped at a constraint known missed,
``pruned_by``), ``FAIL`` (its run broke: ``error``; or the study was stopped while it ran:
no ``error``, and the same values are queued to run first, at once or on ``--resume``). Every
trial keeps its cases' scores in the user attribute ``cases``.
"""

from __future__ import annotations

import logging
import multiprocessing
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
from optuna.distributions import BaseDistribution, FloatDistribution, IntDistribution
from optuna.trial import FrozenTrial, TrialState

from merrow.check.execute import connect, stop_pool, thread_limits, worker_init
from merrow.config.tuning import ParameterConfig, SearchConfig
from merrow.signals import checkpoint
from merrow.tune.evaluate import Evaluate, TrialTask, evaluate, evaluation_key
from merrow.tune.scores import SuiteScore
from merrow.tune.setup import Tuning

__all__ = [
    "STUDY_FILE",
    "StudyError",
    "TrialOutcome",
    "count_budget",
    "default_storage",
    "distributions",
    "make_sampler",
    "open_study",
    "optimise",
    "shown_url",
]

logger = logging.getLogger(__name__)

STUDY_FILE = "study.db"
"""The SQLite file of a study in its output folder."""

_POLL = 0.2  # s between two looks at the running trials (and the stop signals)


class StudyError(RuntimeError):
    """The study cannot be opened as asked (it exists without --resume, or was made from another tuning file)."""


def default_storage(out: Path) -> str:
    """The SQLite URL of the study file in the output folder."""
    return f"sqlite:///{(Path(out) / STUDY_FILE).resolve()}"


def shown_url(url: str) -> str:
    """A storage URL as it may be printed and written to files: its password hidden."""
    try:
        from sqlalchemy.engine import make_url

        return str(make_url(url).render_as_string(hide_password=True))
    except Exception:  # not a URL SQLAlchemy reads: opening it reports that
        return url


def _storage(url: str) -> optuna.storages.BaseStorage:
    if url.startswith("sqlite"):
        # A reader (optuna-dashboard) may hold the file for a moment: wait instead of failing.
        return optuna.storages.RDBStorage(url, engine_kwargs={"connect_args": {"timeout": 60}})
    return optuna.storages.RDBStorage(url)


def distributions(parameters: Sequence[ParameterConfig]) -> dict[str, BaseDistribution]:
    """Optuna's distribution of each parameter, by name."""
    result: dict[str, BaseDistribution] = {}
    for parameter in parameters:
        log = parameter.scale == "log"
        if parameter.integer:
            result[parameter.label] = IntDistribution(int(parameter.low), int(parameter.high), log=log)
        else:
            result[parameter.label] = FloatDistribution(parameter.low, parameter.high, log=log)
    return result


def make_sampler(search: SearchConfig, objectives: int, seed: int) -> optuna.samplers.BaseSampler:
    """The sampler of ``search.sampler`` for this many objectives, seeded with ``seed``.

    TPE and NSGA-II read the constraint values each trial sets (``Trial.set_constraint``).
    """
    kind = search.sampler
    if kind == "auto":
        kind = "tpe" if objectives == 1 else "nsga2"
    if kind == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if kind == "nsga2":
        return optuna.samplers.NSGAIISampler(population_size=search.startup_trials, seed=seed)
    return optuna.samplers.TPESampler(n_startup_trials=search.startup_trials, seed=seed, multivariate=True)


def _batch_seed(seed: int, trials: int) -> int:
    return (seed * 1_000_003 + trials) % (2**32)


def open_study(tuning: Tuning, storage: str, resume: bool) -> optuna.Study:
    """Create the study, or load it to go on with ``resume``.

    Raises:
        StudyError: A study of this name exists and ``resume`` is off, or it was made
            from a tuning file with other parameters, suites or objectives.
    """
    config = tuning.config
    store = _storage(storage)
    names = {summary.study_name for summary in optuna.get_all_study_summaries(store, include_best_trial=False)}
    if config.name in names:
        if not resume:
            raise StudyError(
                f"{shown_url(storage)} holds a study {config.name!r} already: --resume to go on with it, "
                "or give another --out (or --storage)"
            )
        study = optuna.load_study(study_name=config.name, storage=store)
        made_from = study.user_attrs.get("tuning_digest")
        if made_from != tuning.digest():
            raise StudyError(
                f"the study {config.name!r} in {shown_url(storage)} was made from another tuning file (its parameters, "
                "vehicle, suites, objectives or seed differ): give another --out (or --storage) for this one"
            )
        return study
    from merrow import __version__

    study = optuna.create_study(
        storage=store,
        study_name=config.name,
        directions=[objective.direction for objective in config.objectives],
        sampler=make_sampler(config.search, len(config.objectives), config.search.seed),
    )
    study.set_user_attr("tuning_digest", tuning.digest())
    study.set_user_attr("tuning_file", str(tuning.path))
    study.set_user_attr("vehicle_file", str(tuning.vehicle_path))
    study.set_user_attr("objectives", [objective.label for objective in config.objectives])
    study.set_user_attr("constraints", [constraint.label for constraint in config.constraints])
    study.set_user_attr("seed", config.search.seed)
    study.set_user_attr("merrow_version", __version__)
    return study


def count_budget(study: optuna.Study) -> int:
    """Trials that count against the budget: complete, pruned, and failed with an ``error`` (not interrupted)."""
    return sum(
        1
        for trial in study.get_trials(deepcopy=False)
        if trial.state in (TrialState.COMPLETE, TrialState.PRUNED)
        or (trial.state == TrialState.FAIL and "error" in trial.user_attrs)
    )


def _again(study: optuna.Study, trial: FrozenTrial | optuna.Trial) -> None:
    """Queue an interrupted trial's values to run first (a baseline stays the baseline)."""
    study.enqueue_trial(trial.params, user_attrs={"baseline": True} if trial.user_attrs.get("baseline") else None)


def _requeue_interrupted(study: optuna.Study) -> None:
    """Trials left running by a study whose process ended: failed (without ``error``), queued again."""
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        study.tell(trial.number, state=TrialState.FAIL, skip_if_finished=True)
        _again(study, trial)


def _queue_baseline(study: optuna.Study, tuning: Tuning) -> None:
    if not tuning.config.search.baseline or not tuning.defaults_in_range():
        return
    if any(trial.user_attrs.get("baseline") for trial in study.get_trials(deepcopy=False)):
        return
    values = {
        parameter.label: int(tuning.defaults[parameter.label])
        if parameter.integer
        else tuning.defaults[parameter.label]
        for parameter in tuning.config.parameters
    }
    study.enqueue_trial(values, user_attrs={"baseline": True})


@dataclass(frozen=True)
class TrialOutcome:
    """What running one trial gave: a score, or the error that broke it (``Type: message``)."""

    score: SuiteScore | None
    error: str | None = None


def _tell(
    study: optuna.Study,
    trial: optuna.Trial,
    outcome: TrialOutcome,
    labels: Sequence[str],
    objectives: Sequence[str],
) -> None:
    """Tell a trial's outcome; ``labels`` are the constraints', ``objectives`` the objectives' labels."""
    if outcome.score is None:
        trial.set_user_attr("error", outcome.error or "the trial's run broke")
        study.tell(trial, state=TrialState.FAIL)
        return
    score = outcome.score
    trial.set_user_attr("cases", [case.to_json() for case in score.cases])
    trial.set_user_attr("constraints", list(score.constraints))  # in the file's order, for the report
    for label, value in zip(labels, score.constraints, strict=True):
        trial.set_constraint(label, value)
    missed = next((label for label, value in zip(labels, score.constraints, strict=True) if value > 0), None)
    pruned_by = score.pruned_by or (missed if None in score.objectives else None)
    if pruned_by is not None:  # a case missed a constraint (and, at the last case, gave nothing to score)
        trial.set_user_attr("pruned_by", pruned_by)
        study.tell(trial, state=TrialState.PRUNED)
        return
    if None in score.objectives:
        metrics = sorted(
            {
                objective.split(" ", 1)[-1]
                for objective, value in zip(objectives, score.objectives, strict=True)
                if value is None
            }
        )
        cases = [case.name for case in score.cases if any(case.metrics.get(metric) is None for metric in metrics)]
        trial.set_user_attr("error", f"no {', '.join(metrics)} to score from {', '.join(cases) or 'any case'}")
        study.tell(trial, state=TrialState.FAIL)
        return
    study.tell(trial, [float(value) for value in score.objectives if value is not None])


Runner = Callable[[Sequence[TrialTask]], list[TrialOutcome]]
"""Runs a batch of trials and gives their outcomes in the same order."""


def _run_here(tasks: Sequence[TrialTask], evaluate_trial: Evaluate) -> list[TrialOutcome]:
    outcomes = []
    for task in tasks:
        checkpoint()
        try:
            outcomes.append(TrialOutcome(evaluate_trial(task)))
        except Exception as exc:  # one broken trial must not end the study
            outcomes.append(TrialOutcome(None, f"{type(exc).__name__}: {exc}"))
    return outcomes


def _collect(futures: Sequence[Any], cancel: Callable[[], None]) -> list[TrialOutcome]:
    """The outcomes of a batch's futures (local or Dask) once all are done; a stop cancels them."""
    try:
        while not all(future.done() for future in futures):
            checkpoint()
            time.sleep(_POLL)
    except BaseException:
        cancel()
        raise
    outcomes = []
    for future in futures:
        try:
            outcomes.append(TrialOutcome(future.result()))
        except Exception as exc:  # a crash in the trial, or its worker died
            outcomes.append(TrialOutcome(None, f"{type(exc).__name__}: {exc}"))
    return outcomes


def _died(outcome: TrialOutcome) -> bool:
    return outcome.score is None and (outcome.error or "").startswith("BrokenProcessPool")


class _Pool:
    """Local worker processes (``spawn``, one BLAS thread each), started once.

    A worker that dies (a crash in native code, killed) breaks the pool and every trial in
    flight with it: the pool is renewed and each of those trials runs again alone, so only
    the one that kills its worker is failed.
    """

    def __init__(self, workers: int, evaluate_trial: Evaluate) -> None:
        self.workers = workers
        self.evaluate_trial = evaluate_trial
        self.pool: ProcessPoolExecutor | None = None

    def _run(self, tasks: Sequence[TrialTask]) -> list[TrialOutcome]:
        # The workers start on submit, not with the pool: the limits must be set then.
        with thread_limits():
            if self.pool is None:
                self.pool = ProcessPoolExecutor(
                    max_workers=self.workers,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=worker_init,
                )
            pool = self.pool
            futures: list[Future[SuiteScore]] = [pool.submit(self.evaluate_trial, task) for task in tasks]
        outcomes = _collect(futures, self.close)
        if any(_died(outcome) for outcome in outcomes):
            self.close()
        return outcomes

    def __call__(self, tasks: Sequence[TrialTask]) -> list[TrialOutcome]:
        outcomes = self._run(tasks)
        if len(tasks) > 1:
            for index, outcome in enumerate(outcomes):
                if _died(outcome):
                    outcomes[index] = self._run([tasks[index]])[0]
        for index, outcome in enumerate(outcomes):
            if _died(outcome):
                outcomes[index] = TrialOutcome(
                    None, "WorkerDied: the worker process running the trial died (a crash in native code, or killed)"
                )
        return outcomes

    def close(self) -> None:
        if self.pool is not None:
            stop_pool(self.pool)
            self.pool = None


class _Cluster:
    """Trials on the workers of a Dask cluster (scratch folders there; only the scores come back)."""

    def __init__(self, client: Any, evaluate_trial: Evaluate) -> None:
        self.client = client
        self.evaluate_trial = evaluate_trial

    def __call__(self, tasks: Sequence[TrialTask]) -> list[TrialOutcome]:
        import dataclasses
        import uuid

        tag = uuid.uuid4().hex[:8]
        futures = [
            self.client.submit(
                self.evaluate_trial,
                dataclasses.replace(task, folder=None),
                key=f"merrow-trial-{task.number}-{tag}",
                pure=False,
            )
            for task in tasks
        ]
        return _collect(futures, lambda: self.client.cancel(futures))


Progress = Callable[[FrozenTrial, int, int], None]
"""Called after each trial is told with the trial, the trials counted so far and the budget."""


def optimise(
    tuning: Tuning,
    study: optuna.Study,
    out: Path,
    *,
    trials: int | None = None,
    workers: int = 2,
    cluster: str | Any | None = None,
    progress: Progress | None = None,
    evaluate_trial: Evaluate = evaluate,
    connect_timeout: float = 10.0,
) -> None:
    """Run trials until the study has ``trials`` (default: the file's budget).

    Args:
        tuning: The loaded tuning file.
        study: From :func:`open_study`.
        out: The output folder (the cases' outputs go to ``out/evaluations/<key>/``).
        trials: The budget; None: ``search.trials``.
        workers: Local worker processes (1: in this process); ignored with ``cluster``.
        cluster: Address of a Dask scheduler, or a ``distributed.Client`` (left open).
        progress: Called after each trial (see :data:`Progress`).
        evaluate_trial: What scores a trial (a module-level function for worker processes).
        connect_timeout: Seconds to wait for the Dask scheduler and its first worker.

    Raises:
        KeyboardInterrupt: A stop signal; the trials it interrupted are marked and queued again.
        merrow.check.execute.ClusterError: The cluster cannot be used.
    """
    config = tuning.config
    budget = config.search.trials if trials is None else trials
    space = distributions(config.parameters)
    _requeue_interrupted(study)
    _queue_baseline(study, tuning)
    client = connect(cluster, connect_timeout) if isinstance(cluster, str) else cluster
    runner: Runner
    if client is not None:
        runner = _Cluster(client, evaluate_trial)
    elif workers > 1:
        runner = _Pool(workers, evaluate_trial)
    else:
        runner = lambda tasks: _run_here(tasks, evaluate_trial)  # noqa: E731 - the same call as the others
    labels = [constraint.label for constraint in config.constraints]
    objectives = [objective.label for objective in config.objectives]
    asked: list[optuna.Trial] = []
    try:
        while (done := count_budget(study)) < budget:
            # Seeded by the trials counted so far: a resumed study asks what an unstopped one would.
            study.sampler = make_sampler(config.search, len(config.objectives), _batch_seed(config.search.seed, done))
            asked = [study.ask(space) for _ in range(min(config.search.batch, budget - done))]
            tasks: dict[str, TrialTask] = {}  # one run per set of values: equal values share a folder
            keys = []
            for trial in asked:
                values = {name: trial.params[name] for name in space}
                overrides = tuning.vehicle_overrides(values)
                trial.set_user_attr("overrides", list(overrides))
                key = evaluation_key(overrides)
                keys.append(key)
                if key not in tasks:
                    tasks[key] = TrialTask(
                        trial.number,
                        tuning.cases(tuning.training, values),
                        str(Path(out) / "evaluations" / key),
                        config.objectives,
                        config.constraints,
                    )
            outcomes = dict(zip(tasks, runner(list(tasks.values())), strict=True))
            while asked:
                trial = asked[0]
                _tell(study, trial, outcomes[keys.pop(0)], labels, objectives)
                asked.pop(0)
                if progress is not None:
                    progress(study.get_trials(deepcopy=False)[trial.number], count_budget(study), budget)
    except KeyboardInterrupt:
        for trial in asked:  # asked, not told: failed without an error, run again first
            if study.get_trials(deepcopy=False)[trial.number].state == TrialState.RUNNING:
                study.tell(trial, state=TrialState.FAIL)
                _again(study, trial)
        raise
    finally:
        if isinstance(runner, _Pool):
            runner.close()
        if client is not None and client is not cluster:
            client.close()
