"""The paper's searches as library functions: sizes and shapes of what they return, on a tiny configuration."""

import numpy as np
import pytest

from retarget_lab.experiments.search import encode_session, paper_ann_search, rbf_kernel_study, search_start
from retarget_lab.models import KERNELS, select_shape, shape_grid, shrink_topologies


def test_ann_search_tiny(embedded_session):
    epochs = 4
    result = paper_ann_search(embedded_session, variances=(0.85,), epochs=epochs, start=(10, 10))
    nets, curves = result.networks, result.curves
    per_region = len(shrink_topologies((10, 10)))  # (10, 10), (10, 5), (5, 10), (5, 5), (10,), (5,)
    assert per_region == 6
    assert len(nets) == 3 * per_region and nets["network"].tolist() == list(range(len(nets)))
    assert sorted(nets["region"].unique()) == sorted(embedded_session.regions)
    assert set(nets["hidden"]) == {"10-10", "10-5", "5-10", "5-5", "10", "5"}
    assert (nets["epochs_trained"] == epochs).all() and (nets["stop_reason"] == "epochs").all()
    assert nets["best_test_epoch"].between(1, epochs).all() and nets["best_val_epoch"].between(1, epochs).all()
    assert len(curves) == len(nets) * 3 * epochs
    assert set(curves.columns) == {"network", "region", "split", "epoch", "mse"}
    assert set(curves["split"]) == {"train", "val", "test"}
    one = curves[(curves["network"] == 0) & (curves["split"] == "test")]
    assert one["epoch"].tolist() == list(range(1, epochs + 1))
    assert one["mse"].iloc[-1] == pytest.approx(nets.loc[0, "final_test_mse"])
    assert np.isfinite(curves["mse"]).all()


def test_ann_search_default_start_is_rounded_huang(embedded_session):
    result = paper_ann_search(embedded_session, variances=(0.8, 0.95), regions=["upper"], epochs=2)
    _, encoded = encode_session(embedded_session, 0.8)
    x, y = encoded["train"]["upper"]
    start = search_start(y.shape[1], len(x))
    assert all(h % 5 == 0 for h in start)
    assert len(result.networks) == 2 * len(shrink_topologies(start))
    assert len(result.curves) == len(result.networks) * 3 * 2
    inputs = result.networks.groupby("pca_variance")["n_inputs"].first()
    assert inputs[0.8] < inputs[0.95]  # more variance kept, more PCA inputs


def test_rbf_kernel_study_tiny_equals_select_shape(embedded_session):
    table = rbf_kernel_study(
        embedded_session,
        kernels=("multiquadric", "linear"),
        variances=(0.85,),
        regions=("upper",),
        width=0.05,
        step=0.01,
    )
    rt, encoded = encode_session(embedded_session, 0.85)
    x, y = encoded["train"]["upper"]
    grid = shape_grid(x, 0.05, 0.01)
    assert len(table) == len(grid) + 1
    assert list(table.columns) == ["kernel", "region", "pca_variance", "epsilon", "val_mse", "test_mse"]
    mq = table[table["kernel"] == "multiquadric"]
    np.testing.assert_allclose(mq["epsilon"], grid)
    _, errors = select_shape(x, y, *encoded["test"]["upper"], "multiquadric", grid)
    np.testing.assert_allclose(mq["test_mse"], errors / rt.target_gain**2, rtol=1e-8)
    assert np.isnan(table.loc[table["kernel"] == "linear", "epsilon"]).all()


def test_rbf_kernel_study_sizes(embedded_session):
    table = rbf_kernel_study(embedded_session, variances=(0.8,), width=0.02, step=0.01)
    assert set(table["kernel"]) == set(KERNELS) and set(table["region"]) == set(embedded_session.regions)
    assert len(table) == 3 * (3 * 5 + 4)  # 3 regions x (3 shaped kernels x 5 grid values + 4 shape-free)
