"""The postprocess.* config group (retarget_lab.pipeline.postprocess): each filter against an independent
computation, composed with Hydra and real overrides, applied after a model in an experiment (labelled frames
filtered over their take), recorded in metrics.json, and the default run unchanged."""

import math

import numpy as np
import pandas as pd
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from scipy.signal import savgol_filter

from retarget_lab.cli.app import CONF_DIR
from retarget_lab.errors import RetargetError
from retarget_lab.experiments.options import check_config
from retarget_lab.experiments.run import run_experiment
from retarget_lab.pipeline.params import postprocess_options
from retarget_lab.pipeline.postprocess import ACTIVE_THRESHOLD, Postprocess, active_weights


def _compose(*overrides):
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def one_euro_reference(x: list[float], rate: float, min_cutoff: float, beta: float, d_cutoff: float) -> list[float]:
    """Casiez et al.'s (CHI 2012) one-euro filter for one signal, written as their pseudocode: one sample at a
    time, two low-pass filters with their own state."""

    def alpha(cutoff):
        te = 1.0 / rate
        tau = 1.0 / (2 * math.pi * cutoff)
        return 1.0 / (1.0 + tau / te)

    out, x_prev, dx_prev = [], None, None
    for value in x:
        if x_prev is None:
            x_prev, dx_prev = value, 0.0
            out.append(value)
            continue
        dx = (value - x_prev) * rate
        dx_hat = alpha(d_cutoff) * dx + (1 - alpha(d_cutoff)) * dx_prev
        a = alpha(min_cutoff + beta * abs(dx_hat))
        x_hat = a * value + (1 - a) * x_prev
        out.append(x_hat)
        x_prev, dx_prev = x_hat, dx_hat
    return out


def _curves(seed=0, n=200, b=4):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 120.0
    return 0.5 + 0.6 * np.sin(2 * np.pi * 1.3 * t)[:, None] * rng.uniform(0.5, 1, b) + rng.normal(0, 0.05, (n, b))


# ---------------------------------------------------------------------------------------------- the filters
@pytest.mark.parametrize(("window", "order"), [(5, 2), (9, 3), (11, 0)])
def test_savgol_is_scipys_on_each_run(window, order):
    w = _curves()
    w[80:83] = np.nan  # a gap: the runs [0, 80) and [83, 200) are filtered on their own
    w[196:] = np.nan
    w[190:196, 2:] = np.nan  # a shorter run in the columns 2 and 3 only
    post = Postprocess("savgol", {"window": window, "order": order})
    got = post.apply(w, 120.0, [np.arange(2), np.arange(2, 4)], clip=False)
    expected = np.full_like(w, np.nan)
    for a, b, cols in [(0, 80, slice(0, 4)), (83, 196, slice(0, 2)), (83, 190, slice(2, 4))]:
        expected[a:b, cols] = savgol_filter(w[a:b, cols], window, order, axis=0, mode="interp")
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    assert np.isnan(got[80:83]).all() and np.isnan(got[196:]).all()


def test_savgol_on_runs_shorter_than_its_window():
    w = _curves(n=12, b=2)
    w[6] = np.nan  # runs of 6 and 5 frames under a window of 9
    w[9] = np.nan  # and now of 6, 2 and 2
    got = Postprocess("savgol", {"window": 9, "order": 2}).apply(w, 120.0, clip=False)
    np.testing.assert_allclose(got[:6], savgol_filter(w[:6], 5, 2, axis=0, mode="interp"), atol=1e-12)
    np.testing.assert_array_equal(got[7:9], w[7:9])  # 2 frames: too short for a window > order
    np.testing.assert_array_equal(got[10:], w[10:])


@pytest.mark.parametrize(("min_cutoff", "beta", "d_cutoff", "rate"), [(1.0, 0.0, 1.0, 120.0), (0.5, 2.0, 1.5, 60.0)])
def test_one_euro_is_the_reference_loop(min_cutoff, beta, d_cutoff, rate):
    w = _curves(seed=3)
    w[100] = np.nan  # the filter starts afresh after a gap
    post = Postprocess("one_euro", {"min_cutoff": min_cutoff, "beta": beta, "d_cutoff": d_cutoff})
    got = post.apply(w, rate, clip=False)
    for j in range(w.shape[1]):
        for a, b in [(0, 100), (101, len(w))]:
            ref = one_euro_reference(list(w[a:b, j]), rate, min_cutoff, beta, d_cutoff)
            np.testing.assert_allclose(got[a:b, j], ref, rtol=0, atol=1e-12)
    assert np.isnan(got[100]).all()
    assert np.abs(np.diff(got[:100], 2, axis=0)).mean() < 0.5 * np.abs(np.diff(w[:100], 2, axis=0)).mean()


