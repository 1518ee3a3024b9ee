"""Campaign descriptions: what is accepted, and the clear errors of bad ones (no Dask here)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _campaign import servo

import previewctl as pc
from previewctl.campaign import load_campaign, make_plan, parse_campaign
from previewctl.errors import ConfigError

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"campain": {}}, r"unknown table \[campain\] \(did you mean \[campaign\]\?\)"),
        ({"plant": {"stifness": 1.0}}, r"unknown key plant.stifness \(did you mean stiffness\?\)"),
        ({"plant": {"stiffness": {"dist": "unifrom", "low": 1, "high": 2}}},
         r'plant.stiffness.dist: expected one of .*"uniform".*got \'unifrom\' \(did you mean "uniform"\?\)'),
        ({"plant": {"stiffness": {"dist": "uniform", "low": 2, "high": 1}}}, r"plant.stiffness: expected low < high"),
        ({"plant": {"stiffness": {"dist": "uniform", "low": 1, "hi": 2}}},
         r"unknown key plant.stiffness.hi \(did you mean high\?\)"),
        ({"plant": {"inertia_load": {"dist": "normal", "mean": 1.0, "std": 0.5}}},
         r"plant.inertia_load: the normal distribution reaches -inf, and the servo needs inertia_load > 0"),
        ({"plant": {"inertia_load": {"dist": "discrete", "values": [1.0, -0.2]}}},
         r"plant.inertia_load: the discrete distribution reaches -0.2"),
        ({"plant": {"input_gain": {"dist": "uniform", "low": -1, "high": 1}}}, r"plant.input_gain: .* reaches 0"),
        ({"plant": {"dt": {"dist": "uniform", "low": 0.1, "high": 0.3}}}, r"plant.dt: .*hold_scale"),
        ({"plant": {"model": "servomotor"}}, r'plant.model: .*did you mean "servo"'),
        ({"plant": {"model": "servo", "stiffness": 1.0, "inertia_load": -1.0}},
         r"plant.inertia_load: expected a positive number \(a physical plant\), got -1.0"),
        ({"design": [{"kind": "preview", "Q": 1, "R": 1, "horizn": 7}]}, r"unknown key design\[0\]\.horizn"),
        ({"design": [{"kind": "preview", "Q": 1, "R": 1}]}, r"design\[0\] \(preview\)\.horizon: required"),
        ({"design": [{"kind": "mrac", "Q": 1, "R": 1, "Gamma": 0.1, "horizon": 3}]},
         r"a mrac design does not take horizon"),
        ({"design": [{"kind": "apc", "Q": 1, "R": 1, "horizon": 3, "Gamma": 0.1, "options": {"lawz": "paper"}}]},
         r"unknown key design\[0\] \(apc\)\.options\.lawz \(did you mean law\?\)"),
        ({"design": [{"kind": "preview", "Q": 1, "R": 1, "horizon": 3, "axes": {"horizon": []}}]},
         r"axes.horizon: expected a non-empty list of numbers"),
        ({"design": [{"kind": "preview", "Q": 1, "R": 1, "horizon": 3}, {"kind": "preview", "Q": 2, "R": 1,
                                                                          "horizon": 3}]},
         r"'preview' is given twice"),
        ({"metrics": {"names": ["iae", "overshot_pct"]}}, r'metrics.names\[1\]: .*did you mean "overshoot_pct"'),
        ({"noise": {"std": -0.1}}, r"noise.std: expected a non-negative number, got -0.1"),
        ({"simulation": {"duration": 10.0, "steps": 5}}, r"simulation: give exactly one of duration"),
        ({"saturation": {"u_min": 1.0, "u_max": -1.0}}, r"saturation: expected u_min < u_max"),
        ({"reference": {"kind": "stepp"}}, r'reference.kind: .*did you mean "step"'),
        ({"campaign": {"sampling": "latin"}}, r'campaign.sampling: expected one of "random", "lhs"'),
    ],
)
def test_bad_descriptions_name_the_key(changes: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_campaign(servo(**changes))


def test_a_step_time_past_the_run_is_refused_and_a_drawn_one_acts_never() -> None:
    """A fixed reference or disturbance time after the run's last sample is refused by name, as in a
    ``previewctl simulate`` configuration (``1e308 / dt`` had overflowed in the plan: a traceback); a
    drawn time past the end (a distribution's tail) gives a disturbance that never acts in that case."""
    for key in ("reference", "disturbance"):
        raw = servo(**{key: {"kind": "step" if key == "reference" else "input", "value": 0.2, "time": 1e308}})
        with pytest.raises(ConfigError, match=rf"{key}.time: expected a time within the run \(0 to 20 s\), got 1e\+308"):
            make_plan(parse_campaign(raw))
    raw = servo(disturbance={"kind": "input", "value": 0.2, "time": {"dist": "uniform", "low": 10.0, "high": 1e308}})
    plan, _ = make_plan(parse_campaign(raw))
    late = plan.disturbance({"disturbance.time": 1e308})["input_disturbance"]
    early = plan.disturbance({"disturbance.time": 10.0})["input_disturbance"]
    assert not late.any() and early[round(10.0 / plan.dt):].min() == 0.2 == early.max()
    assert early[: round(10.0 / plan.dt)].max() == 0.0


def test_a_design_that_fails_on_the_nominal_model_is_named() -> None:
    # gamma = 1 is far below the servo's minimal gamma for these weights (about 8.1 for Q = 20, h = 7)
    raw = servo(design=[{"name": "tight", "kind": "preview", "Q": 20, "R": 1, "horizon": 7, "gamma": 1.0}])
    with pytest.raises(ConfigError, match=r"design 'tight': no design on the nominal model: .*gamma"):
        make_plan(parse_campaign(raw))


def test_bad_toml_and_missing_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[campaign\nseed = 1\n")
    with pytest.raises(ConfigError, match=r"bad.toml: not valid TOML"):
        load_campaign(bad)
    with pytest.raises(ConfigError, match=r"none.toml: cannot read: No such file"):
        load_campaign(tmp_path / "none.toml")


def test_grid_times_samples_and_design_axes() -> None:
    raw = servo(campaign={"samples": 3, "sampling": "random"},
                plant={"model": "servo", "stiffness": {"dist": "grid", "low": 1.0, "high": 1.5, "num": 3},
                       "input_gain": {"dist": "discrete", "values": [-1.0, -0.8]}},
                design=[{"name": "lq", "kind": "preview", "Q": 20, "R": 1, "horizon": 7,
                         "axes": {"horizon": [3, 7], "R": [1, 2]}}])
    spec = parse_campaign(raw)
    assert [d.label for d in spec.designs] == ["lq[horizon=3,R=1]", "lq[horizon=3,R=2]", "lq[horizon=7,R=1]",
                                               "lq[horizon=7,R=2]"]
    plan, table = make_plan(spec)
    # 3 grid points x 3 draws = 9 variants; the grid column holds the grid values, 3 times each
    assert plan.variants == 9 and plan.cases == 36
    stiff = table[:, plan.columns.index("plant.stiffness")]
    np.testing.assert_array_equal(stiff, np.repeat([1.0, 1.25, 1.5], 3))
    # the draws are the same at every grid point (common random numbers)
    gain = table[:, plan.columns.index("plant.input_gain")]
    np.testing.assert_array_equal(gain[:3], gain[3:6])
    assert set(gain) <= {-1.0, -0.8}


def test_distributions_follow_their_laws() -> None:
    # closed forms: uniform mean (lo+hi)/2; lognormal median; truncated normal stays in its bounds;
    # Latin hypercube: exactly one point in each of the n strata of every coordinate
    raw = servo(campaign={"samples": 4000, "sampling": "lhs"},
                plant={"model": "servo",
                       "stiffness": {"dist": "uniform", "low": 1.0, "high": 2.0},
                       "inertia_load": {"dist": "lognormal", "median": 1.5, "sigma": 0.3},
                       "inertia_motor": {"dist": "normal", "mean": 1.0, "std": 0.5, "low": 0.5, "high": 1.2}})
    plan, table = make_plan(parse_campaign(raw))
    k, jl, jm = (table[:, plan.columns.index(f"plant.{c}")] for c in ("stiffness", "inertia_load", "inertia_motor"))
    assert abs(k.mean() - 1.5) < 0.01
    assert abs(np.median(jl) - 1.5) < 0.02
    assert jm.min() >= 0.5 and jm.max() <= 1.2
    strata = np.sort(np.floor((k - 1.0) * 4000).astype(int))
    np.testing.assert_array_equal(strata, np.arange(4000))


def test_random_draws_keep_their_prefix_when_samples_grow() -> None:
    small, _ = make_plan(parse_campaign(servo(campaign={"samples": 5, "sampling": "random"})))
    big, _ = make_plan(parse_campaign(servo(campaign={"samples": 50, "sampling": "random"})))
    a = make_plan(parse_campaign(servo(campaign={"samples": 5, "sampling": "random"})))[1]
    b = make_plan(parse_campaign(servo(campaign={"samples": 50, "sampling": "random"})))[1]
    np.testing.assert_array_equal(a, b[:5])
    assert small.seed_of(3) == big.seed_of(3)


def test_matrices_with_elementwise_perturbations() -> None:
    A = [[0.9, 0.1], [0.0, 0.8]]
    raw = servo(plant={"A": A, "B": [[0.0], [1.0]], "C": [[1.0, 0.0]], "dt": 0.1,
                       "perturbation": [{"matrix": "A", "entries": "nonzero", "mode": "relative",
                                         "dist": "uniform", "low": -0.05, "high": 0.05}]})
    plan, table = make_plan(parse_campaign(raw))
    assert plan.columns == ("plant.A[0,0]", "plant.A[0,1]", "plant.A[1,1]")
    sysm = plan.plant(plan.values(table[0]))
    d = table[0]
    # relative mode: A[i, j] (1 + delta); the zero entry is not perturbed
    np.testing.assert_allclose(sysm.A, [[0.9 * (1 + d[0]), 0.1 * (1 + d[1])], [0.0, 0.8 * (1 + d[2])]], rtol=1e-15)


def test_hold_scale_is_a_timing_mismatch() -> None:
    # the plant of hold_scale s is the model sampled at s dt, labelled with the controller's dt
    raw = servo(plant={"model": "servo", "hold_scale": {"dist": "uniform", "low": 0.9, "high": 1.1}})
    plan, table = make_plan(parse_campaign(raw))
    s = table[0, 0]
    sysm = plan.plant(plan.values(table[0]))
    ref = pc.models.servomechanism(dt=0.2 * s)
    np.testing.assert_allclose(sysm.A, ref.A, rtol=1e-14)
    assert sysm.dt == pytest.approx(0.2)


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("campaign_*.toml")))
def test_the_examples_parse_and_plan(name: str) -> None:
    spec = load_campaign(EXAMPLES / name)
    plan, table = make_plan(spec)
    assert plan.cases == table.shape[0] * len(spec.designs) > 0


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("campaign_*.toml")))
def test_the_examples_run_small(name: str) -> None:
    # the example with 2 draws per grid point, in this process: every case runs to the end
    import tomllib

    from previewctl.campaign import run_serial

    raw = tomllib.loads((EXAMPLES / name).read_text())
    raw["campaign"]["samples"] = 2
    rows = run_serial(parse_campaign(raw)).to_pylist()
    assert rows and all(r["status"] in ("ok", "unsettled") for r in rows), [r["error"] for r in rows]
    assert all(np.isfinite(r["iae"]) for r in rows)


