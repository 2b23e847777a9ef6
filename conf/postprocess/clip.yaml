# Every predicted weight clipped to [0, 1], the range a blendshape slider accepts.
name: clip
