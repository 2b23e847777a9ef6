# Gaussian process regression (retarget_lab.models.gp, docs/beyond_paper.md): an ARD RBF kernel (one length
# scale per PCA input) times a signal variance, plus white noise, fitted per region by maximising the log
# marginal likelihood of the training poses (scikit-learn's GaussianProcessRegressor, targets centred).
# Also gives a predictive standard deviation per frame and shape (predictions.csv column std;
# retarget-lab-retarget --uncertainty).
name: gp
ard: true                          # one length scale per input (ARD); false: one for all
n_restarts: 2                      # extra optimiser starts from random hyper-parameters
length_scale_bounds: [1.0e-2, 1.0e3]
noise_bounds: [1.0e-6, 1.0]        # noise variance, in (model-space weight units)^2
seed: ${seed}                      # the restarts' random state