def test_clip_and_none():
    w = np.array([[-0.2, 0.5, 1.3], [np.nan, 1.0, 0.0]])
    np.testing.assert_array_equal(Postprocess("clip").apply(w, 120.0), [[0.0, 0.5, 1.0], [np.nan, 1.0, 0.0]])
    assert Postprocess("none").apply(w, 120.0) is w  # not even a copy: the default changes nothing
    assert np.nanmax(Postprocess("savgol", {"window": 3, "order": 1}).apply(np.vstack([w[:1]] * 5), 60.0)) <= 1.0


def test_active_weights_counts_above_the_threshold():
    w = np.array([[0.0, ACTIVE_THRESHOLD, 0.02, -0.5], [0.3, 0.0, 0.0, 0.0], [np.nan, 1, 1, 1]])
    assert active_weights(w) == 1.5  # 2 and 1 active in the finite frames; |w| counts, = threshold does not
    assert active_weights(np.full((2, 3), np.nan)) is None


# ---------------------------------------------------------------------------------------------- config
def test_the_group_composes_with_real_overrides():
    assert OmegaConf.to_container(_compose().postprocess) == {"name": "none"}
    cfg = _compose("postprocess=savgol", "postprocess.window=5")
    assert OmegaConf.to_container(cfg.postprocess) == {"name": "savgol", "window": 5, "order": 2}
    cfg = _compose("postprocess=one_euro", "postprocess.beta=0.5", "postprocess.min_cutoff=2")
    expected = {"name": "one_euro", "min_cutoff": 2, "beta": 0.5, "d_cutoff": 1.0}
    assert OmegaConf.to_container(cfg.postprocess) == expected
    check_config(OmegaConf.to_container(cfg, resolve=True))  # what the app checks before any work
    assert postprocess_options({"name": "savgol"}) == {"name": "savgol", "window": 9, "order": 2}
    assert postprocess_options(None) == {"name": "none"}


@pytest.mark.parametrize(
    ("overrides", "where", "problem"),
    [
        (["postprocess=savgol", "postprocess.window=8"], "postprocess.window", "must be an odd number of frames"),
        (["postprocess=savgol", "postprocess.window=1"], "postprocess.window", "must be an integer in [3, 10001]"),
        (["postprocess=savgol", "postprocess.order=9"], "postprocess.order", "must be less than postprocess.window"),
        (["postprocess=savgol", "postprocess.order=1.5"], "postprocess.order", "must be an integer in [0, 10]"),
        (["postprocess=one_euro", "postprocess.min_cutoff=0"], "postprocess.min_cutoff", "must be a number > 0"),
        (["postprocess=one_euro", "postprocess.beta=-1"], "postprocess.beta", "must be a number >= 0, got -1"),
        (["postprocess=one_euro", "postprocess.d_cutoff=abc"], "postprocess.d_cutoff", "must be a number > 0"),
        (["postprocess=clip", "+postprocess.window=5"], "postprocess.window", "unknown option"),
        (["postprocess.name=butter"], "postprocess.name", "unknown postprocess 'butter'"),
    ],
)
def test_bad_values_are_one_line(overrides, where, problem):
    cfg = OmegaConf.to_container(_compose(*overrides), resolve=True)
    with pytest.raises(RetargetError) as err:
        check_config(cfg)
    assert err.value.where == where and problem in err.value.problem and "\n" not in str(err.value)


# ---------------------------------------------------------------------------------------------- in an experiment
RBFN = {"name": "rbfn", "shape_search": False, "epsilon": 1.0}  # no shape search: fast


@pytest.fixture(scope="module")
def raw(embedded_session):
    return run_experiment(embedded_session, model=RBFN)


