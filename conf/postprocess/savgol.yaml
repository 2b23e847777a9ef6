# A Savitzky-Golay filter over each take's frames (scipy.signal.savgol_filter), then clip to [0, 1].
name: savgol
window: 9  # frames, odd, > order (9 frames: 75 ms at 120 Hz)
order: 2   # the local polynomial's degree
