"""The regressors (the paper's RBFN and ANN, kernel ridge, a GP, RBFInterpolator), their trainers and tuners."""

from importlib import import_module

# Imported on first use (PEP 562): `models.params`, which the app reads to check a config, must not load torch.
_WHERE = {
    "PAPER_ANN": "ann",
    "ANNRegressor": "ann",
    "GPRegressor": "gp",
    "KRRRegressor": "krr",
    "KERNELS": "rbf_kernels",
    "SHAPED_KERNELS": "rbf_kernels",
    "RBFIRegressor": "rbfi",
    "RBFNRegressor": "rbfn",
    "select_shape": "rbfn",
    "shape_grid": "rbfn",
    "huang_topology": "topology",
    "shrink_topologies": "topology",
}
__all__ = list(_WHERE)  # the names __getattr__ serves


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f"{__name__}.{_WHERE[name]}"), name)


def __dir__() -> list[str]:
    return sorted([*globals(), *_WHERE])
