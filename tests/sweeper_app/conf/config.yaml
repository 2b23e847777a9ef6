# The toy job of the sweeper tests: an "epochs" loop whose loss curve decreases towards a level set by
# the params (best at x = 2, opt = adam, a small network).
defaults:
  - override hydra/sweeper: retarget_optuna
  - _self_

x: 0.0
opt: adam        # adam | sgd (sgd is worse by 1)
layers: [10]     # each layer adds 0.01
epochs: 10
sleep: 0.0       # seconds per epoch, so that a test can kill a sweep mid-trial
mode: ok         # ok | raise | diverge (returns NaN) | prune | two (returns [loss, epochs])

trial:           # filled by the sweeper for each job
  storage: null
  study: null
  id: null
  report_every: 1

hydra:
  job:
    chdir: false
