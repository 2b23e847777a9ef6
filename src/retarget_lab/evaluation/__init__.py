"""How good a fit is: MSE per region, every-frame errors, intervals over frames and seeds."""
