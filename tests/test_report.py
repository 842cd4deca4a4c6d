"""Tests of `jaxmc.report`: statistics, timing protocol, validation, outputs, interpolation."""

import csv
import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmc
from jaxmc import report
from jaxmc._report._output import format_seconds
from jaxmc.estimators import Estimate
from jaxmc.testing import integrands

OFFSETS = np.array([0.5, -1.0, 2.5, 0.3])
ERRORS = np.array([1.0, 0.5, 1.0, 2.0])


def _key_bytes(key):
    return bytes(np.asarray(jax.random.key_data(key)))


class FakeEstimator:
    """Deterministic results per replicate, recovered from the key: replicate r of budget N
    returns mean 1 + OFFSETS[r] / sqrt(N); any other key is a warm-up call (mean 99)."""

    def __init__(self, key, replicates, make_result):
        self.index = {_key_bytes(jax.random.fold_in(key, r)): r for r in range(replicates)}
        self.make_result = make_result
        self.calls = []

    def __call__(self, key, budget):
        replicate = self.index.get(_key_bytes(key))
        self.calls.append((replicate, budget))
        scale = 1.0 / math.sqrt(budget)
        if replicate is None:
            return self.make_result(99.0, 1.0, budget)
        return self.make_result(1.0 + OFFSETS[replicate] * scale, ERRORS[replicate] * scale, budget)


def _outcome(mean, error, budget):
    return report.Outcome(mean, error)


def test_statistics_match_hand_computation(key):
    fake = FakeEstimator(key, 4, _outcome)
    result = report.convergence(
        {"fake": fake}, 1.0, [100, 400], key=key, replicates=4, progress=False
    )
    assert result.estimators == ("fake",)
    # One warm-up call (a key no replicate uses) before the four replicates of each budget.
    assert fake.calls == [(None, 100), *[(r, 100) for r in range(4)]] + [
        (None, 400),
        *[(r, 400) for r in range(4)],
    ]
    for record, budget in zip(result.for_estimator("fake"), (100, 400), strict=True):
        scale = 1.0 / math.sqrt(budget)
        assert record.budget == budget and record.num_samples == budget
        assert record.replicates == 4 and record.num_invalid == 0 and record.num_nonfinite == 0
        np.testing.assert_allclose(record.mean, 1.0 + OFFSETS.mean() * scale, rtol=1e-14)
        np.testing.assert_allclose(record.bias, OFFSETS.mean() * scale, rtol=1e-12)
        np.testing.assert_allclose(
            record.bias_standard_error, OFFSETS.std(ddof=1) * scale / 2.0, rtol=1e-12
        )
        np.testing.assert_allclose(record.rmse, np.sqrt(np.mean(OFFSETS**2)) * scale, rtol=1e-12)
        np.testing.assert_allclose(record.relative_rmse, record.rmse, rtol=1e-15)
        np.testing.assert_allclose(record.mean_standard_error, ERRORS.mean() * scale, rtol=1e-12)
        # |offset| <= 1.959964 * error for replicates 0 and 3 only.
        assert record.coverage == 0.5
        variance = OFFSETS.var(ddof=1) * scale**2
        np.testing.assert_allclose(record.variance, variance, rtol=1e-12)
        np.testing.assert_allclose(record.variance_per_sample, OFFSETS.var(ddof=1), rtol=1e-12)
        np.testing.assert_allclose(record.efficiency, 1.0 / (variance * record.seconds))
        assert record.seconds_q25 <= record.seconds <= record.seconds_q75
        assert record.compile_seconds == max(record.first_call_seconds - record.seconds, 0.0)


