# @package _global_
# The paper's final system (section 5.4) as a plain run (no -m): PCA to 85 % variance, whitened, scaled to
# [0, 1], three regions. The model groups' defaults are the paper's final models, so this file pins only the
# preprocessing (tests/sweeps/test_sweeps.py checks the composed models against section 5.4):
#   - model=rbfn (conf/model/rbfn.yaml): the multiquadric kernel, shape parameter searched (selected on val);
#   - model=ann (conf/model/ann.yaml): sigmoid hidden layers, upper 10-10, eyes 15-10, lower 25
#     (model.region_hidden), 1500 epochs of PyBrain's per-sample backprop at learning rate 0.01, N(0, 1)
#     initial weights (the paper's preset).
#   retarget-lab +sweeps=paper_final                # the RBFN
#   retarget-lab +sweeps=paper_final model=ann      # the ANN
preprocess:
  stabilise: true
  regions: true
  standardise: true
  pca_variance: 0.85
  pca_components: null
  whiten: true
  scale: [0, 1]
