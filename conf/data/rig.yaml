# A virtual capture session on a real rig (retarget_lab.data.rig_session): the ICT-FaceKit head performs a real
# Live Link Face take; an actor with another identity wears 52 face + 6 rigid markers. Loads in about 3 s.
# Both ship packed inside the package (retarget_lab.data.rig_asset, MIT-licensed, see retarget_lab/assets/).
# rig: "ict" (the packed ICT-FaceKit cut), an OBJ rig folder (ICT layout, e.g. the full kit) or "procedural";
# curves: "alex_rom_3" (the packed take) or one Live Link Face CSV or a list (one take each). Paths are
# relative to the working directory.
_target_: retarget_lab.data.rig_session.load_rig_session
rig: ict
curves: alex_rom_3
seed: 0
train_poses: farthest   # farthest (n_train frames far apart in weight space) | peaks | facs
n_train: 40
n_val_frames: 40
n_test_frames: 80
rate: 120.0             # capture rate in Hz; the curves are resampled to it
identity_scale: 1.0     # std of the actor's identity coefficients (ICT identity000..004)
expressiveness: 0.2     # the actor's deltas scaled per region by 1 +- this
actor_perturbation: 0.0 # the actor's deltas off the character's, per shape and per vertex (relative std; 0: off)
head_rotation_deg: 5.0
head_translation_mm: 20.0
noise_mm: 0.2
gap_rate: 1.0           # occlusion gaps per second, each 3..max_gap_frames long; labelled frames stay clean
max_gap_frames: 20
block_seconds: 8.0      # the take is cut into blocks: 3 train, 1 val, 1 test per group of 5
guard_seconds: 0.5      # labelled frames keep this far from a block of another split
label_noise: 0.0
