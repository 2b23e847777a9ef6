# The bad-input corpus: one broken input per case, with the exact one-line error it must give.
#
# tests/test_reliability_inputs.py builds a small valid capture-session folder at test time
# (retarget_lab.data.embedded.make_session(seed=0), every take cut down to its labelled frames plus every 40th frame,
# saved with retarget_lab.io.save_session), applies the case's `recipe` to a copy, and checks that
#   - `retarget-lab data=session data.path=DIR hydra.run.dir=OUT [overrides]` exits with status 2, prints exactly
#     one stderr line `error: <where>: <problem>`, no traceback, and leaves no metrics.json in OUT;
#   - the direct `loader` call (if any) raises RetargetError with the same `<where>: <problem>`.
# `file` is relative to the session folder (the message names it as DIR/file); `option` is a config option.
#
# Keys: id, recipe (a function in test_reliability_inputs.RECIPES), args, file | option, loader, overrides, problem;
# target (what an option case's recipe breaks, relative to the session folder); out: finished (OUT already holds a
# finished run; {out} in problem is OUT).

# ---------------------------------------------------------------------------------------------- C3D takes
- id: c3d-empty
  recipe: write_bytes
  file: takes/neutral.c3d
  args: {data: ""}
  loader: read_c3d
  problem: empty file

- id: c3d-not-c3d
  recipe: write_bytes
  file: takes/neutral.c3d
  args: {data: "frame,x,y,z\n1,0.5,0.5,0.5\n"}
  loader: read_c3d
  problem: not a C3D file (no C3D header signature)

- id: c3d-shorter-than-header
  recipe: truncate
  file: takes/neutral.c3d
  args: {size: 300}
  loader: read_c3d
  problem: truncated C3D file (300 bytes, shorter than the 512-byte header)

- id: c3d-truncated-in-parameters
  recipe: truncate
  file: takes/neutral.c3d
  args: {size: 1000}
  loader: read_c3d
  problem: truncated C3D file (1000 bytes, the parameter section ends at byte 2048)

- id: c3d-truncated-in-data
  recipe: truncate
  file: takes/neutral.c3d
  args: {size: 20000}
  loader: read_c3d
  problem: truncated C3D file (20000 bytes, the header promises 27536)

- id: c3d-unknown-processor
  recipe: set_byte
  file: takes/neutral.c3d
  args: {offset: 515, value: 99}
  loader: read_c3d
  problem: corrupt C3D file (unknown processor type 99)

- id: c3d-missing-labels
  recipe: replace_bytes
  file: takes/neutral.c3d
  args: {old: LABELS, new: XABELS}
  loader: read_c3d
  problem: no point labels (POINT:LABELS is missing or empty)

- id: c3d-duplicate-labels
  recipe: raw_c3d
  file: takes/neutral.c3d
  args: {rename: {LTemple: RTemple, LBrowInner: RBrowInner}}
  loader: read_c3d
  problem: "duplicate point labels: RBrowInner, RTemple"

- id: c3d-non-ascii-label
  recipe: raw_c3d
  file: takes/neutral.c3d
  args: {rename: {MouthCornerL: "CommissureLèvre"}}
  loader: read_c3d
  problem: non-ASCII point label 'CommissureLèvre'

- id: c3d-zero-frames
  recipe: set_u16
  file: takes/neutral.c3d
  args: {offset: 8, value: 0}
  loader: read_c3d
  problem: has no frames

- id: c3d-all-nan-markers
  recipe: raw_c3d
  file: takes/neutral.c3d
  args: {nan_markers: all}
  loader: read_c3d
  problem: marker 'HeadFrontLeft' is occluded in every frame (and 58 more)

- id: c3d-rigid-marker-always-occluded
  recipe: raw_c3d
  file: takes/neutral.c3d
  args: {nan_markers: [NoseBridge]}
  loader: read_c3d
  problem: marker 'NoseBridge' is occluded in every frame

- id: c3d-take-lacks-a-marker
  recipe: drop_marker
  file: takes/neutral.c3d
  args: {marker: Chin}
  loader: load_session
  problem: missing marker 'Chin' named in session.yaml

- id: c3d-other-rate
  recipe: raw_c3d
  file: takes/neutral.c3d
  args: {rate: 100.0}
  loader: load_session
  problem: rate 100 Hz differs from the session rate 120 Hz

# ---------------------------------------------------------------------------------------------- TRC takes
- id: trc-ragged-row
  recipe: trc_edit
  file: takes/neutral.trc
  args: {line: 7, append: "\t1.0"}
  loader: read_trc
  problem: "line 7: 180 cells, expected 179 (Frame#, Time and 3 per marker for 59 markers)"

- id: trc-short-row
  recipe: trc_edit
  file: takes/neutral.trc
  args: {line: 9, cut_cells: 4}
  loader: read_trc
  problem: "line 9: 175 cells, expected 179 (Frame#, Time and 3 per marker for 59 markers)"

- id: trc-text-in-coordinates
  recipe: trc_edit
  file: takes/neutral.trc
  args: {line: 8, cell: 5, value: "n/a"}
  loader: read_trc
  problem: "line 8: 'n/a' is not a number"

