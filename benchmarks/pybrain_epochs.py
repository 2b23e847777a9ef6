"""Seconds per epoch of PyBrain's own BackpropTrainer; run by the PyBrain side venv's Python (benchmarks/ann_online.py).

    .pybrain-venv/bin/python benchmarks/pybrain_epochs.py IN.npz OUT.npz

IN.npz: for each network k, X{k}, Y{k} (its training rows), sizes{k} ([n_in, *hidden, n_out]); and `epochs`.
The network is `buildNetwork(*sizes, bias=True)` (sigmoid hidden layers, linear output, randomize()'s N(0, 1)),
trained by `BackpropTrainer(net, ds, learningrate=0.01, momentum=0.)` for `epochs` epochs; OUT.npz gets the
seconds per epoch of each network (trainer.train() only: no curves), wall clock and CPU time.
"""

import sys
import time

import numpy as np
import scipy

for _name in dir(np):  # PyBrain 0.3 imports numpy's names from scipy (see tests/pybrain_side/run_pybrain.py)
    if not _name.startswith("_") and not hasattr(scipy, _name):
        setattr(scipy, _name, getattr(np, _name))
scipy.random = np.random

from pybrain3.datasets import SupervisedDataSet  # noqa: E402
from pybrain3.supervised.trainers import BackpropTrainer  # noqa: E402
from pybrain3.tools.shortcuts import buildNetwork  # noqa: E402


def main(src: str, dst: str) -> None:
    data = np.load(src)
    epochs = int(data["epochs"])
    per_epoch, cpu_per_epoch = [], []
    k = 0
    while f"X{k}" in data:
        X, Y, sizes = data[f"X{k}"], data[f"Y{k}"], [int(s) for s in data[f"sizes{k}"]]
        ds = SupervisedDataSet(sizes[0], sizes[-1])
        for x, y in zip(X, Y):
            ds.addSample(x, y)
        trainer = BackpropTrainer(buildNetwork(*sizes, bias=True), ds, learningrate=0.01, momentum=0.0)
        started, cpu = time.perf_counter(), time.process_time()
        for _ in range(epochs):
            trainer.train()
        per_epoch.append((time.perf_counter() - started) / epochs)
        cpu_per_epoch.append((time.process_time() - cpu) / epochs)
        k += 1
    np.savez(dst, per_epoch=np.array(per_epoch), cpu_per_epoch=np.array(cpu_per_epoch))


if __name__ == "__main__":
    main(*sys.argv[1:3])