def test_the_default_changes_nothing(embedded_session, raw):
    """postprocess none (the default) measures the model's raw output: the predictions are rt.predict's of the
    labelled frames, and an explicit none gives the same metrics, bit for bit."""
    assert raw.metrics["postprocess"] == {"name": "none"}
    explicit = run_experiment(embedded_session, model=RBFN, postprocess={"name": "none"})
    for key in ("mse", "baseline_mse", "every_frame", "frame_errors", "active_weights", "roughness"):
        assert explicit.metrics[key] == raw.metrics[key], key
    test = raw.predictions[raw.predictions["split"] == "test"]
    for (take, frame), rows in test.groupby(["take", "frame"]):
        direct = raw.retargeter.predict(embedded_session.takes[take][[frame]])[0]
        names = list(embedded_session.shape_names)
        np.testing.assert_allclose(rows["prediction"], direct[[names.index(s) for s in rows["shape"]]], atol=1e-12)
    assert raw.metrics["roughness"]["pred"] == raw.metrics["every_frame"]["smoothness"]["pred"]


def _run_around(ok: np.ndarray, i: int) -> tuple[int, int]:
    """The run of True in `ok` holding index i."""
    start, stop = i, i + 1
    while start > 0 and ok[start - 1]:
        start -= 1
    while stop < len(ok) and ok[stop]:
        stop += 1
    return start, stop


def test_savgol_filters_labelled_frames_over_their_take(embedded_session, raw):
    post = {"name": "savgol", "window": 7, "order": 2}
    res = run_experiment(embedded_session, model=RBFN, postprocess=post)
    assert res.metrics["postprocess"] == post
    rt, names = res.retargeter, list(embedded_session.shape_names)
    test = res.predictions[res.predictions["split"] == "test"]
    checked = 0
    for (take, frame), rows in test.groupby(["take", "frame"]):
        whole = rt.predict(embedded_session.takes[take])  # the take has occlusion gaps: filtered per run
        for cols in rt.region_shapes_.values():
            ok = np.isfinite(whole[:, cols]).all(axis=1)
            start, stop = _run_around(ok, frame)
            if stop - start < 7:  # a short run gets a shorter window: the filter tests cover that
                continue
            expected = savgol_filter(whole[start:stop][:, cols], 7, 2, axis=0, mode="interp")[frame - start]
            got = rows.set_index("shape")["prediction"][[names[j] for j in cols]]
            np.testing.assert_allclose(got, np.clip(expected, 0, 1), rtol=0, atol=1e-12)
            checked += 1
    assert checked >= 0.8 * test.groupby(["take", "frame"]).ngroups * len(rt.region_shapes_)
    every = res.metrics["every_frame"]
    assert every["smoothness"]["pred"] < raw.metrics["every_frame"]["smoothness"]["pred"]
    assert res.metrics["roughness"]["pred"] == every["smoothness"]["pred"]
    assert res.metrics["mse"]["test"] != raw.metrics["mse"]["test"]


def test_clip_and_the_face_metrics(embedded_session, raw):
    res = run_experiment(embedded_session, model=RBFN, postprocess={"name": "clip"})
    test_raw = raw.predictions[raw.predictions["split"] == "test"]["prediction"].to_numpy()
    test = res.predictions[res.predictions["split"] == "test"]["prediction"].to_numpy()
    np.testing.assert_array_equal(test, np.clip(test_raw, 0, 1))
    active = res.metrics["active_weights"]
    assert active["threshold"] == ACTIVE_THRESHOLD and set(active) >= {"train", "val", "test", "every_frame"}
    frames = res.predictions[res.predictions["split"] == "test"].pivot_table(
        index=["take", "frame"], columns="shape", values="prediction"
    )
    assert active["test"]["pred"] == pytest.approx(active_weights(frames.to_numpy()))
    assert 0 < active["every_frame"]["truth"] < len(embedded_session.shape_names)
    assert set(res.metrics["roughness"]) == {"pred", "truth", "ratio"}


