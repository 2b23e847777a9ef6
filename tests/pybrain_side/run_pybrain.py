"""Train one network with PyBrain itself; run by the PyBrain side venv's Python, not by pytest.

    .pybrain-venv/bin/python tests/pybrain_side/run_pybrain.py IN.npz OUT.npz

IN.npz holds X, Y (training samples), sizes ([n_in, *hidden, n_out]), activation ("sigmoid" | "tanh"),
lr, orders ((epochs, n): the samples' order in every epoch) and, per layer k, W{k} ((fan_in, fan_out), as
ANNRegressor's coefs_) and b{k}. The network is PyBrain's `buildNetwork(*sizes, hiddenclass=..., bias=True)`
(linear output, biases into every hidden and the output layer) given exactly these weights, trained by
`BackpropTrainer(net, ds, learningrate=lr, momentum=0.0)` (batchlearning=False: one update per sample) for
len(orders) epochs, its `shuffle` replaced by one that puts the samples in the given order. OUT.npz gets
`errors` (what `trainer.train()` returned every epoch), `mse_after` (the MSE over the training samples after
every epoch, from `net.activate`) and the final W{k} / b{k}.
"""

import sys

import numpy as np
import scipy

# PyBrain 0.3 does `from scipy import reshape, random, ...`: names that scipy dropped long ago. Put numpy's
# names back into scipy's namespace before the import (numpy.random included).
for _name in dir(np):
    if not _name.startswith("_") and not hasattr(scipy, _name):
        setattr(scipy, _name, getattr(np, _name))
scipy.random = np.random

from pybrain3.datasets import SupervisedDataSet  # noqa: E402
from pybrain3.structure import SigmoidLayer, TanhLayer  # noqa: E402
from pybrain3.supervised.trainers import backprop  # noqa: E402
from pybrain3.tools.shortcuts import buildNetwork  # noqa: E402

LAYERS = {"sigmoid": SigmoidLayer, "tanh": TanhLayer}


def connection(net, src: str, dst: str):
    (found,) = [c for c in net.connections[net[src]] if c.outmod is net[dst]]
    return found


def main(src: str, dst: str) -> None:
    data = np.load(src)
    X, Y, sizes = data["X"], data["Y"], [int(s) for s in data["sizes"]]
    orders = data["orders"]
    names = ["in", *(f"hidden{k}" for k in range(len(sizes) - 2)), "out"]
    net = buildNetwork(*sizes, hiddenclass=LAYERS[str(data["activation"])], bias=True)
    for k in range(len(sizes) - 1):
        # FullConnection's params are its (outdim, indim) matrix, row-major: our (in, out) matrix transposed.
        connection(net, names[k], names[k + 1]).params[:] = data[f"W{k}"].T.ravel()
        connection(net, "bias", names[k + 1]).params[:] = data[f"b{k}"]
    ds = SupervisedDataSet(sizes[0], sizes[-1])
    for x, y in zip(X, Y):
        ds.addSample(x, y)

    epoch = [0]

    def given_order(seqs: list) -> None:  # replaces random.shuffle in BackpropTrainer.train
        seqs[:] = [seqs[i] for i in orders[epoch[0]]]
        epoch[0] += 1

    backprop.shuffle = given_order
    trainer = backprop.BackpropTrainer(net, ds, learningrate=float(data["lr"]), momentum=0.0)
    errors, mse_after = [], []
    for _ in range(len(orders)):
        errors.append(trainer.train())
        out = np.array([net.activate(x) for x in X])
        mse_after.append(float(np.mean((out - Y) ** 2)))
    result = {"errors": np.array(errors), "mse_after": np.array(mse_after)}
    for k in range(len(sizes) - 1):
        result[f"W{k}"] = connection(net, names[k], names[k + 1]).params.reshape(sizes[k + 1], sizes[k]).T
        result[f"b{k}"] = connection(net, "bias", names[k + 1]).params.copy()
    np.savez(dst, **result)


if __name__ == "__main__":
    main(*sys.argv[1:3])