def test_estimate_uses_its_student_t_interval(key, dtype):
    # Offsets of 3 standard errors: inside Student's t(2) interval (t = 4.30), outside the
    # normal one (1.96); the same numbers as a tuple are never covered.
    def as_estimate(mean, error, budget):
        mean = 1.0 + 3.0 * error if mean != 99.0 else mean
        return Estimate(
            mean=jnp.asarray(mean, dtype),
            standard_deviation=jnp.asarray(error * math.sqrt(3.0), dtype),
            count=jnp.asarray(3.0, dtype),
            num_samples=jnp.asarray(300.0, dtype),
            num_invalid=jnp.asarray(1.0, dtype),
        )

    def as_tuple(mean, error, budget):
        mean = 1.0 + 3.0 * error if mean != 99.0 else mean
        return (mean, error)

    result = report.convergence(
        {
            "estimate": FakeEstimator(key, 4, as_estimate),
            "tuple": FakeEstimator(key, 4, as_tuple),
        },
        1.0,
        [100],
        key=key,
        replicates=4,
        progress=False,
    )
    estimate, pair = result.records
    assert estimate.coverage == 1.0 and pair.coverage == 0.0
    assert estimate.num_samples == 300.0 and estimate.num_invalid == 4
    assert pair.num_samples == 100.0 and pair.num_invalid == 0
    np.testing.assert_allclose(estimate.mean_standard_error, pair.mean_standard_error, rtol=1e-6)


def test_bare_means_and_channels(key):
    reference = np.array([1.0, 2.0])

    def bare(key, budget):
        return jnp.array([1.0, 2.0]) + jax.random.normal(key, (2,)) / budget

    def with_error(key, budget):
        return report.Outcome(jnp.array([1.0, 2.5]), jnp.array([1.0, 0.1]), num_samples=7)

    result = report.convergence(
        {"bare": bare, "errors": with_error},
        reference,
        [10],
        key=key,
        replicates=3,
        progress=False,
    )
    bare_record, error_record = result.records
    assert bare_record.coverage is None and bare_record.mean_standard_error is None
    assert "—" in result.table()
    # Channel 0 is covered, channel 1 (off by 5 standard errors) is not.
    assert error_record.coverage == 0.5
    np.testing.assert_allclose(error_record.rmse, math.sqrt(0.25 / 2))
    np.testing.assert_allclose(error_record.relative_rmse, math.sqrt(0.125 / 2.5))
    np.testing.assert_allclose(error_record.bias, 0.25)
    assert error_record.variance == 0.0 and error_record.efficiency == math.inf
    assert error_record.num_samples == 7.0
    assert result.reference == [1.0, 2.0]


def test_nonfinite_runs_are_counted_and_excluded(key):
    def make(fail):
        def estimator(key, budget):
            value = float(jax.random.uniform(key))
            return (math.nan if fail(value) else value), 0.1

        return estimator

    result = report.convergence(
        {"some": make(lambda value: value < 0.5)},
        0.5,
        [1],
        key=key,
        replicates=16,
        progress=False,
    )
    (record,) = result.records
    values = [float(jax.random.uniform(jax.random.fold_in(key, r))) for r in range(16)]
    finite = np.array([v for v in values if v >= 0.5])
    assert record.num_nonfinite == 16 - finite.size and record.replicates == 16
    np.testing.assert_allclose(record.mean, finite.mean(), rtol=1e-12)
    # An infinite standard error is an unbounded interval (covered); a NaN one is non-finite.
    unbounded = report.convergence(
        {"inf error": lambda key, budget: (0.5, math.inf)},
        0.25,
        [1],
        key=key,
        replicates=3,
        progress=False,
    )
    assert unbounded.records[0].coverage == 1.0
    assert unbounded.records[0].mean_standard_error == math.inf
    with pytest.raises(ValueError, match="finite mean"):
        report.convergence(
            {"nan error": lambda key, budget: (0.5, math.nan)},
            0.5,
            [1],
            key=key,
            replicates=3,
            progress=False,
        )
    with pytest.raises(ValueError, match="finite mean"):
        report.convergence(
            {"all": make(lambda value: True)}, 0.5, [1], key=key, replicates=4, progress=False
        )


