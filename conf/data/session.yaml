# A capture-session folder (docs/session_format.md): retarget-lab data=session data.path=DIR
# Make an example with: retarget-lab-export-session DIR
_target_: retarget_lab.io.load_session
path: ???
