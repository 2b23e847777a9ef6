# blendfit (retarget_lab.models.blendfit, docs/beyond_paper.md#blendfit): a bounded per-frame solve of the
# weights in [0, 1] through a linear forward model per region, marker displacements (mm) ~ D w. The term
# weights are those of NVIDIA's Audio2Face-3D SDK blendshape solver's skin defaults (L1 0.5, L2 0.5,
# temporal 0.3, symmetry 100), on our scale: the data term is divided by the mean squared column norm of D,
# so its curvature is 1 on average. The preprocessing is the identity for blendfit (it solves in mm).
name: blendfit
source: labels          # labels: D fitted on the labelled poses (ridge) | rig: D from the rig (data=rig), no labels
alphas: [1.0e-3, 1.0e-2, 1.0e-1, 1.0, 10.0]   # ridge strengths of the labels' D, chosen by leave-one-out
l1: 0.5                 # sum(w): sparsity (Audio2Face-3D SDK default)
l2: 0.5                 # |w|^2 (Audio2Face-3D SDK default)
temporal: 0.3           # |w_t - w_(t-1)|^2 on takes (Audio2Face-3D SDK default)
symmetry: 100.0         # (w_Left - w_Right)^2 of every Left/Right pair by name (Audio2Face-3D SDK default)
exclusion: 0.25         # w_a w_b of each exclusive pair (ours; below l2 keeps the solve convex)
exclusive:              # pairs that should not act together (names in any convention; absent ones skipped)
  - [jawLeft, jawRight]
  - [mouthLeft, mouthRight]
  - [mouthSmileLeft, mouthFrownLeft]
  - [mouthSmileRight, mouthFrownRight]
  - [eyeLookUpLeft, eyeLookDownLeft]
  - [eyeLookUpRight, eyeLookDownRight]
solve: frame            # takes: frame (causal, frame by frame) | take (the whole take at once, L-BFGS-B)
roughness: 0.0          # solve=take: |w_(t+1) - 2 w_t + w_(t-1)|^2 (Rackovic et al.'s second difference)
