"""The names the tool itself writes beside a user's blendshape and region names, reserved so no user name can
take their place: one declaration, and the one check every loader calls (`check_names`).

A blendshape name becomes a column of the weights CSV (`frame`, `time`, the shapes, then the flag columns:
retarget_lab.inference.retarget's `weights_table`), of `<take>_std.csv` (`frame`, `time`, the shapes), of a
session folder's labels.csv (`take`, `frame`, `split`, the shapes) and truth/*.csv (`frame`, `split`, the
shapes). A region name becomes a key beside `overall` (the whole-face MSE) in metrics.json (`mse`,
`baseline_mse`, `frame_errors`, `every_frame`) and in a sweep's trial attributes (`mse/<split>/<region>`, the
objective), the value of the `region` option in a sweep's tables (where an unset option reads `none`), and the
suffix of the per-region flag columns (`missing_<region>`, ...). A user name equal to one of these would overwrite
the tool's column or key, or be overwritten by it (or, for `frame` and `time`, crash the retarget), so it is
refused at load with one line naming the file (or the object) and the name.

Marker names reserve nothing: they are only ever values (a list in model.json, C3D/TRC labels), never a column or
key beside the tool's own. The match is exact and case-sensitive (`Overall`, `TIME` are free): pandas columns, CSV
headers, JSON keys and Blender shape keys are all case-sensitive, so `TIME` and `time` are two columns and never
collide.
"""

from __future__ import annotations

from collections.abc import Iterable

from retarget_lab.errors import RetargetError

RIGID = "rigid"  # the region of the stabilisation markers (data.session.RIGID is this one)

WEIGHTS = "weights.csv"  # what a message calls retarget-lab-retarget's CSV

# Blendshape names the tool writes as columns of its own beside the shapes -> where.
RESERVED_COLUMNS: dict[str, str] = {
    "frame": f"the frame column of {WEIGHTS}, <take>_std.csv, labels.csv and truth/*.csv",
    "time": f"the time column of {WEIGHTS} and <take>_std.csv",
    "take": "the take column of labels.csv",
    "split": "the split column of labels.csv and truth/*.csv",
    "unstable": f"the flag column of {WEIGHTS}",
    "uncertain": f"the flag column of {WEIGHTS}",
    "rigid_residual_mm": f"the stabilisation residual column of {WEIGHTS}",
    "rigid_dropped": f"the dropped-rigid-markers column of {WEIGHTS}",
}

# Prefixes of the per-region flag columns of the weights CSV (<prefix><region>): no blendshape may start with one.
REGION_FLAG_PREFIXES: tuple[str, ...] = ("missing_", "implausible_", "extrapolated_", "pinned_")

# Region names the tool uses as keys of its own beside the regions -> where.
RESERVED_REGIONS: dict[str, str] = {
    "overall": "the whole-face MSE in metrics.json (mse/<split>/overall, the sweep objective)",
    RIGID: "the stabilisation markers, which hold no blendshapes",
    # reports.tables writes an unset `region` option as "none" and reads "none" as every region
    "none": "an unset region option in a sweep's tables (config/region 'none': every region)",
}

# The weights CSV's own columns: what a reader of it (retarget-lab-preview) leaves out of the shapes.
WEIGHTS_KEYS = ("frame", "time")
WEIGHTS_FLAGS = ("unstable", "uncertain", "rigid_residual_mm", "rigid_dropped")


def is_flag_column(column: str) -> bool:
    """Whether a weights-CSV column is one of the tool's (frame, time or a flag), not a blendshape's curve."""
    return column in WEIGHTS_KEYS or column in WEIGHTS_FLAGS or column.startswith(REGION_FLAG_PREFIXES)


def shape_problem(name: str) -> str | None:
    """Why `name` cannot be a blendshape name, or None."""
    if name in RESERVED_COLUMNS:
        return f"shape name {name!r} is reserved for {RESERVED_COLUMNS[name]}; rename it"
    prefix = next((p for p in REGION_FLAG_PREFIXES if name.startswith(p)), None)
    if prefix is not None:
        return (
            f"shape name {name!r} starts with {prefix!r}, reserved for the per-region flag columns of {WEIGHTS} "
            f"({prefix}<region>); rename it"
        )
    return None


def region_problem(name: str) -> str | None:
    """Why `name` cannot be the region of a blendshape, or None."""
    if name in RESERVED_REGIONS:
        fix = "give its blendshapes another region" if name == RIGID else "rename it"
        return f"region name {name!r} is reserved for {RESERVED_REGIONS[name]}; {fix}"
    return None


def check_names(where: str, shapes: Iterable[str] = (), regions: Iterable[str] = (), regions_where: str = "") -> None:
    """Refuse the first reserved blendshape name of `shapes` or region name of `regions` (the regions that hold
    blendshapes) as RetargetError(where, ...), or `regions_where` for a region when given: the one check every
    door a name comes in through calls (session folders, saved models, OBJ rigs, CaptureSession.validate)."""
    for name in shapes:
        problem = shape_problem(str(name))
        if problem:
            raise RetargetError(where, problem)
    for name in regions:
        problem = region_problem(str(name))
        if problem:
            raise RetargetError(regions_where or where, problem)