- id: trc-frame-number-text
  recipe: trc_edit
  file: takes/neutral.trc
  args: {line: 8, cell: 0, value: "2a"}
  loader: read_trc
  problem: "line 8: Frame# '2a' is not a whole number"

- id: trc-frame-numbers-repeat
  recipe: trc_edit
  file: takes/neutral.trc
  args: {line: 8, cell: 0, value: "1"}
  loader: read_trc
  problem: "line 8: Frame# 1 does not follow 1 (must increase)"

- id: trc-not-trc
  recipe: trc_edit
  file: takes/neutral.trc
  args: {line: 1, value_line: "Frame,Time,X,Y,Z"}
  loader: read_trc
  problem: not a TRC file (line 1 must start with PathFileType, then 4 header lines)

- id: trc-bad-rate
  recipe: trc_edit
  file: takes/neutral.trc
  args: {line: 3, cell: 0, value: "fast"}
  loader: read_trc
  problem: "line 3: DataRate is missing or not a number"

- id: trc-empty
  recipe: trc_edit
  file: takes/neutral.trc
  args: {empty: true}
  loader: read_trc
  problem: empty file

# Issue 25: what int() and float() read that a TRC does not mean, an absurd rate, a frame span the rows cannot fill.
- id: trc-frame-number-underscore
  recipe: trc_edit
  file: takes/neutral.trc
  args: {line: 8, cell: 0, value: "8_4"}
  loader: read_trc
  problem: "line 8: Frame# '8_4' is not a whole number"

- id: trc-frame-number-sign
  recipe: trc_edit
  file: takes/neutral.trc
  args: {line: 8, cell: 0, value: "+2"}
  loader: read_trc
  problem: "line 8: Frame# '+2' is not a whole number"

- id: trc-frame-number-arabic-indic
  recipe: trc_edit
  file: takes/neutral.trc
  args: {line: 8, cell: 0, value: "\u0662"}
  loader: read_trc
  problem: "line 8: Frame# '\u0662' is not a whole number"

- id: trc-frame-span-beyond-rows
  recipe: trc_edit
  file: takes/neutral.trc
  args: {line: 33, cell: 0, value: "3000000"}
  loader: read_trc
  problem: "frame numbers 1..3000000 span 3000000 frames but the file holds 27 rows; at most 10 x the rows (frames the file skips are occluded ones)"

- id: trc-coordinate-underscore
  recipe: trc_edit
  file: takes/neutral.trc
  args: {line: 8, cell: 5, value: "1_0"}
  loader: read_trc
  problem: "line 8: '1_0' is not a number"

- id: trc-rate-tiny
  recipe: trc_edit
  file: takes/neutral.trc
  args: {line: 3, cell: 0, value: "1e-300"}
  loader: read_trc
  problem: "line 3: DataRate 1e-300: frame rate must be between 1 and 100000 Hz, got 1e-300"

- id: trc-rate-infinite
  recipe: trc_edit
  file: takes/neutral.trc
  args: {line: 3, cell: 0, value: "inf"}
  loader: read_trc
  problem: "line 3: DataRate inf: frame rate must be between 1 and 100000 Hz, got inf"

# ---------------------------------------------------------------------------------------------- labels CSV
- id: labels-unknown-take
  recipe: labels_set
  file: labels.csv
  args: {row: 0, column: take, value: angry}
  loader: read_labels
  problem: "line 2: unknown take 'angry'"

- id: labels-frame-out-of-range
  recipe: labels_set
  file: labels.csv
  args: {row: 0, column: frame, value: "5000"}
  loader: read_labels
  problem: "line 2: frame 5000 out of range for take 'facs' (152 frames, counted from 0)"

- id: labels-negative-frame
  recipe: labels_set
  file: labels.csv
  args: {row: 1, column: frame, value: "-1"}
  loader: read_labels
  problem: "line 3: frame -1 out of range for take 'facs' (152 frames, counted from 0)"

- id: labels-frame-not-a-number
  recipe: labels_set
  file: labels.csv
  args: {row: 2, column: frame, value: "twelve"}
  loader: read_labels
  problem: "line 4, column 'frame': 'twelve' is not a frame number"

- id: labels-unknown-shape
  recipe: labels_add_column
  file: labels.csv
  args: {name: tongueOut, value: "0.0"}
  loader: read_labels
  problem: "unknown blendshapes: tongueOut"

- id: labels-duplicate-shape
  recipe: labels_add_column
  file: labels.csv
  args: {name: jawOpen, value: "0.0"}
  loader: read_labels
  problem: "duplicate columns: jawOpen"

- id: labels-missing-shape
  recipe: labels_drop_column
  file: labels.csv
  args: {name: eyeBlinkLeft}
  loader: read_labels
  problem: "missing blendshape columns: eyeBlinkLeft"

- id: labels-text-weight
  recipe: labels_set
  file: labels.csv
  args: {row: 3, column: jawOpen, value: wide}
  loader: read_labels
  problem: "line 5, column 'jawOpen': 'wide' is not a number"

- id: labels-nan-weight
  recipe: labels_set
  file: labels.csv
  args: {row: 4, column: browInnerUp, value: NaN}
  loader: read_labels
  problem: "line 6, column 'browInnerUp': 'NaN' is not a finite weight"

