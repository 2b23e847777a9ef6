# Multi-layer perceptron (section 3.2), full-batch gradient descent with the paper's learning rate.
name: ann
hidden: huang            # huang = Huang's (2003) two-layer topology; or a list, e.g. [10, 10];
                         # or one per region, e.g. {upper: [10, 10], eyes: [15, 10], lower: [25]}
activation: sigmoid      # sigmoid | tanh
optimizer: sgd           # sgd | adam
learning_rate: 0.01
epochs: 1500
loss_reduction: sum      # sum: batch equivalent of PyBrain's per-sample updates; mean: plain MSE
seed: ${seed}
device: cpu              # cpu | cuda