def test_honest_coverage_and_monte_carlo_rate(key):
    # iid MC of a smooth Genz integrand: the reported 95% intervals must cover the exact value
    # at the nominal rate (binomial 5-sigma band), and the RMSE must fall like N^-1/2.
    integrand = integrands.genz_instance("gaussian", 3, key=jax.random.key(3))
    estimator = report.integrate_estimator(integrand, dimension=3)
    replicates = 1000
    result = report.convergence(
        {"iid": estimator},
        integrand.integral,
        [1024, 16384],
        key=key,
        replicates=replicates,
        progress=False,
    )
    band = 5.0 * math.sqrt(0.95 * 0.05 / replicates)
    for record in result.records:
        assert abs(record.coverage - 0.95) < band, record
        assert record.num_invalid == 0
    small, large = result.records
    slope = math.log(large.rmse / small.rmse) / math.log(large.num_samples / small.num_samples)
    # Each RMSE of R Gaussian errors has relative noise 1/sqrt(2R); the log ratio sqrt(2) that.
    tolerance = 5.0 * math.sqrt(2.0 / (2.0 * replicates)) / math.log(16.0)
    assert abs(slope + 0.5) < tolerance, slope


def test_integrate_estimator_compiles_once_per_budget(key):
    traces = []

    def integrand(u):
        traces.append(1)  # runs only while tracing
        return jnp.sum(u)

    estimator = report.integrate_estimator(integrand, dimension=2)
    first = estimator(key, 1024)
    after_first = len(traces)
    assert after_first > 0
    for seed in range(3):
        estimator(jax.random.fold_in(key, seed), 1024)
    assert len(traces) == after_first
    estimator(key, 2048)
    assert len(traces) > after_first
    assert set(estimator.programs) == {1024, 2048}
    assert isinstance(first, Estimate)
    with pytest.raises(TypeError, match="num_samples"):
        report.integrate_estimator(integrand, num_samples=4)


def test_jitted_outcome_and_progress_bar(key, capsys):
    @jax.jit
    def estimator(key, budget=None):
        values = jax.random.uniform(key, (256,))
        return report.Outcome(jnp.mean(values), jnp.std(values) / 16.0, jnp.asarray(256.0))

    result = report.convergence(
        {"jit": lambda key, budget: estimator(key)}, 0.5, ["tight"], key=key, replicates=4
    )
    assert "run" in capsys.readouterr().err
    (record,) = result.records
    assert record.budget == "tight" and record.num_samples == 256.0
    with pytest.raises(TypeError, match="num_samples"):
        report.convergence(
            {"bad": lambda key, budget: (0.5, 0.1)},
            0.5,
            ["tight"],
            key=key,
            progress=False,
        )


def test_sweep_stops_at_max_seconds_and_max_budget(key):
    def sleeper(key, budget):
        time.sleep(budget * 1e-5)
        return 0.5

    result = report.convergence(
        {"sleep": sleeper}, 0.5, key=key, replicates=2, max_seconds=0.03, progress=False
    )
    budgets = [record.budget for record in result.records]
    assert budgets == [1024 * 2**i for i in range(len(budgets))]
    # 1024 and 2048 sleep 10 and 20 ms; 4096 sleeps 41 ms, past the cap on its first run, so it
    # is dropped: every recorded budget ran within the cap.
    assert budgets == [1024, 2048]
    assert all(record.seconds <= 0.03 for record in result.records)
    calls = []

    def counting(key, budget):
        calls.append(budget)
        return sleeper(key, budget)

    report.convergence(
        {"sleep": counting}, 0.5, key=key, replicates=4, max_seconds=0.03, progress=False
    )
    # 5 calls (warm-up + 4) per kept budget, 2 (warm-up + the first run) for the dropped one.
    assert calls == [1024] * 5 + [2048] * 5 + [4096] * 2
    capped = report.convergence(
        {"fast": lambda key, budget: 0.5},
        0.5,
        key=key,
        replicates=2,
        max_seconds=100.0,
        max_budget=4096,
        progress=False,
    )
    assert [record.budget for record in capped.records] == [1024, 2048, 4096]
    explicit = report.convergence(
        {"sleep": sleeper},
        0.5,
        [1, 20000, 1],
        key=key,
        replicates=2,
        max_seconds=0.03,
        progress=False,
    )
    # 20000 sleeps 0.2 s on its first run: dropped, and the sweep ends there.
    assert [record.budget for record in explicit.records] == [1]


