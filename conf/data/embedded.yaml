# The embedded virtual capture session (retarget_lab.synthetic): generated in about a second, no files.
_target_: retarget_lab.synthetic.make_session
seed: 0
