# Multi-layer perceptron (section 3.2), the paper's preset (retarget_lab.models.ann.PAPER_ANN): PyBrain's
# BackpropTrainer, one SGD step per sample in a fresh random order every epoch, N(0, 1) initial weights.
# ANNRegressor()'s own defaults differ (full batch, Adam, the MSE): see docs/ann_training.md.
name: ann
hidden: null             # one topology for every region: a list such as [10, 10], or huang (Huang's 2003
                         # two layers for the region's size); null = region_hidden below
region_hidden:           # the paper's final topologies (section 5.4); a region not named here gets huang
  upper: [10, 10]
  eyes: [15, 10]
  lower: [25]
activation: sigmoid      # sigmoid | tanh
trainer: online          # online: PyBrain's per-sample backprop (CPU); batch: one full-batch step per epoch
init: pybrain            # pybrain: N(0, 1) for every weight and bias; uniform: U(+-1/sqrt(fan_in)) (torch's)
optimizer: sgd           # sgd | adam (adam: trainer=batch only)
learning_rate: 0.01
epochs: 1500
loss_reduction: sum      # sum: 0.5 x summed squared error (PyBrain's); mean: plain MSE (trainer=batch only)
seed: ${seed}
device: cpu              # cpu | cuda (cuda: trainer=batch only)
