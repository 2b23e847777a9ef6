# The embedded virtual capture session (retarget_lab.data.embedded): generated in about a second, no files.
_target_: retarget_lab.data.embedded.make_session
seed: 0                   # the actor, the performance and the noise
n_poses: 33               # training poses: the paper's 25 AUs + 8 combinations, then documented extras
noise_mm: 0.2             # per-marker measurement noise (standard deviation, mm)
head_rotation_deg: 4.0    # amplitude of the rigid head rotation
head_translation_mm: 20.0 # amplitude of the rigid head translation
gap_rate: 1.0             # occlusion gaps per second of capture in the clips
max_gap_frames: 20        # longest gap
label_noise: 0.05         # the "artist's" labelling noise on the weights
n_val_frames: 9           # labelled validation frames from the clips (hyper-parameters are selected on these)
n_test_frames: 9          # labelled test frames from the clips (the paper's 9)
rate: 120.0               # capture rate, Hz
identity_jitter: 0.03     # how much the actor's face differs from the template