- id: labels-missing-weight
  recipe: labels_set
  file: labels.csv
  args: {row: 4, column: browInnerUp, value: ""}
  loader: read_labels
  problem: "line 6, column 'browInnerUp': missing weight"

- id: labels-weight-far-above-one
  recipe: labels_set
  file: labels.csv
  args: {row: 5, column: mouthSmileLeft, value: "37.5"}
  loader: read_labels
  problem: "line 7, column 'mouthSmileLeft': weight 37.5 is outside [0, 1]"

- id: labels-weight-far-below-zero
  recipe: labels_set
  file: labels.csv
  args: {row: 5, column: mouthSmileLeft, value: "-2"}
  loader: read_labels
  problem: "line 7, column 'mouthSmileLeft': weight -2 is outside [0, 1]"

- id: labels-unknown-split
  recipe: labels_set
  file: labels.csv
  args: {row: 0, column: split, value: holdout}
  loader: read_labels
  problem: "line 2: unknown split 'holdout' (use train, val or test)"

- id: labels-frame-twice
  recipe: labels_set
  file: labels.csv
  args: {row: 1, copy_row: 0}
  loader: read_labels
  problem: "line 3: frame 3 of take 'facs' is already labelled on line 2"

- id: labels-short-row
  recipe: labels_drop_cell
  file: labels.csv
  args: {row: 0}
  loader: read_labels
  problem: "line 2: 53 cells, the header has 54"

- id: labels-empty
  recipe: write_bytes
  file: labels.csv
  args: {data: ""}
  loader: read_labels
  problem: empty file

- id: labels-no-train-frames
  recipe: labels_set
  file: labels.csv
  args: {column: split, value: val, all_rows: true}
  loader: load_session
  problem: no frames labelled 'train'

- id: labels-frame-underscore
  recipe: labels_set
  file: labels.csv
  args: {row: 1, column: frame, value: "1_0"}
  loader: read_labels
  problem: "line 3, column 'frame': '1_0' is not a frame number"

- id: labels-frame-arabic-indic
  recipe: labels_set
  file: labels.csv
  args: {row: 1, column: frame, value: "\u0661"}
  loader: read_labels
  problem: "line 3, column 'frame': '\u0661' is not a frame number"

- id: labels-weight-underscore
  recipe: labels_set
  file: labels.csv
  args: {row: 0, column: jawOpen, value: "0_5"}
  loader: read_labels
  problem: "line 2, column 'jawOpen': '0_5' is not a number"

# ---------------------------------------------------------------------------------------------- layout YAML
- id: yaml-unknown-marker
  recipe: layout_set
  file: session.yaml
  args: {key: markers, name: GhostMarker, value: lower}
  loader: load_session
  problem: marker 'GhostMarker' is in no take

- id: yaml-region-without-markers
  recipe: layout_set
  file: session.yaml
  args: {key: shapes, name: jawOpen, value: chin}
  loader: load_session
  problem: region 'chin' has blendshapes but no markers

- id: yaml-region-without-shapes
  recipe: layout_set
  file: session.yaml
  args: {key: markers, name: Chin, value: chin}
  loader: load_session
  problem: region 'chin' has markers but no blendshapes

- id: yaml-empty-markers
  recipe: layout_set
  file: session.yaml
  args: {key: markers, value: {}}
  loader: load_session
  problem: "'markers' must be a non-empty mapping of name -> region"

- id: yaml-two-rigid-markers
  recipe: layout_set
  file: session.yaml
  args: {key: markers, name: [HeadFrontLeft, HeadFrontRight, HeadBackLeft, HeadBackRight, LTemple], value: upper}
  loader: load_session
  problem: needs at least 3 markers in region 'rigid' for stabilisation, has 2

- id: yaml-unknown-key
  recipe: layout_set
  file: session.yaml
  args: {key: fps, value: 120}
  loader: load_session
  problem: "unknown key 'fps' (expected name, rate, units, takes, markers, shapes, meta)"

- id: yaml-not-yaml
  recipe: write_bytes
  file: session.yaml
  args: {data: "markers: {HeadFrontLeft: rigid\nshapes: [\n"}
  loader: load_session
  problem: not valid YAML (line 2)

- id: yaml-missing
  recipe: remove
  file: session.yaml
  loader: load_session
  problem: file not found

- id: yaml-duplicate-key
  recipe: append_text
  file: session.yaml
  args: {text: "rate: 60.0\n"}
  loader: load_session
  problem: duplicate key 'rate' (line 125)

- id: yaml-alias
  recipe: append_text
  file: session.yaml
  args: {text: "meta:\n  a: &a [1, 2]\n  b: *a\n"}
  loader: load_session
  problem: anchors and aliases (&name, *name) are not allowed (line 126)

- id: yaml-fifo
  recipe: make_fifo
  file: session.yaml
  loader: load_session
  problem: not a regular file (a FIFO, socket or device); refused

- id: labels-fifo
  recipe: make_fifo
  file: labels.csv
  loader: read_labels
  problem: not a regular file (a FIFO, socket or device); refused

- id: takes-none
  recipe: remove
  file: takes
  loader: load_session
  problem: no takes (*.c3d or *.trc files)

