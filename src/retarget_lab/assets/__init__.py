"""Packed third-party data of the real-rig benchmark (see README.md here and retarget_lab.data.rig_asset)."""
