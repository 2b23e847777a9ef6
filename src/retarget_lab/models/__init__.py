"""The regressors (the paper's RBFN and ANN, kernel ridge, a GP, RBFInterpolator), their trainers and tuners."""

from retarget_lab.models.ann import PAPER_ANN, ANNRegressor
from retarget_lab.models.gp import GPRegressor
from retarget_lab.models.krr import KRRRegressor
from retarget_lab.models.rbf_kernels import KERNELS, SHAPED_KERNELS
from retarget_lab.models.rbfi import RBFIRegressor
from retarget_lab.models.rbfn import RBFNRegressor, select_shape, shape_grid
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
