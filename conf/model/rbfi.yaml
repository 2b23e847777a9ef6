# scipy's RBFInterpolator (retarget_lab.models.rbfi, docs/beyond_paper.md): RBF interpolation with a
# smoothing term and a polynomial tail. The smoothing (and eps, for the kernels that have one) are chosen per
# region by leave-one-out cross-validation on the training poses.
name: rbfi
kernel: thin_plate_spline   # thin_plate_spline | cubic | quintic | linear | multiquadric | inverse_multiquadric
                            # | inverse_quadratic | gaussian
degree: null                # polynomial tail degree (-1: none); null = scipy's default for the kernel
smoothings: [0.0, 1.0e-4, 1.0e-3, 1.0e-2, 1.0e-1, 1.0]
epsilons: [0.25, 0.5, 1.0, 2.0, 4.0]   # shape parameters, x 1 / median input distance (shaped kernels only)
