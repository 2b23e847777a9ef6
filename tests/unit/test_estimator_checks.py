"""scikit-learn's estimator checks for both regressors."""

import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

from retarget_lab.models import ANNRegressor, RBFNRegressor


def expected_failed_checks(estimator) -> dict[str, str]:
    if isinstance(estimator, RBFNRegressor):
        # The check fits on iris, which has duplicate samples: an interpolating RBFN (smooth=0) is singular
        # there by construction, and fit says so with a RetargetError (a ValueError) instead of fitting.
        return {"check_positive_only_tag_during_fit": "iris has duplicate rows: RBF interpolation is singular"}
    return {}


# ANNRegressor() exactly as a user constructs it (full batch, Adam, the MSE, 500 epochs). The earlier defaults,
# full-batch SGD with lr 0.01 on the summed loss, failed check_regressors_train (R^2 > 0.5 on 200 samples: a
# step 200x that of 33 samples saturates the sigmoids). The paper's preset (ANNRegressor.paper(), per-sample)
# is covered by tests/unit/test_ann.py and tests/reproduction/test_pybrain_equivalence.py. The RBFN's checks take
# about a second in all (fast tier); the ANN's, 500 epochs a fit, 22 s of CPU (slow tier).
@parametrize_with_checks([RBFNRegressor()], expected_failed_checks=expected_failed_checks)
def test_sklearn_compatible(estimator, check):
    check(estimator)


@pytest.mark.slow
@parametrize_with_checks([ANNRegressor()], expected_failed_checks=expected_failed_checks)
def test_sklearn_compatible_ann(estimator, check):
    check(estimator)
