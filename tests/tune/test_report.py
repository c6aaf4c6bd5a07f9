"""The tuning report: real Optuna studies in memory, real summaries and series files; the PNGs and HTML read back."""

from __future__ import annotations

import base64
import math
import re
from pathlib import Path

import numpy as np
import optuna
import pytest
from matplotlib.image import imread

from merrow.config.tuning import METRIC_NAMES
from merrow.tune.report import REPORT_DIR, write_report
from merrow.tune.scores import CaseScore, SuiteScore
from merrow.tune.summary import HeldoutComparison, TuningSummary

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
EVIL = "<script>alert('x')</script> & co"
DISTRIBUTIONS: dict[str, optuna.distributions.BaseDistribution] = {
    "mpc.thrust_weight": optuna.distributions.FloatDistribution(0.01, 10.0, log=True),
    "mpc.horizon": optuna.distributions.IntDistribution(5, 40),
}


@pytest.fixture(autouse=True)
def _quiet_optuna() -> None:
    optuna.logging.set_verbosity(optuna.logging.WARNING)


def make_study(objectives: int, trials: int, constraints: bool = False) -> optuna.Study:
    # With several objectives the last is maximised.
    directions = ["minimize"] * objectives if objectives == 1 else ["minimize"] * (objectives - 1) + ["maximize"]
    study = optuna.create_study(directions=directions, study_name=EVIL)
    rng = np.random.default_rng(3)
    for number in range(trials):
        params = {"mpc.thrust_weight": float(rng.uniform(0.01, 10.0)), "mpc.horizon": int(rng.integers(5, 41))}
        first = 0.1 + params["mpc.thrust_weight"] / 10 + 0.01 * float(rng.random())
        values = [first, *[params["mpc.horizon"] / 40 + k for k in range(1, objectives)]]
        attrs: dict[str, object] = {"baseline": number == 1}
        # As Trial.set_constraint stores a constraint: under its label.
        stored = {"constraints:max collisions <= 0": first - 0.5} if constraints else {}
        study.add_trial(
            optuna.trial.create_trial(
                params=params, distributions=DISTRIBUTIONS, values=values, user_attrs=attrs, system_attrs=stored
            )
        )
    study.add_trial(
        optuna.trial.create_trial(
            state=optuna.trial.TrialState.PRUNED,
            params={"mpc.thrust_weight": 5.0, "mpc.horizon": 9},
            distributions=DISTRIBUTIONS,
        )
    )
    return study


def case(case_id: str, name: str, as_expected: bool, rms: float | None) -> CaseScore:
    metrics: dict[str, float | None] = dict.fromkeys(METRIC_NAMES)
    metrics["tracking_rms"] = rms
    metrics["thrust_effort"] = None if rms is None else 10 * rms
    verdict = "passed" if as_expected else "failed"
    return CaseScore(case_id, name, verdict, as_expected, None if as_expected else "tracking_max_error", metrics)


def write_series(folder: Path, case_id: str, scale: float) -> None:
    path = folder / "cases" / case_id
    path.mkdir(parents=True)
    t = np.linspace(0.0, 20.0, 201)
    np.savez(path / "series.npz", t=t, tracking_error=scale * (1.0 + np.sin(t)))


def make_summary(tmp_path: Path, study: optuna.Study, labels: tuple[str, ...], fly_all: bool = True) -> TuningSummary:
    default_folder = tmp_path / "heldout-default"
    tuned_folder = tmp_path / "heldout-tuned"
    for folder in (default_folder, tuned_folder):
        (folder / "cases").mkdir(parents=True)
    write_series(default_folder, "harbour", 0.4)
    write_series(tuned_folder, "harbour", 0.2)
    write_series(default_folder, "evil", 0.5)
    if fly_all:
        write_series(tuned_folder, "evil", 0.3)
    default = (case("harbour", "harbour piles", True, 0.4), case("evil", EVIL, False, 0.5))
    tuned = (case("harbour", "harbour piles", True, 0.2), case("evil", EVIL, fly_all, 0.3 if fly_all else None))
    n = len(labels)
    chosen = min(
        (t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE), key=lambda t: t.values[0]
    ).number
    return TuningSummary(
        name=EVIL,
        storage="sqlite:///out/study 1.db",
        objective_labels=labels,
        directions=tuple(d.name.lower() for d in study.directions),
        constraint_labels=("max collisions <= 0",),
        parameter_labels=("mpc.thrust_weight", "mpc.horizon"),
        trials_complete=len(study.trials) - 1,
        trials_pruned=1,
        trials_failed=0,
        trial=chosen,
        params=dict(study.trials[chosen].params),
        defaults={"mpc.thrust_weight": 1.0, "mpc.horizon": 20},
        training_default=tuple([0.3] * n),
        training_tuned=tuple([0.2] * n),
        heldout=HeldoutComparison(
            default=SuiteScore(default, tuple([0.45] * n), (0.0,)),
            tuned=SuiteScore(tuned, tuple([0.25] * n), (0.0,)),
            default_folder=default_folder,
            tuned_folder=tuned_folder,
        ),
        improvement=tuple([0.25 / 0.45] * n),
        seed=0,
        version="0.0-test",
    )


