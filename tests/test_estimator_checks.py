"""scikit-learn's estimator checks for both regressors."""

from sklearn.utils.estimator_checks import parametrize_with_checks

from retarget_lab.models import ANNRegressor, RBFNRegressor


def expected_failed_checks(estimator) -> dict[str, str]:
    if isinstance(estimator, RBFNRegressor):
        # The check fits on iris, which has duplicate samples: an interpolating RBFN (smooth=0) is singular
        # there by construction, and fit says so with a RetargetError (a ValueError) instead of fitting.
        return {
            "check_positive_only_tag_during_fit": "iris has duplicate rows: RBF interpolation is singular"
        }
    return {}


# The ANN uses Adam here: with the paper's settings (SGD, lr 0.01 on the summed loss) 200 samples take a step
# 200x that of 33, which saturates the sigmoids, and check_regressors_train asks for R^2 > 0.5 on 200 samples.
# 50 epochs keep the whole run short; SGD is covered by tests/test_ann.py.
@parametrize_with_checks(
    [RBFNRegressor(), ANNRegressor(optimizer="adam", learning_rate=0.05, epochs=50)],
    expected_failed_checks=expected_failed_checks,
)
def test_sklearn_compatible(estimator, check):
    check(estimator)
