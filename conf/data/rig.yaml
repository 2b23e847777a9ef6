# A virtual capture session on a real rig (retarget_lab.rig_session): the ICT-FaceKit head performs a real
# Live Link Face take; an actor with another identity wears 52 face + 6 rigid markers. Loads in about 3 s.
# Paths are relative to the working directory (run `retarget-lab data=rig` from the project root), or set
# RETARGET_LAB_SHARED to the folder that holds data/ (default ../shared, beside the project).
# rig: an OBJ rig folder (ICT layout) or "procedural"; curves: one Live Link Face CSV or a list (one take each).
_target_: retarget_lab.rig_session.load_rig_session
rig: ${oc.env:RETARGET_LAB_SHARED,../shared}/data/ict-facekit
curves: ${oc.env:RETARGET_LAB_SHARED,../shared}/data/livelinkface/alex_rom_3.csv
seed: 0
train_poses: farthest   # farthest (n_train frames far apart in weight space) | peaks | facs
n_train: 40
n_val_frames: 40
n_test_frames: 80
rate: 120.0             # capture rate in Hz; the curves are resampled to it
identity_scale: 1.0     # std of the actor's identity coefficients (ICT identity000..004)
expressiveness: 0.2     # the actor's deltas scaled per region by 1 +- this
head_rotation_deg: 5.0
head_translation_mm: 20.0
noise_mm: 0.2
gap_rate: 1.0           # occlusion gaps per second, each 3..max_gap_frames long; labelled frames stay clean
max_gap_frames: 20
block_seconds: 8.0      # the take is cut into blocks: 3 train, 1 val, 1 test per group of 5
guard_seconds: 0.5      # labelled frames keep this far from a block of another split
label_noise: 0.0