def test_sweep_skips_budgets_predicted_past_the_cap(key):
    calls = []

    def sleeper(key, budget):
        calls.append(budget)
        time.sleep(budget * 1e-5)
        return 0.5

    # 1024 sleeps ~10 ms; 8192 would take ~80 ms > 1.5 x 0.03 s by linear extrapolation, so it
    # is never called.
    result = report.convergence(
        {"sleep": sleeper},
        0.5,
        [1024, 8192],
        key=key,
        replicates=2,
        max_seconds=0.03,
        progress=False,
    )
    assert [record.budget for record in result.records] == [1024]
    assert calls == [1024] * 3
    # Budgets that are not growing numbers (a tolerance sweep) are never predicted.
    calls.clear()
    report.convergence(
        {"sleep": sleeper},
        0.5,
        [1024, 512],
        key=key,
        replicates=2,
        max_seconds=0.03,
        progress=False,
    )
    assert calls == [1024] * 3 + [512] * 3


@pytest.mark.parametrize(
    ("arguments", "error", "match"),
    [
        (dict(estimators={}), ValueError, "empty"),
        (dict(estimators=[lambda k, b: 0.0]), TypeError, "mapping"),
        (dict(estimators={"a": 3}), TypeError, "callable"),
        (dict(replicates=1), ValueError, "replicates"),
        (dict(replicates=2.0), ValueError, "replicates"),
        (dict(reference=math.nan), ValueError, "finite"),
        (dict(reference=[1.0, math.inf]), ValueError, "finite"),
        (dict(budgets=None), ValueError, "max_seconds"),
        (dict(budgets={"b": [1]}), ValueError, "missing"),
        (dict(budgets={"a": [1], "b": [1]}), ValueError, "unknown"),
        (dict(budgets=[]), ValueError, "empty"),
        (dict(budgets=5), TypeError, "sequence"),
        (dict(budgets=[(1, 2)]), TypeError, "JSON-safe"),
        (dict(max_seconds=-1.0), ValueError, "max_seconds"),
        (dict(budgets=None, max_seconds=1.0, start_budget=0), ValueError, "start_budget"),
        (dict(budgets=None, max_seconds=1.0, start_budget=8, max_budget=4), ValueError, "exceeds"),
        (dict(metadata={"f": object()}), TypeError, "JSON"),
        (dict(key=3), TypeError, "jax.random.key"),
    ],
)
def test_invalid_arguments(key, arguments, error, match):
    call = dict(
        estimators={"a": lambda k, b: 0.0}, reference=0.0, budgets=[1], key=key, progress=False
    )
    call.update(arguments)
    with pytest.raises(error, match=match):
        report.convergence(**call)


def test_invalid_results(key):
    def run(result, reference=0.0):
        return report.convergence(
            {"a": lambda k, b: result}, reference, [1], key=key, progress=False
        )

    with pytest.raises(ValueError, match="shape"):
        run(np.zeros(3), reference=[0.0, 0.0])
    with pytest.raises(TypeError, match="tuple"):
        run((0.0, 1.0, 2.0))
    with pytest.raises(TypeError, match="not numeric"):
        run("zero")