# reserved names (retarget_lab.pipeline.reserved): a blendshape or region named like a column or key the tool writes beside
# them. The recipes rename it everywhere a user would (session.yaml, labels.csv; model.json), so only the name is at fault.
- id: yaml-reserved-shape-unstable
  recipe: rename_shape
  file: session.yaml
  args: {old: jawOpen, new: unstable}
  loader: load_session
  problem: "shape name 'unstable' is reserved for the flag column of weights.csv; rename it"

- id: yaml-reserved-shape-frame
  recipe: rename_shape
  file: session.yaml
  args: {old: browInnerUp, new: frame}
  loader: load_session
  problem: "shape name 'frame' is reserved for the frame column of weights.csv, <take>_std.csv, labels.csv and truth/*.csv; rename it"

- id: yaml-reserved-shape-time
  recipe: rename_shape
  file: session.yaml
  args: {old: eyeBlinkLeft, new: time}
  loader: load_session
  problem: "shape name 'time' is reserved for the time column of weights.csv and <take>_std.csv; rename it"

- id: yaml-reserved-shape-split
  recipe: rename_shape
  file: session.yaml
  args: {old: jawOpen, new: split}
  loader: load_session
  problem: "shape name 'split' is reserved for the split column of labels.csv and truth/*.csv; rename it"

- id: yaml-reserved-shape-missing-prefix
  recipe: rename_shape
  file: session.yaml
  args: {old: browInnerUp, new: missing_upper}
  loader: load_session
  problem: "shape name 'missing_upper' starts with 'missing_', reserved for the per-region flag columns of weights.csv (missing_<region>); rename it"

- id: yaml-reserved-shape-implausible-prefix
  recipe: rename_shape
  file: session.yaml
  args: {old: jawOpen, new: implausible_lower}
  loader: load_session
  problem: "shape name 'implausible_lower' starts with 'implausible_', reserved for the per-region flag columns of weights.csv (implausible_<region>); rename it"

- id: yaml-reserved-shape-extrapolated-prefix
  recipe: rename_shape
  file: session.yaml
  args: {old: eyeBlinkLeft, new: extrapolated_eyes}
  loader: load_session
  problem: "shape name 'extrapolated_eyes' starts with 'extrapolated_', reserved for the per-region flag columns of weights.csv (extrapolated_<region>); rename it"

- id: yaml-reserved-shape-rigid-residual
  recipe: rename_shape
  file: session.yaml
  args: {old: jawOpen, new: rigid_residual_mm}
  loader: load_session
  problem: "shape name 'rigid_residual_mm' is reserved for the stabilisation residual column of weights.csv; rename it"

- id: yaml-reserved-region-overall
  recipe: rename_region
  file: session.yaml
  args: {old: eyes, new: overall}
  loader: load_session
  problem: "region name 'overall' is reserved for the whole-face MSE in metrics.json (mse/<split>/overall, the sweep objective); rename it"

- id: yaml-reserved-region-none
  recipe: rename_region
  file: session.yaml
  args: {old: upper, new: none}
  loader: load_session
  problem: "region name 'none' is reserved for an unset region option in a sweep's tables (config/region 'none': every region); rename it"

- id: yaml-reserved-region-rigid-for-shapes
  recipe: layout_set
  file: session.yaml
  args: {key: shapes, name: jawOpen, value: rigid}
  loader: load_session
  problem: "region name 'rigid' is reserved for the stabilisation markers, which hold no blendshapes; give its blendshapes another region"

- id: model-reserved-shape-unstable
  recipe: model_rename
  file: model/model.json
  args: {shape: [jawOpen, unstable]}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: layout.shape_names: shape name 'unstable' is reserved for the flag column of weights.csv; rename it"

- id: model-reserved-shape-time
  recipe: model_rename
  file: model/model.json
  args: {shape: [browInnerUp, time]}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: layout.shape_names: shape name 'time' is reserved for the time column of weights.csv and <take>_std.csv; rename it"

- id: model-reserved-shape-pinned-prefix
  recipe: model_rename
  file: model/model.json
  args: {shape: [eyeBlinkLeft, pinned_eyes]}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: layout.shape_names: shape name 'pinned_eyes' starts with 'pinned_', reserved for the per-region flag columns of weights.csv (pinned_<region>); rename it"

- id: model-reserved-shape-rigid-dropped
  recipe: model_rename
  file: model/model.json
  args: {shape: [jawOpen, rigid_dropped]}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: layout.shape_names: shape name 'rigid_dropped' is reserved for the dropped-rigid-markers column of weights.csv; rename it"

- id: model-reserved-region-overall
  recipe: model_rename
  file: model/model.json
  args: {region: [lower, overall]}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: layout.shape_regions: region name 'overall' is reserved for the whole-face MSE in metrics.json (mse/<split>/overall, the sweep objective); rename it"

- id: yaml-name-null
  recipe: layout_set
  file: session.yaml
  args: {key: name, value: null}
  loader: load_session
  problem: "name must be a non-empty text (quote it if it looks like a number), got None"

- id: yaml-name-empty
  recipe: layout_set
  file: session.yaml
  args: {key: name, value: "  "}
  loader: load_session
  problem: "name must be a non-empty text (quote it if it looks like a number), got '  '"

