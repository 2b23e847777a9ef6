# Kernel ridge regression, Gaussian kernel (retarget_lab.models.krr, docs/beyond_paper.md). Both
# hyper-parameters are chosen per region by exact leave-one-out cross-validation on the training poses (never
# on val or test frames). One value in a list fixes that hyper-parameter.
name: krr
alphas: [1.0e-4, 1.0e-3, 1.0e-2, 1.0e-1, 1.0]    # ridge strengths
length_scales: [0.25, 0.5, 1.0, 2.0, 4.0]         # kernel widths, x the median distance between training inputs
