# Multi-layer perceptron (section 3.2), full-batch gradient descent with the paper's learning rate.
name: ann
hidden: null             # one topology for every region: a list such as [10, 10], or huang (Huang's 2003
                         # two layers for the region's size); null = region_hidden below
region_hidden:           # the paper's final topologies (section 5.4); a region not named here gets huang
  upper: [10, 10]
  eyes: [15, 10]
  lower: [25]
activation: sigmoid      # sigmoid | tanh
optimizer: sgd           # sgd | adam
learning_rate: 0.01
epochs: 1500
loss_reduction: sum      # sum: batch equivalent of PyBrain's per-sample updates; mean: plain MSE
seed: ${seed}
device: cpu              # cpu | cuda