- id: yaml-name-number
  recipe: layout_set
  file: session.yaml
  args: {key: name, value: 2024}
  loader: load_session
  problem: "name must be a non-empty text (quote it if it looks like a number), got 2024"

- id: yaml-rate-tiny
  recipe: layout_set
  file: session.yaml
  args: {key: rate, value: 1.0e-300}
  loader: load_session
  problem: "frame rate must be between 1 and 100000 Hz, got 1e-300"

# ---------------------------------------------------------------------------------------------- config values
- id: config-negative-epochs
  overrides: [model=ann, model.epochs=-3]
  option: model.epochs
  problem: must be an integer >= 1, got -3

- id: config-zero-learning-rate
  overrides: [model=ann, model.learning_rate=0]
  option: model.learning_rate
  problem: must be a number > 0, got 0

- id: config-pca-variance-zero
  overrides: [preprocess.pca_variance=0]
  option: preprocess.pca_variance
  problem: must be a number in (0, 1], got 0

- id: config-pca-variance-above-one
  overrides: [preprocess.pca_variance=1.5]
  option: preprocess.pca_variance
  problem: must be a number in (0, 1], got 1.5

- id: config-pca-more-components-than-samples
  overrides: [preprocess.pca_components=40]
  option: preprocess.pca_components
  problem: asks for 40 components but the region has only 33 training samples (at most 33)

- id: config-unknown-kernel
  overrides: [model.kernel=sinc]
  option: model.kernel
  problem: unknown kernel 'sinc' (choose from multiquadric, inverse, gaussian, linear, cubic, quintic, thin_plate)

- id: config-unknown-activation
  overrides: [model=ann, model.activation=relu6]
  option: model.activation
  problem: unknown value 'relu6' (choose from sigmoid, tanh)

- id: config-unknown-trainer
  overrides: [model=ann, model.trainer=minibatch]
  option: model.trainer
  problem: unknown value 'minibatch' (choose from online, batch)

# typed options (retarget_lab.experiments.options): checked by type and range before the data is loaded
- id: config-boolean-as-text
  overrides: [preprocess.regions=off]
  option: preprocess.regions
  problem: must be true or false, got 'off'

- id: config-integer-as-boolean
  overrides: [model=ann, model.epochs=true]
  option: model.epochs
  problem: must be an integer >= 1, got True

- id: config-integer-as-fraction
  overrides: [preprocess.pca_components=2.7]
  option: preprocess.pca_components
  problem: must be an integer >= 1, got 2.7

- id: config-number-as-text
  overrides: [model=ann, model.learning_rate=abc]
  option: model.learning_rate
  problem: must be a number > 0, got 'abc'

- id: config-seed-as-text
  overrides: [seed=abc]
  option: seed
  problem: must be an integer seed in [0, 4294967295], got 'abc'

- id: config-layer-size-as-text
  overrides: [model=ann, "model.hidden=[10,x]"]
  option: model.hidden[1]
  problem: must be an integer layer size in [1, 100000], got 'x'

- id: config-layers-over-memory
  overrides: [model=ann, "model.hidden=[50000,50000]"]
  option: model.hidden
  problem: layers [50000, 50000] need about 74.5 GiB, more than the 8 GiB budget (RETARGET_LAB_MAX_MEMORY_GB)

- id: config-shape-grid-too-fine
  overrides: [model.shape_step=1e-7]
  option: model.shape_step
  problem: the shape grid would have 4e+07 values (2 * shape_width / shape_step + 1); at most 100000 (raise shape_step)

# every option typed and bounded (issue 25): seeds within numpy's range, epochs against memory, unknown keys
# named (with the closest known one), interpolations that do not resolve, Hydra's own errors: one line each
- id: config-seed-beyond-numpy
  overrides: [model=ann, model.epochs=2, "seed=999999999999999999999999"]
  option: seed
  problem: "must be an integer seed in [0, 4294967295], got 999999999999999999999999"

- id: config-seed-negative
  overrides: [seed=-1]
  option: seed
  problem: "must be an integer seed in [0, 4294967295], got -1"

- id: config-seed-2-to-the-32
  overrides: [model=ann, model.seed=4294967296]
  option: model.seed
  problem: "must be an integer seed in [0, 4294967295], got 4294967296"

- id: config-seed-fraction
  overrides: [poses.seed=1.5]
  option: poses.seed
  problem: "must be an integer seed in [0, 4294967295], got 1.5"

- id: config-seed-float-spelling
  overrides: [seed=1e3]
  option: seed
  problem: "must be an integer seed in [0, 4294967295], got 1000.0 (write 1000)"

- id: config-epochs-over-memory
  overrides: [model=ann, model.epochs=1000000000000]
  option: model.epochs
  problem: 1000000000000 epochs need about 2.24e+04 GiB for the per-epoch sample orders and curves, more than the 8 GiB budget (RETARGET_LAB_MAX_MEMORY_GB)

- id: config-epochs-float-spelling
  overrides: [model=ann, model.epochs=1e3]
  option: model.epochs
  problem: must be an integer >= 1, got 1000.0 (write 1000)