# ---------------------------------------------------------------------------------------------- reports and takes
@pytest.mark.slow
def test_compare_shows_sparsity_and_roughness_per_filter(embedded_session, raw, tmp_path):
    from retarget_lab.cli.app import save_run
    from retarget_lab.reports.compare import compare

    post = {"name": "savgol", "window": 7, "order": 2}
    runs = {"raw": raw, "savgol": run_experiment(embedded_session, model=RBFN, postprocess=post)}
    data = {"_target_": "retarget_lab.data.embedded.make_session", "seed": 0}
    for name, result in runs.items():
        config = {"model": RBFN, "postprocess": result.metrics["postprocess"], "data": data, "curves_format": "csv"}
        save_run(result, config, tmp_path / "runs" / name, embedded_session)
    written = compare([tmp_path / "runs"], tmp_path / "out", curves="jawOpen")
    assert {p.name for p in written} >= {"compare.md", "every_frame.png", "curves.png"}
    table = pd.read_csv(tmp_path / "out" / "runs.csv").set_index("model")
    assert list(table.index) == ["rbfn", "rbfn+savgol(7,2)"]
    for label, result in zip(table.index, runs.values(), strict=True):
        every = result.metrics["every_frame"]
        assert table.loc[label, "active_every"] == pytest.approx(every["active_weights"]["pred"])
        assert table.loc[label, "active_truth"] == pytest.approx(every["active_weights"]["truth"])
        assert table.loc[label, "active_test"] == pytest.approx(result.metrics["active_weights"]["test"]["pred"])
        assert table.loc[label, "roughness"] == pytest.approx(every["smoothness"]["pred"])
        assert table.loc[label, "test_mse"] == pytest.approx(result.metrics["mse"]["test"]["overall"])
    text = (tmp_path / "out" / "compare.md").read_text()
    assert "| active / frame (truth) | active / test frame | roughness |" in text and "| rbfn+savgol(7,2) |" in text


def _finite_runs(ok: np.ndarray) -> list[tuple[int, int]]:
    out, start = [], None
    for i, good in enumerate([*ok, False]):
        if good and start is None:
            start = i
        elif not good and start is not None:
            out.append((start, i))
            start = None
    return out


@pytest.mark.slow
def test_retarget_applies_the_models_postprocess(embedded_session, tmp_path):
    """A run with postprocess=one_euro saves it in its model folder; retarget-lab-retarget filters a take with it
    at the take's rate (here 60 Hz, not the session's 120), the same as the reference loop over the unfiltered
    curves it writes with --postprocess none --no-clip; --smooth beside it is one error line."""
    from helpers import run_cli

    from retarget_lab.io.model_files import load_retargeter
    from retarget_lab.io.trc import write_trc

    done = run_cli(
        "retarget-lab",
        "model.shape_search=false",
        "model.epsilon=1.0",
        "postprocess=one_euro",
        "postprocess.beta=0.5",
        f"hydra.run.dir={tmp_path / 'run'}",
    )
    assert done.returncode == 0, done.stderr
    take = tmp_path / "fear.trc"
    write_trc(take, embedded_session.marker_names, embedded_session.takes["fear"][::2], 60.0)
    model = str(tmp_path / "run" / "model")
    done = run_cli("retarget-lab-retarget", model, str(take), "--out", str(tmp_path / "w.csv"))
    assert done.returncode == 0 and "postprocess one_euro" in done.stdout, done.stderr
    done = run_cli(
        "retarget-lab-retarget",
        model,
        str(take),
        "--out",
        str(tmp_path / "raw.csv"),
        "--postprocess",
        "none",
        "--no-clip",
    )
    assert done.returncode == 0 and "postprocess" not in done.stdout, done.stderr
    names = list(embedded_session.shape_names)
    got = pd.read_csv(tmp_path / "w.csv")[names].to_numpy(float)
    unfiltered = pd.read_csv(tmp_path / "raw.csv")[names].to_numpy(float)
    expected = np.full_like(unfiltered, np.nan)
    for cols in load_retargeter(model).region_shapes_.values():
        for a, b in _finite_runs(np.isfinite(unfiltered[:, cols]).all(axis=1)):
            for j in cols:
                expected[a:b, j] = one_euro_reference(list(unfiltered[a:b, j]), 60.0, 1.0, 0.5, 1.0)
    # the CSV holds 6 decimals: its inputs and outputs are each off by <= 5e-7, and the filter averages
    np.testing.assert_allclose(got, np.clip(expected, 0, 1), rtol=0, atol=1.5e-6)
    done = run_cli("retarget-lab-retarget", model, str(take), "--out", str(tmp_path / "s.csv"), "--smooth", "5")
    assert done.returncode == 2 and done.stderr.strip().splitlines() == [
        "error: --smooth: the model filters with its postprocess 'one_euro'; pass --postprocess none to use --smooth"
    ]
