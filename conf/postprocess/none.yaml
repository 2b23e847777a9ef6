# No postprocessing: the model's raw output, as in the paper (retarget_lab.pipeline.postprocess).
name: none