- id: config-data-path-unset-variable
  overrides: ["data.path=${oc.env:RETARGET_LAB_TEST_UNSET}"]
  option: data.path
  problem: "${oc.env:RETARGET_LAB_TEST_UNSET}: environment variable RETARGET_LAB_TEST_UNSET is not set (or give a default: ${oc.env:RETARGET_LAB_TEST_UNSET,...})"

- id: config-run-dir-unset-variable
  overrides: ["hydra.run.dir=${oc.env:RETARGET_LAB_TEST_UNSET}/out"]
  option: hydra.run.dir
  problem: "${oc.env:RETARGET_LAB_TEST_UNSET}: environment variable RETARGET_LAB_TEST_UNSET is not set (or give a default: ${oc.env:RETARGET_LAB_TEST_UNSET,...})"

- id: config-model-key-unset-variable
  overrides: ["model.kernel=${oc.env:RETARGET_LAB_TEST_UNSET}"]
  option: model.kernel
  problem: "${oc.env:RETARGET_LAB_TEST_UNSET}: environment variable RETARGET_LAB_TEST_UNSET is not set (or give a default: ${oc.env:RETARGET_LAB_TEST_UNSET,...})"

- id: config-interpolation-to-no-key
  overrides: ["model.smooth=${nope}"]
  option: model.smooth
  problem: "${nope}: no key 'nope' in the config"

- id: config-unknown-model-key
  overrides: [+model.kernal=linear]
  option: model.kernal
  problem: "unknown option; did you mean model.kernel? (known: name, kernel, epsilon, smooth, shape_search, shape_width, shape_step, select_on)"

- id: config-unknown-ann-key
  overrides: [model=ann, +model.learning_rte=0.1]
  option: model.learning_rte
  problem: "unknown option; did you mean model.learning_rate? (known: name, hidden, activation, optimizer, learning_rate, epochs, loss_reduction, init, trainer, seed, device, region_hidden)"

- id: config-unknown-top-level-key
  overrides: [+sed=3]
  option: sed
  problem: "unknown option; did you mean seed? (known: poses, seed, objective, region, overwrite, curves_format, data, model, preprocess, postprocess, trial, hydra)"

- id: config-unknown-preprocess-key
  overrides: [+preprocess.whitten=false]
  option: preprocess.whitten
  problem: "unknown option; did you mean preprocess.whiten? (known: stabilise, refine_iterations, regions, standardise, pca_variance, pca_components, whiten, scale)"

- id: config-unknown-data-key
  overrides: [+data.pth=x]
  option: data.pth
  problem: "unknown option; did you mean data.path? (known: path)"

- id: config-report-every-zero
  overrides: [trial.report_every=0]
  option: trial.report_every
  problem: must be an integer >= 1, got 0

- id: config-key-not-in-config
  overrides: [objectiv=test]
  option: objectiv
  problem: "unknown option; did you mean objective? (known: hydra, data, preprocess, model, postprocess, seed, poses, objective, region, curves_format, overwrite, trial)"

- id: config-no-such-group-option
  overrides: [model=rbfm]
  option: model
  problem: "no config 'rbfm' (choose from ann, blendfit, gp, krr, rbfi, rbfn)"

- id: config-hydra-option-of-wrong-type
  overrides: [hydra.job.chdir=maybe]
  option: hydra.job.chdir
  problem: "Value 'maybe' is not a valid bool (type str)"

# labelled frames with missing markers: left out of every metric; a split left with none is an error
- id: config-every-val-frame-unstable
  recipe: occlude_split
  target: .
  args: {split: val, marker: Chin}
  option: data
  problem: "no 'val' frame left: all 9 labelled val frames have missing markers (monologue:3, sad:11, anger:8 and 6 more)"

# one run per run dir
- id: config-run-dir-holds-a-finished-run
  out: finished
  option: hydra.run.dir
  problem: "{out} holds a finished run; choose another folder or pass overwrite=true"

- id: config-overwrite-as-text
  overrides: [overwrite=yes]
  option: overwrite
  problem: must be true or false, got 'yes'

# postprocess.* (issue 28, retarget_lab.pipeline.postprocess): checked with the other options, before the data
- id: config-savgol-even-window
  overrides: [postprocess=savgol, postprocess.window=8]
  option: postprocess.window
  problem: must be an odd number of frames, got 8

- id: config-savgol-order-not-below-window
  overrides: [postprocess=savgol, postprocess.window=5, postprocess.order=5]
  option: postprocess.order
  problem: must be less than postprocess.window (5), got 5

- id: config-savgol-window-as-fraction
  overrides: [postprocess=savgol, postprocess.window=7.5]
  option: postprocess.window
  problem: must be an integer in [3, 10001], got 7.5

- id: config-one-euro-zero-cutoff
  overrides: [postprocess=one_euro, postprocess.min_cutoff=0]
  option: postprocess.min_cutoff
  problem: must be a number > 0, got 0

- id: config-one-euro-negative-beta
  overrides: [postprocess=one_euro, postprocess.beta=-0.5]
  option: postprocess.beta
  problem: must be a number >= 0, got -0.5

- id: config-blendfit-unknown-source
  overrides: [model=blendfit, model.source=mesh]
  option: model.source
  problem: unknown source 'mesh' (choose from labels, rig)

- id: config-blendfit-negative-l1
  overrides: [model=blendfit, model.l1=-0.5]
  option: model.l1
  problem: must be a number >= 0, got -0.5

