"""The two regressors compared in the paper and three beyond it (kernel ridge, a Gaussian process, scipy's
RBFInterpolator), with scikit-learn's API, and the helpers that tune them."""

from retarget_lab.models.ann import PAPER_ANN, ANNRegressor
from retarget_lab.models.gp import GPRegressor
from retarget_lab.models.krr import KRRRegressor
from retarget_lab.models.rbfi import RBFIRegressor
from retarget_lab.models.rbfn import KERNELS, SHAPED_KERNELS, RBFNRegressor, select_shape, shape_grid
from retarget_lab.models.topology import huang_topology, shrink_topologies

__all__ = [
    "PAPER_ANN",
    "KERNELS",
    "SHAPED_KERNELS",
    "ANNRegressor",
    "GPRegressor",
    "KRRRegressor",
    "RBFIRegressor",
    "RBFNRegressor",
    "huang_topology",
    "select_shape",
    "shape_grid",
    "shrink_topologies",
]