def _record(estimator, budget, seconds, rmse, **changes):
    fields = dict(
        estimator=estimator,
        budget=budget,
        num_samples=float(budget),
        replicates=4,
        seconds=seconds,
        seconds_q25=seconds,
        seconds_q75=seconds,
        first_call_seconds=seconds + 0.5,
        compile_seconds=0.5,
        mean=2.0,
        bias=0.0,
        bias_standard_error=rmse / 2.0,
        rmse=rmse,
        relative_rmse=rmse / 2.0,
        mean_standard_error=rmse,
        coverage=0.75,
        variance=rmse**2,
        variance_per_sample=rmse**2 * budget,
        efficiency=1.0 / (rmse**2 * seconds),
        num_invalid=0,
    )
    fields.update(changes)
    return report.Record(**fields)


def _hand_built():
    records = (
        _record("a", 10, 1.0, 1e-1),
        _record("a", 100, 2.0, 1e-2),
        _record("a", 1000, 4.0, 1e-3),
        _record("b", 10, 1.0, 1e-1),
        _record("b", 100, 2.0, 2e-1),
        _record("b", 1000, 4.0, 1e-2, coverage=None, mean_standard_error=None),
    )
    return report.ConvergenceReport(
        records, reference=2.0, replicates=4, title="hand | built", metadata={"d": [1, 2]}
    )


def test_time_to_error_interpolation():
    built = _hand_built()
    assert built.time_to_error(1e-2, relative=False) == {"a": 2.0, "b": 4.0}
    times = built.time_to_error(10**-1.5, relative=False)
    np.testing.assert_allclose(times["a"], math.sqrt(2.0), rtol=1e-12)
    # b rises first: the crossing lies between its 2nd and 3rd records.
    np.testing.assert_allclose(
        times["b"], 2.0 * 2.0 ** (math.log(0.2 / 10**-1.5) / math.log(20.0)), rtol=1e-12
    )
    assert built.time_to_error(1.0, relative=False) == {"a": 1.0, "b": 1.0}
    assert built.time_to_error(1e-4, relative=False) == {"a": None, "b": None}
    # relative errors are rmse / 2 here.
    assert built.time_to_error(5e-3) == {"a": 2.0, "b": 4.0}
    with pytest.raises(ValueError, match="positive"):
        built.time_to_error(0.0)


def test_error_at_time_interpolation():
    built = _hand_built()
    errors = built.error_at_time(1.5, relative=False)
    np.testing.assert_allclose(errors["a"], 10 ** (-1 - math.log(1.5) / math.log(2)), rtol=1e-12)
    assert built.error_at_time(4.0, relative=False) == {"a": 1e-3, "b": 1e-2}
    assert built.error_at_time(4.0) == {"a": 5e-4, "b": 5e-3}
    assert built.error_at_time(0.5) == {"a": None, "b": None}
    assert built.error_at_time(5.0) == {"a": None, "b": None}
    # Non-monotone timings: points are ordered by time before interpolating.
    shuffled = report.ConvergenceReport(
        (_record("c", 10, 2.0, 1e-1), _record("c", 100, 1.0, 1e-2)), 2.0, 4, None, {}
    )
    np.testing.assert_allclose(
        shuffled.error_at_time(math.sqrt(2.0), relative=False)["c"], math.sqrt(1e-3)
    )
    with pytest.raises(ValueError, match="positive"):
        built.error_at_time(math.inf)


def test_tables():
    built = _hand_built()
    text = built.table()
    lines = text.splitlines()
    assert len(lines) == 2 + len(built.records)
    # Every column right-aligned except the estimator: cells end where the rule's dashes end.
    rule_ends = [i for i, c in enumerate(lines[1]) if c == "-" and lines[1][i + 1 : i + 2] != "-"]
    for line in lines[2:]:
        for end in rule_ends[1:]:
            assert line[end] != " ", (line, end)
    assert "1 s" in text and "500 ms" in text and "0.05" in text
    assert str(built) == text
    markdown = built.table("markdown", columns=["estimator", "budget", "rmse", "coverage"])
    rows = markdown.splitlines()
    assert rows[0] == "| estimator | budget | rmse | coverage |"
    assert rows[1] == "| --- | ---: | ---: | ---: |"
    assert rows[-1] == "| b | 1000 | 0.01 | — |"
    assert all(row.startswith("| ") and row.endswith(" |") for row in rows)
    with pytest.raises(ValueError, match="unknown columns"):
        built.table(columns=["rmse", "speed"])
    with pytest.raises(ValueError, match="format"):
        built.table("html")
    assert [format_seconds(s) for s in (2.5, 3e-3, 4.5e-6, 7e-9)] == [
        "2.5 s",
        "3 ms",
        "4.5 µs",
        "7 ns",
    ]