- id: config-blendfit-rig-source-without-a-rig
  overrides: [model=blendfit, model.source=rig]
  option: model.source
  problem: rig needs a session built from a rig (data=rig); this one has none

- id: config-blendfit-non-convex-exclusion
  overrides: [model=blendfit, model.exclusion=5]
  option: model.exclusion
  problem: 5.0 makes the solve non-convex; use a value below model.l2

- id: session-folder-missing
  recipe: remove
  file: .
  loader: load_session
  problem: session folder not found

# ---------------------------------------------------------------------------------------------- other commands
# `command` runs that console script with `overrides` as its argv ({dir}: the case's folder, which also holds
# model/ (an RBFN trained on it) and weights.csv (that model's weights for the neutral take); {out}: a fresh
# output folder). The one-line contract is the same: exit 2, one stderr line, no traceback.
- id: retarget-take-in-other-units
  recipe: scale_take
  file: takes/happy.c3d
  args: {factor: 0.1}
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "the rigid markers are 0.1 times as far apart as in the model's training data: the take is not in the declared units ('mm') or not this marker set"

- id: retarget-swapped-labels
  recipe: raw_c3d
  file: takes/happy.c3d
  args: {rename: {Chin: LBrowInner, LBrowInner: Chin}}
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "markers far from where the model puts them in most frames: LBrowInner (100%), Chin (100%); are the labels swapped or wrong?"

- id: retarget-plausibility-not-positive
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv", "--plausibility", "0"]
  option: --plausibility
  problem: must be a number in (0, 100], got 0

- id: retarget-plausibility-switches-the-check-off
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv", "--plausibility", "1e300"]
  option: --plausibility
  problem: must be a number in (0, 100], got 1e+300

- id: retarget-smooth-below-precision
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv", "--smooth", "1e-300"]
  option: --smooth
  problem: "must be between 0.006 and 60 Hz for {dir}/takes/happy.c3d (120 Hz: at least 0.0001 x and below half the rate), got 1e-300"

- id: retarget-smooth-not-a-number
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv", "--smooth", "abc"]
  option: --smooth
  problem: "invalid float value: 'abc'"

- id: retarget-smooth-infinite
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv", "--smooth", "inf"]
  option: --smooth
  problem: must be a cutoff frequency > 0 Hz, got inf

- id: retarget-max-gap-absurd
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv", "--max-gap", "1e300"]
  option: --max-gap
  problem: "must be a number of seconds in [0, 60], got 1e+300"

- id: retarget-max-gap-nan
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv", "--max-gap", "nan"]
  option: --max-gap
  problem: "must be a number of seconds in [0, 60], got nan"

- id: retarget-uncertainty-negative
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv", "--uncertainty", "-1"]
  option: --uncertainty
  problem: must be a std > 0 in weight units, got -1.0

- id: retarget-unknown-flag
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv", "--smoth", "5"]
  option: retarget-lab-retarget
  problem: "unrecognized arguments: --smoth 5"

- id: model-unknown-kernel
  recipe: model_edit
  file: model/model.json
  args: {key: [models, upper, params, kernel], value: sinc}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: models.upper.params.kernel: unknown kernel 'sinc' (choose from multiquadric, inverse, gaussian, linear, cubic, quintic, thin_plate)"

- id: model-duplicate-marker
  recipe: model_edit
  file: model/model.json
  args: {key: [layout, marker_names, 9], value: LTemple}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: layout.marker_names: duplicate names: LTemple"

- id: model-zero-scale
  recipe: model_edit
  file: model/model.json
  args: {key: [preprocess, scale], value: [0, 0]}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: preprocess.scale: must be [low, high] with low < high, or null; got [0, 0]"

- id: model-complex-epsilon
  recipe: model_edit
  file: model/model.json
  args: {key: [models, upper, params, epsilon], value: {scalar: 0.5, dtype: "<c16"}}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: ValueError scalar dtype '<c16' is not a real number type"

- id: model-negative-extrapolation-limit
  recipe: model_edit
  file: model/model.json
  args: {key: [extrapolation, limits, lower], value: -1.0}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: extrapolation.limits.lower: must be a distance > 0, got -1.0"

- id: model-extrapolation-limit-of-no-region
  recipe: model_edit
  file: model/model.json
  args: {key: [extrapolation, limits, nose], value: 1.0}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: extrapolation.limits.nose: names no fitted region"

# Model integrity (issue 25): the layout's invariants, every array used and bounded before decompressing, and
# the content hash: a model changed after it was saved is refused even where every value is plausible.
- id: model-coefficients-scaled
  recipe: model_array
  file: model/arrays.npz
  args: {name: models/upper/coef_, scale: 1000}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "array 'models/upper/coef_' does not match its sha256 in model.json: changed or damaged after saving"

- id: model-coefficients-int8
  recipe: model_array
  file: model/arrays.npz
  args: {name: models/lower/coef_, dtype: int8}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "array 'models/lower/coef_' is |i1 [33, 30], model.json says <f8 [33, 30]"

- id: model-centres-float32
  recipe: model_array
  file: model/arrays.npz
  args: {name: models/eyes/centres_, dtype: float32}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "array 'models/eyes/centres_' is <f4 [33, 10], model.json says <f8 [33, 10]"