def read_png(path: Path) -> np.ndarray:
    data = path.read_bytes()
    assert data.startswith(PNG_SIGNATURE)
    image = imread(path)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
    assert np.ptp(image[..., :3]) > 0  # something is drawn
    return image


def embedded(html: str) -> list[bytes]:
    return [base64.b64decode(data) for data in re.findall(r'src="data:image/png;base64,([^"]+)"', html)]


@pytest.mark.slow  # five plots, two of them drawn twice
def test_two_objectives_write_every_plot_and_an_escaped_page(tmp_path: Path) -> None:
    study = make_study(objectives=2, trials=8, constraints=True)
    summary = make_summary(tmp_path, study, ("mean tracking_rms", "max thrust_effort"))
    path = write_report(tmp_path, study, summary)
    assert path == tmp_path / "report.html"
    folder = tmp_path / REPORT_DIR
    names = ("history.png", "importances.png", "pareto.png", "heldout.png", "tracking.png")
    for name in names:
        read_png(folder / name)
    # One history panel per objective, one above the other.
    single = imread(folder / "pareto.png")
    assert imread(folder / "history.png").shape[0] == 2 * single.shape[0]
    html = path.read_text()
    images = embedded(html)
    assert sorted(images) == sorted((folder / name).read_bytes() for name in names)
    assert "<script>" not in html
    assert "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt; &amp; co" in html
    assert "<title>merrow tune: &lt;script&gt;" in html
    assert "optuna-dashboard &#x27;sqlite:///out/study 1.db&#x27;" in html
    assert "max collisions &lt;= 0" in html
    assert "did not fly" not in html
    assert "mpc.thrust_weight" in html and "mpc.horizon" in html
    ratio = f"{0.25 / 0.45:.3g}"
    assert f'<td class="num ok">{ratio}</td>' in html  # minimised: lower is better
    assert f'<td class="num bad">{ratio}</td>' in html  # maximised: lower is worse
    assert html.count('<tr class="unexpected">') == 1


def test_one_objective_has_no_pareto_front(tmp_path: Path) -> None:
    study = make_study(objectives=1, trials=6)
    summary = make_summary(tmp_path, study, ("mean tracking_rms",))
    html = write_report(tmp_path, study, summary).read_text()
    folder = tmp_path / REPORT_DIR
    assert not (folder / "pareto.png").exists()
    assert "Pareto" not in html
    for name in ("history.png", "importances.png", "heldout.png", "tracking.png"):
        read_png(folder / name)
    assert len(embedded(html)) == 4


def test_a_single_trial_gives_a_note_instead_of_importances(tmp_path: Path) -> None:
    study = make_study(objectives=1, trials=1)
    summary = make_summary(tmp_path, study, ("mean tracking_rms",))
    html = write_report(tmp_path, study, summary).read_text()
    assert not (tmp_path / REPORT_DIR / "importances.png").exists()
    assert "needs two complete trials, the study has 1" in html
    read_png(tmp_path / REPORT_DIR / "history.png")


def test_trials_of_one_value_give_a_note_instead_of_importances(tmp_path: Path) -> None:
    study = optuna.create_study(directions=["minimize"])
    for weight in (0.1, 1.0, 5.0):
        study.add_trial(
            optuna.trial.create_trial(
                params={"mpc.thrust_weight": weight, "mpc.horizon": 10}, distributions=DISTRIBUTIONS, value=2.0
            )
        )
    summary = make_summary(tmp_path, study, ("mean tracking_rms",))
    html = write_report(tmp_path, study, summary).read_text()
    assert not (tmp_path / REPORT_DIR / "importances.png").exists()
    assert "every complete trial gave the same value" in html


def test_a_case_that_did_not_fly(tmp_path: Path) -> None:
    study = make_study(objectives=1, trials=4)
    summary = make_summary(tmp_path, study, ("mean tracking_rms",), fly_all=False)
    html = write_report(tmp_path, study, summary).read_text()
    read_png(tmp_path / REPORT_DIR / "tracking.png")
    read_png(tmp_path / REPORT_DIR / "heldout.png")
    assert "not flown" not in html  # scored, with no metrics
    rows = re.findall(r'<tr class="unexpected">(.*?)</tr>', html)
    assert len(rows) == 1 and "&lt;script&gt;" in rows[0]
    assert rows[0].count('<td class="num">-</td>') == 1  # the tuned tracking_rms


def test_the_tracking_panel_says_did_not_fly(tmp_path: Path) -> None:
    from merrow.tune.report_plots import tracking_series

    study = make_study(objectives=1, trials=2)
    summary = make_summary(tmp_path, study, ("mean tracking_rms",), fly_all=False)
    assert tracking_series(summary.heldout.tuned_folder, "evil") is None
    series = tracking_series(summary.heldout.default_folder, "evil")
    assert series is not None and math.isclose(float(series[1][0]), 0.5)
    html = write_report(tmp_path, study, summary).read_text()
    assert "did not fly: &lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt; &amp; co (tuned)" in html
    assert "harbour piles (" not in html
