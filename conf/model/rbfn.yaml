# RBF network with scipy's Rbf kernels (section 3.1); the shape parameter is searched on a grid (section 5.2).
name: rbfn
kernel: multiquadric     # multiquadric | inverse | gaussian | linear | cubic | quintic | thin_plate
epsilon: null            # a fixed shape parameter; null = search the grid (or scipy's default if no search)
smooth: 0.0              # ridge term subtracted from the diagonal, as scipy's Rbf does
shape_search: true
shape_width: 2.0         # grid = mean distance between training inputs +- width ...
shape_step: 0.01         # ... in steps of shape_step; non-positive values skipped
select_on: val           # val | test (test is the paper's choice; the output marks it optimistic)
