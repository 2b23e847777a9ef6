import pickle

import numpy as np
import pytest
from sklearn.decomposition import PCA
from sklearn.preprocessing import StandardScaler
from sklearn.utils.estimator_checks import parametrize_with_checks

from retarget_lab.errors import RetargetError
from retarget_lab.pipeline.preprocess import PCAReducer, RangeScaler, Standardizer, make_region_transform

rng = np.random.default_rng(0)


def _data(n: int, d: int, rank: int | None = None, seed: int = 0) -> np.ndarray:
    """Correlated data with a decaying spectrum (like marker coordinates of one region)."""
    r = np.random.default_rng(seed)
    rank = rank or d
    latent = r.normal(size=(n, rank)) * np.geomspace(10, 0.1, rank)
    return latent @ r.normal(size=(rank, d)) + r.normal(size=d) * 50


DATASETS = [(33, 24), (33, 177), (200, 12), (50, 50), (40, 30, 6)]


def _expected_failed_checks(est):
    # allow_nan is tagged True because transform propagates NaN rows, so sklearn also feeds NaN to fit here;
    # our fit rejects NaN training frames on purpose (RetargetError). Pickling is tested below on clean data.
    return {"check_estimators_pickle": "fit rejects NaN training frames by design (transform allows NaN)"}


@parametrize_with_checks([Standardizer(), PCAReducer(), RangeScaler()], expected_failed_checks=_expected_failed_checks)
def test_sklearn_compatible(estimator, check):
    check(estimator)


# ---------------------------------------------------------------- inverses
@pytest.mark.parametrize(
    "transform",
    [
        Standardizer(),
        PCAReducer(variance=1.0),
        PCAReducer(variance=1.0, whiten=False),
        RangeScaler(),
        RangeScaler((-1, 1)),
        RangeScaler(None),
        make_region_transform(pca_variance=1.0),
        make_region_transform(standardise=False, pca_variance=None, scale=(-1, 1)),
    ],
)
@pytest.mark.parametrize("shape", [(33, 24), (200, 12)])
def test_inverse_is_exact(transform, shape):
    X = _data(*shape)
    Z = transform.fit_transform(X)
    np.testing.assert_allclose(transform.inverse_transform(Z), X, rtol=0, atol=1e-10 * np.abs(X).max())
    X_new = _data(*shape, seed=1)  # unseen data too (n_samples > n_features: full rank, exact)
    if shape[0] > shape[1]:
        np.testing.assert_allclose(transform.inverse_transform(transform.transform(X_new)), X_new, atol=1e-9)


def test_pca_inverse_projects_when_components_dropped():
    X = _data(100, 10)
    pca = PCAReducer(n_components=3).fit(X)
    back = pca.inverse_transform(pca.transform(X))
    np.testing.assert_allclose(pca.inverse_transform(pca.transform(back)), back, atol=1e-9)  # idempotent
    ref = PCA(n_components=3).fit(X)
    np.testing.assert_allclose(back, ref.inverse_transform(ref.transform(X)), atol=1e-9)


# ---------------------------------------------------------------- standardiser
def test_standardizer_matches_sklearn_and_constant_columns():
    X = _data(40, 6)
    X[:, 2] = 0.1  # constant, with a value that is not exact in binary
    np.testing.assert_allclose(Standardizer().fit_transform(X), StandardScaler().fit_transform(X), atol=1e-12)
    s = Standardizer().fit(X)
    assert s.scale_[2] == 1.0 and np.abs(s.transform(X)[:, 2]).max() < 1e-15


# ---------------------------------------------------------------- PCA
@pytest.mark.parametrize("data", DATASETS)
@pytest.mark.parametrize("threshold", [0.5, 0.8, 0.85, 0.9, 0.95, 0.99, 1.0])
def test_pca_component_count_matches_sklearn(data, threshold):
    X = _data(*data)
    ours = PCAReducer(variance=threshold).fit(X)
    theirs = PCA(n_components=threshold if threshold < 1 else None, svd_solver="full").fit(X)
    assert ours.n_components_ == theirs.n_components_
    np.testing.assert_allclose(ours.explained_variance_ratio_, theirs.explained_variance_ratio_, atol=1e-12)


def test_pca_matches_sklearn_values_and_signs():
    X = _data(60, 15)
    ours = PCAReducer(n_components=5, whiten=True).fit(X)
    theirs = PCA(n_components=5, whiten=True, svd_solver="full").fit(X)
    np.testing.assert_allclose(ours.components_, theirs.components_, atol=1e-10)
    np.testing.assert_allclose(ours.explained_variance_, theirs.explained_variance_, rtol=1e-10)
    np.testing.assert_allclose(ours.transform(X), theirs.transform(X), atol=1e-9)


def test_pca_is_deterministic():
    X = _data(33, 40)
    a, b = PCAReducer().fit(X), PCAReducer().fit(X.copy())
    np.testing.assert_array_equal(a.components_, b.components_)
    assert np.all(np.abs(a.components_).argmax(1) == np.abs(a.components_).argmax(1))
    assert np.all(a.components_[np.arange(a.n_components_), np.abs(a.components_).argmax(1)] > 0)