- id: model-coefficients-int8-declared
  recipe: model_array
  file: model/model.json
  args: {name: models/lower/coef_, dtype: int8, declare: true}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "content_sha256 does not match its content: model.json was edited or damaged after it was saved"

- id: model-arrays-truncated
  recipe: truncate
  file: model/arrays.npz
  args: {size: 6000}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "not a readable .npz archive (BadZipFile: File is not a zip file)"

- id: model-hash-removed
  recipe: model_edits
  file: model/model.json
  args: {edits: [], drop: [[content_sha256]]}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "content_sha256 is missing but its arrays carry hashes: the hash was removed"

- id: model-hash-edited
  recipe: model_edit
  file: model/model.json
  args: {key: [content_sha256], value: "0000000000000000000000000000000000000000000000000000000000000000"}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "content_sha256 does not match its content: model.json was edited or damaged after it was saved"

- id: model-array-hash-edited
  recipe: model_edit
  file: model/model.json
  args: {key: [arrays, models/upper/coef_, sha256], value: "1111111111111111111111111111111111111111111111111111111111111111"}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "content_sha256 does not match its content: model.json was edited or damaged after it was saved"

- id: model-kernel-edited
  recipe: model_edit
  file: model/model.json
  args: {key: [models, upper, params, kernel], value: gaussian}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "content_sha256 does not match its content: model.json was edited or damaged after it was saved"

- id: model-two-rigid-markers
  recipe: model_edit
  file: model/model.json
  args: {key: [layout, rigid_markers], value: [HeadFrontLeft, HeadFrontRight]}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: layout.rigid_markers: needs at least 3 rigid markers to stabilise, has 2"

- id: model-rigid-not-its-region
  recipe: model_edit
  file: model/model.json
  args: {key: [layout, rigid_markers, 6], value: MidForehead}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: layout.rigid_markers: must be exactly the markers of region 'rigid': MidForehead, NoseBridge"

- id: model-region-without-markers
  recipe: model_edits
  file: model/model.json
  args: {edits: [[[layout, marker_regions, LUpperLid], upper], [[layout, marker_regions, RUpperLid], upper], [[layout, marker_regions, LUpperLidOuter], upper], [[layout, marker_regions, RUpperLidOuter], upper], [[layout, marker_regions, LLowerLid], upper], [[layout, marker_regions, RLowerLid], upper], [[layout, marker_regions, LEyeInner], upper], [[layout, marker_regions, REyeInner], upper], [[layout, marker_regions, LEyeOuter], upper], [[layout, marker_regions, REyeOuter], upper], [[layout, marker_regions, LUnderEye], upper], [[layout, marker_regions, RUnderEye], upper]]}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: layout.marker_regions: region 'eyes' has blendshapes but no markers"

- id: model-marker-without-region
  recipe: model_edits
  file: model/model.json
  args: {edits: [], drop: [[layout, marker_regions, Chin]]}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: layout.marker_regions: no region for Chin"

- id: model-region-of-no-shape
  recipe: model_edit
  file: model/model.json
  args: {key: [layout, shape_regions, notashape], value: upper}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "invalid model: layout.shape_regions: names not in layout.shape_names: notashape"

- id: model-unused-member
  recipe: model_extra_array
  file: model/model.json
  args: {name: junk, size: 268435456}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "declares arrays the model does not use: junk"

- id: model-member-beyond-the-layout
  recipe: model_extra_array
  file: model/model.json
  args: {name: models/upper/junk_, size: 268435456, use: [models, upper, state, junk_]}
  loader: load_retargeter
  command: retarget-lab-retarget
  overrides: ["{dir}/model", "{dir}/takes/happy.c3d", "--out", "{out}/w.csv"]
  problem: "array 'models/upper/junk_': shape [268435456] has a dimension larger than the layout allows (32768)"

- id: report-out-not-a-folder
  command: retarget-lab-report
  overrides: ["{dir}", "--out", "{dir}/labels.csv"]
  option: --out
  problem: "cannot write to {dir}/labels.csv: {dir}/labels.csv is not a folder"

- id: report-not-a-sweep
  command: retarget-lab-report
  overrides: ["{dir}", "--out", "{out}/report"]
  file: .
  problem: "no optuna.db here: not a retarget_optuna sweep directory (or not started)"

- id: preview-take-of-another-length
  command: retarget-lab-preview
  overrides: ["{dir}/weights.csv", "--take", "{dir}/takes/happy.c3d", "--frame", "0", "--out", "{out}/f.png"]
  option: --take
  problem: "has 32 frames, the weights 27: not the same take"

- id: preview-all-weights-nan
  recipe: weights_nan
  target: weights.csv
  command: retarget-lab-preview
  overrides: ["{dir}/weights.csv", "--gif", "{out}/a.gif"]
  option: --gif
  problem: "every frame of {dir}/weights.csv is flagged (NaN weights): nothing to animate"

- id: preview-weights-fifo
  recipe: make_fifo
  file: weights.csv
  loader: read_weights
  command: retarget-lab-preview
  overrides: ["{dir}/weights.csv", "--curves", "{out}/c.png"]
  problem: not a regular file (a FIFO, socket or device); refused
