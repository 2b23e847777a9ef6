# The paper's preprocessing (section 4.1): stabilise on the 7 rigid markers, three regions, standardise,
# PCA to 85% variance, whiten, scale inputs and targets to [0, 1].
stabilise: true
refine_iterations: 0     # > 0: robust re-weighted refinement of the rigid alignment (the paper's ICP step)
regions: true            # false: the whole face as one region
standardise: true
pca_variance: 0.85       # 0.80 / 0.85 / 0.90 / 0.95 in the paper; null = no PCA
pca_components: null     # an integer count overrides pca_variance
whiten: true
scale: [0, 1]            # [0, 1], [-1, 1] or null (no scaling)