@pytest.mark.parametrize("data", DATASETS)
def test_whitening_gives_unit_variance(data):
    X = _data(*data)
    pca = PCAReducer(variance=0.95).fit(X)
    Z = pca.transform(X)
    np.testing.assert_allclose(Z.var(axis=0, ddof=1), 1.0, rtol=1e-9)
    np.testing.assert_allclose(Z.mean(axis=0), 0.0, atol=1e-9)
    assert not np.allclose(PCAReducer(variance=0.95, whiten=False).fit_transform(X).var(0, ddof=1), 1.0)


def test_whitening_skips_zero_variance_components():
    X = _data(20, 50)  # n <= d: the 20th component is rounding noise after centring
    Z = PCAReducer(variance=1.0).fit_transform(X)
    assert Z.shape == (20, 20) and np.abs(Z[:, -1]).max() < 1e-6


def test_pca_errors():
    X = _data(33, 40)
    with pytest.raises(RetargetError, match=r"preprocess.pca_variance: must be in \(0, 1\], got 1.5"):
        PCAReducer(variance=1.5).fit(X)
    with pytest.raises(RetargetError, match="preprocess.pca_variance"):
        PCAReducer(variance=0).fit(X)
    with pytest.raises(RetargetError) as err:
        PCAReducer(n_components=40).fit(X)
    assert str(err.value) == (
        "preprocess.pca_components: asks for 40 components but the region has only 33 training samples (at most 33)"
    )
    with pytest.raises(RetargetError, match="only 12 features"):
        PCAReducer(n_components=13).fit(_data(100, 12))
    with pytest.raises(RetargetError, match="preprocess.pca_components"):
        PCAReducer(n_components=0).fit(X)


# ---------------------------------------------------------------- range scaling
@pytest.mark.parametrize("feature_range", [(0, 1), (-1, 1), (0.1, 0.9)])
def test_range_scaler_lands_in_range(feature_range):
    X = _data(50, 8)
    Z = RangeScaler(feature_range).fit_transform(X)
    np.testing.assert_allclose(Z.min(0), feature_range[0], atol=1e-12)
    np.testing.assert_allclose(Z.max(0), feature_range[1], atol=1e-12)


def test_range_scaler_on_weights_with_constant_column():
    W = rng.uniform(0, 1, size=(33, 5))
    W[:, 3] = 0.0  # a blendshape never used in training
    s = RangeScaler((-1, 1)).fit(W)
    Z = s.transform(W)
    assert np.all(Z[:, 3] == -1)
    np.testing.assert_allclose(s.inverse_transform(Z), W, atol=1e-12)


def test_range_scaler_identity_and_errors():
    X = _data(10, 3)
    np.testing.assert_array_equal(RangeScaler(None).fit_transform(X), X)
    for bad in [(1, 0), (0, 0), (0, 1, 2)]:
        with pytest.raises(RetargetError, match="preprocess.scale"):
            RangeScaler(bad).fit(X)


# ---------------------------------------------------------------- NaN, pipeline, pickling
@pytest.mark.parametrize(
    "transform",
    [Standardizer(), PCAReducer(), RangeScaler(), make_region_transform()],
    ids=lambda t: type(t).__name__,
)
def test_nan_rows_propagate_and_fit_refuses_nan(transform):
    X = _data(40, 10)
    transform.fit(X)
    X_nan = X.copy()
    X_nan[[3, 7], 2] = np.nan
    Z = transform.transform(X_nan)
    assert np.isnan(Z[[3, 7]]).any(axis=1).all()
    assert np.isfinite(np.delete(Z, [3, 7], axis=0)).all()
    with pytest.raises(RetargetError, match=r"data: NaN in training frames: 2 of 40 rows \(rows 3, 7\)"):
        transform.fit(X_nan)


def test_pca_nan_fills_whole_row():
    X = _data(40, 10)
    X_nan = X.copy()
    X_nan[5, 0] = np.nan
    assert np.isnan(PCAReducer().fit(X).transform(X_nan)[5]).all()


def test_make_region_transform_steps():
    assert [n for n, _ in make_region_transform().steps] == ["standardise", "pca", "scale"]
    assert [n for n, _ in make_region_transform(standardise=False, pca_variance=None).steps] == ["scale"]
    pipe = make_region_transform(pca_variance=None, pca_components=4, whiten=False, scale=(-1, 1))
    Z = pipe.fit_transform(_data(33, 24))
    assert Z.shape == (33, 4) and Z.min() == pytest.approx(-1) and Z.max() == pytest.approx(1)
    assert pipe.named_steps["pca"].whiten is False


def test_pickle_roundtrip():
    X = _data(33, 20)
    pipe = make_region_transform().fit(X)
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(pipe)).transform(X), pipe.transform(X))