def test_csv_and_json_round_trip(tmp_path):
    built = _hand_built()
    built = dataclasses.replace(
        built, records=built.records + (_record("c", 10, 1.0, 0.1, relative_rmse=math.inf),)
    )
    built.to_csv(tmp_path / "report.csv")
    with open(tmp_path / "report.csv", newline="") as file:
        rows = list(csv.reader(file))
    assert tuple(rows[0]) == tuple(field.name for field in dataclasses.fields(report.Record))
    assert len(rows) == 1 + len(built.records)
    assert float(rows[1][rows[0].index("rmse")]) == 0.1
    assert rows[6][rows[0].index("coverage")] == ""
    built.to_json(tmp_path / "report.json")
    loaded = report.ConvergenceReport.from_json(tmp_path / "report.json")
    assert loaded == built
    assert loaded.records[-1].relative_rmse == math.inf
    (tmp_path / "other.json").write_text('{"records": []}')
    with pytest.raises(ValueError, match="not a jaxmc.report"):
        report.ConvergenceReport.from_json(tmp_path / "other.json")


def test_measured_report_round_trips(key, tmp_path):
    result = report.convergence(
        {"x": lambda key, budget: (np.asarray(jax.random.uniform(key, (1,))), np.array([0.3]))},
        np.array([0.5]),
        [1, 2.5],
        key=key,
        replicates=3,
        progress=False,
        title="t",
        metadata={"family": "uniform", "dimension": 1, "sizes": (1, 2)},
    )
    assert result.metadata == {"family": "uniform", "dimension": 1, "sizes": [1, 2]}
    result.to_json(tmp_path / "r.json")
    assert report.ConvergenceReport.from_json(tmp_path / "r.json") == result


def test_plot_writes_png(tmp_path):
    built = _hand_built()
    figure = built.plot(tmp_path / "plot.png")
    data = (tmp_path / "plot.png").read_bytes()
    assert data.startswith(b"\x89PNG") and len(data) > 1000
    sample_axes, time_axes = figure.axes
    assert sample_axes.get_xlabel() == "samples (integrand evaluations)"
    assert time_axes.get_xlabel() == "wall time per run [s]"
    assert sample_axes.get_ylabel() == "relative RMSE"
    assert sample_axes.get_xscale() == "log" and time_axes.get_yscale() == "log"
    labels = [text.get_text() for text in sample_axes.get_legend().get_texts()]
    assert labels[:2] == ["a", "b"] and len(labels) == 4  # two estimators, two slope lines
    assert figure.get_suptitle() == "hand | built"
    absolute = built.plot(relative=False, slopes=())
    assert absolute.axes[0].get_ylabel() == "RMSE"
    with pytest.raises(ValueError, match="slopes"):
        built.plot(slopes=(math.nan,))


def test_seed_from_key(key):
    seed = report.seed_from_key(key)
    assert isinstance(seed, int) and 0 <= seed < 2**63
    assert seed == report.seed_from_key(jax.random.key(20261214))
    seeds = {report.seed_from_key(jax.random.fold_in(key, r)) for r in range(100)}
    assert len(seeds) == 100
    assert isinstance(report.seed_from_key(jax.random.PRNGKey(0)), int)
    with pytest.raises(TypeError, match="jax.random.key"):
        report.seed_from_key(0)


def test_lazy_submodule():
    assert jaxmc.report is report
    assert set(report.__all__) <= set(dir(report))