@pytest.mark.parametrize(
    ("value", "kw", "what"),
    [
        ("fast", {"positive": True}, "a positive number"),
        (-1.0, {"positive": True}, "a positive number"),
        (float("nan"), {"minimum": 0}, "a non-negative number"),
        (-0.5, {"minimum": 0}, "a non-negative number"),
        (True, {"minimum": 2}, "a number >= 2"),
        ("x", {}, "a finite number"),
    ],
)
def test_one_number_message_for_configs_and_campaigns(value: object, kw: dict, what: str) -> None:
    # one checker (previewctl._checks.number) behind both routes; the message names the key, the whole
    # expectation (whichever part the value fails) and the value given
    from previewctl import _checks
    from previewctl.config import checks as config_checks

    assert config_checks.number is _checks.number
    with pytest.raises(ConfigError, match=rf"^simulation.duration: expected {what}, got {value!r}"):
        _checks.number("simulation.duration", value, **kw)


def test_a_string_for_a_positive_number_reads_the_same_in_both_routes() -> None:
    # before the checks were shared the campaign said "a finite number" here and the config "a positive number"
    from previewctl.config import parse_config

    config = {"system": {"model": "servo"}, "design": {"Q": 20, "R": 1, "horizon": 7},
              "reference": {"kind": "step", "value": 1.0}, "simulation": {"duration": "long"}}
    with pytest.raises(ConfigError, match=r"^simulation.duration: expected a positive number, got 'long'$"):
        parse_campaign(servo(simulation={"duration": "long"}))
    with pytest.raises(ConfigError, match=r"simulation.duration: expected a positive number, got 'long'$"):
        parse_config(config)


def test_latin_hypercube_and_normal_quantiles_are_scipys_bit_for_bit() -> None:
    # the campaign draws its Latin hypercube and normal quantiles without importing scipy.stats (a second
    # of a sweep's start): the same numbers as scipy.stats.qmc.LatinHypercube and scipy.stats.norm.ppf
    import numpy as np
    from scipy import stats
    from scipy.stats import qmc

    from previewctl.campaign.distributions import Distribution, latin_hypercube

    for n, d, seed in ((1, 1, 0), (7, 2, 11), (100, 3, 2026), (1250, 5, 1)):
        expect = qmc.LatinHypercube(d=d, seed=np.random.default_rng(seed)).random(n)
        assert np.array_equal(latin_hypercube(n, d, seed), expect)
    u = np.random.default_rng(3).random(1000)
    assert np.array_equal(Distribution("normal", {"mean": 2.0, "std": 0.3}).ppf(u),
                          stats.norm.ppf(u, loc=2.0, scale=0.3))
    assert np.array_equal(Distribution("lognormal", {"median": 1.5, "sigma": 0.2}).ppf(u),
                          1.5 * np.exp(0.2 * stats.norm.ppf(u)))
