"""The reproduction report of Costigan et al. (2014), claim by claim: rules, runs, claims, sweeps, figures, render."""
