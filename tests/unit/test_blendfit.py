"""blendfit (pipeline/blendfit.py) and the forward model (models/forward.py): the solves against an independent
minimisation of the stated energy, leave-one-out against refits, the rig's forward model in stabilised
coordinates, the actor-perturbation knob, saving without pickle, and the pipeline's temporal term on takes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import Bounds, minimize

from retarget_lab.data.rig_asset import load_packed_rig, load_packed_take
from retarget_lab.data.rig_session import make_rig_session
from retarget_lab.errors import RetargetError
from retarget_lab.experiments.run import run_experiment, stabilised_rig
from retarget_lab.io.model_files import load_retargeter, save_retargeter
from retarget_lab.models.forward import fit_forward, reprojection_mm
from retarget_lab.pipeline.blendfit import BlendfitRegressor, symmetry_pairs

NAMES = ("eyeBlinkLeft", "eyeBlinkRight", "jawOpen", "mouthSmile_L", "mouthSmile_R", "jawLeft", "jawRight")


def _data(seed: int, n: int = 30, p: int = 24):
    rng = np.random.default_rng(seed)
    D = rng.normal(0, 3, (p, len(NAMES)))
    W = np.clip(rng.normal(0.3, 0.3, (n, len(NAMES))), 0, 1)
    neutral = rng.normal(0, 20, p)
    return neutral + W @ D.T + rng.normal(0, 0.1, (n, p)), W, neutral, D


def _energy(model: BlendfitRegressor, x: np.ndarray, prior: np.ndarray | None):
    """The module docstring's E(w), written out from its definition (not from the solver's H and g)."""
    s = np.mean(np.sum(model.D_**2, axis=0))
    pairs, excl = symmetry_pairs(model.shape_names), model.exclusive_pairs_

    def E(w):
        e = np.sum((model.D_ @ w - (x - model.neutral_)) ** 2) / s + model.l1 * w.sum() + model.l2 * w @ w
        e += model.symmetry * sum((w[a] - w[b]) ** 2 for a, b in pairs)
        e += model.exclusion * sum(w[a] * w[b] for a, b in excl)
        return e + (0.0 if prior is None else model.temporal * np.sum((w - prior) ** 2))

    return E


def _argmin(E, k: int) -> np.ndarray:
    r = minimize(E, np.full(k, 0.5), method="L-BFGS-B", bounds=Bounds(0, 1), options={"ftol": 1e-15, "gtol": 1e-11})
    return r.x


def test_symmetry_pairs_in_any_naming():
    assert symmetry_pairs(NAMES).tolist() == [[0, 1], [3, 4]]  # jawLeft / jawRight are not halves


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_forward_loo_equals_refits(seed):
    X, W, *_ = _data(seed, n=12)
    alphas = (1e-2, 1.0, 10.0)
    _, _, alpha, loo = fit_forward(X, W, alphas)
    for a, value in zip(alphas, loo):
        errs = []
        for i in range(len(X)):
            keep = np.arange(len(X)) != i
            n0, D, _, _ = fit_forward(X[keep], W[keep], (a,))
            errs.append(np.mean((n0 + D @ W[i] - X[i]) ** 2))
        assert value == pytest.approx(np.mean(errs), rel=1e-8)
    assert alpha == alphas[int(np.argmin(loo))]


@pytest.mark.parametrize(("seed", "settings"), [(0, {}), (1, {"symmetry": 0.0, "l1": 2.0}), (2, {"exclusion": 0.4})])
def test_frames_solve_the_stated_energy(seed, settings):
    X, W, *_ = _data(seed)
    model = BlendfitRegressor(shape_names=NAMES, exclusive=(("jawLeft", "jawRight"),), **settings).fit(X, W)
    got = model.predict(X[:6])
    assert ((got >= 0) & (got <= 1)).all()
    for x, w in zip(X[:6], got):
        E = _energy(model, x, None)
        best = _argmin(E, len(NAMES))
        assert E(w) <= E(best) + 1e-7
        np.testing.assert_allclose(w, best, atol=2e-4)


def test_take_frame_by_frame_pulls_toward_the_previous_solution():
    X, W, *_ = _data(3, n=8)
    model = BlendfitRegressor(shape_names=NAMES, temporal=2.0, symmetry=1.0).fit(X, W)
    seq = model.predict_sequence(X)
    np.testing.assert_allclose(seq[0], model.predict(X[:1])[0])  # the first frame has no previous one
    for t in range(1, len(X)):
        np.testing.assert_allclose(seq[t], _argmin(_energy(model, X[t], seq[t - 1]), len(NAMES)), atol=2e-4)
    assert np.abs(np.diff(seq, axis=0)).mean() < np.abs(np.diff(model.predict(X), axis=0)).mean()


def test_whole_take_roughness_smooths_and_stays_in_bounds():
    X, W, *_ = _data(4, n=40)
    rough = BlendfitRegressor(shape_names=NAMES, solve="take", temporal=0.0, roughness=0.0).fit(X, W)
    smooth = BlendfitRegressor(shape_names=NAMES, solve="take", temporal=0.0, roughness=5.0).fit(X, W)
    a, b = rough.predict_sequence(X), smooth.predict_sequence(X)
    np.testing.assert_allclose(a, rough.predict(X), atol=1e-4)  # no coupling: the frames' own solutions
    assert np.abs(np.diff(b, n=2, axis=0)).mean() < 0.5 * np.abs(np.diff(a, n=2, axis=0)).mean()
    assert ((b >= 0) & (b <= 1)).all()


@pytest.mark.parametrize(
    ("params", "where"),
    [({"source": "mesh"}, "model.source"), ({"l1": -1.0}, "model.l1"), ({"solve": "batch"}, "model.solve")],
)
def test_bad_settings_are_one_line_errors(params, where):
    X, W, *_ = _data(0)
    with pytest.raises(RetargetError) as err:
        BlendfitRegressor(**params).fit(X, W)
    assert err.value.where == where
    with pytest.raises(RetargetError, match="data=rig"):
        BlendfitRegressor(source="rig").fit(X, W)  # no rig given


def test_non_convex_exclusion_is_refused():
    X, W, *_ = _data(0)
    with pytest.raises(RetargetError, match="non-convex"):
        BlendfitRegressor(shape_names=NAMES, l2=0.0, exclusion=50.0, exclusive=(("jawLeft", "jawRight"),)).fit(X, W)


# ------------------------------------------------------------------------------------------- on the rig
@pytest.fixture(scope="module")
def rig():
    return load_packed_rig()


@pytest.fixture(scope="module")
def take():
    times, curves = load_packed_take()
    return times[:1500], curves.iloc[:1500]  # 25 s at 60 Hz


def _session(rig, take, **knobs):
    calm = dict(noise_mm=0.0, identity_scale=0.0, expressiveness=0.0, gap_rate=0.0, n_train=20)
    return make_rig_session(rig, {"rom": take}, seed=1, **(calm | knobs))


@pytest.mark.slow
def test_rig_forward_reprojects_the_true_weights(rig, take):
    """Without noise, identity or gains the actor is the character: the rig's D in the stabiliser's frame puts
    every marker where it is, for the true weights, under head motion (the alignment works). One region: a
    region's markers also move with other regions' shapes, which its own D leaves out."""
    session = _session(rig, take)
    result = run_experiment(session, {"name": "blendfit", "source": "rig"}, {"regions": False})
    rt = result.retargeter
    frames, weights = session.complete_labelled("test")[:2]
    aligned = rt.align(frames)
    for region, (neutral, D) in stabilised_rig(rt, session.meta["forward"]).items():
        x = aligned[:, rt.region_markers_[region]].reshape(len(frames), -1)
        error = reprojection_mm(D, weights[:, rt.region_shapes_[region]], x, neutral)
        assert np.nanmax(error) < 1e-3  # mm: what is left is the rigid markers' own tiny motion
    assert result.metrics["reprojection_forward"] == "rig"
    assert set(result.metrics["reprojection_mm"]) == {"train", "val", "test"}


@pytest.mark.slow
def test_actor_perturbation_off_is_the_old_session_and_on_moves_the_markers(rig, take):
    base, off, on = _session(rig, take), _session(rig, take, actor_perturbation=0.0), None
    on = _session(rig, take, actor_perturbation=0.3)
    assert all(np.array_equal(base.takes[t], off.takes[t], equal_nan=True) for t in base.takes)
    moved = np.nanmax(np.abs(on.takes["rom"] - base.takes["rom"]))
    assert moved > 0.5  # mm
    np.testing.assert_array_equal(on.labels.drop(columns=[]).to_numpy(), base.labels.to_numpy())
    with pytest.raises(RetargetError, match="data.actor_perturbation"):
        _session(rig, take, actor_perturbation=1.5)


@pytest.mark.slow
def test_saved_blendfit_predicts_the_same_takes(rig, take, tmp_path):
    session = _session(rig, take, noise_mm=0.2)
    rt = run_experiment(session, {"name": "blendfit", "source": "labels"}).retargeter
    save_retargeter(rt, tmp_path / "model")
    back = load_retargeter(tmp_path / "model")
    frames = session.takes["rom"][:300]
    for sequence in (False, True):
        a, b = (r.predict_encoded(r.encode(frames), sequence=sequence) for r in (rt, back))
        for region in a:
            np.testing.assert_array_equal(a[region], b[region])
    seq = back.predict_encoded(back.encode(frames), sequence=True)
    alone = back.predict_encoded(back.encode(frames))
    assert any(not np.allclose(seq[r], alone[r], equal_nan=True) for r in seq)  # the temporal term acts


def test_source_rig_without_a_rig_is_an_error():
    from retarget_lab.data.embedded import make_session

    with pytest.raises(RetargetError, match="model.source: rig needs a session built from a rig"):
        run_experiment(make_session(seed=0), {"name": "blendfit", "source": "rig"})


@pytest.mark.slow
def test_check_estimator():
    from sklearn.utils.estimator_checks import check_estimator

    check_estimator(BlendfitRegressor())
