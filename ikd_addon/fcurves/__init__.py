"""Numpy model of Blender F-curves (keyframes only: no modifiers, no drivers).

Why: the solver works on whole trajectories in numpy, and the keys it writes back must give the
trajectory it computed *as Blender evaluates them*. So this package reproduces Blender's own
``FCurve.evaluate`` (``fcurve_eval_keyframes`` in ``blenkernel/intern/fcurve.cc``), for one curve
(``evaluate``) or for all curves of a rig at once (``evaluate_many``, same bits), gives curve
slopes, and builds corrected curves (``with_offset``) that leave the animator's curve untouched
outside the corrected frame range.

Modules, by subject:

- ``codes``: Blender's enum codes (interpolation, easing, handle and key types) and constants;
- ``keys``: ``FCurveKeys``, one curve's keyframes as numpy arrays;
- ``bezier``: Bezier segments after Blender's handle correction, solving x(u) = frame;
- ``easing``: the easing interpolations (Back, Bounce, Elastic, ...);
- ``evaluate``: ``evaluate`` and ``evaluate_many``, extrapolation included;
- ``slopes``: ``slope``, d value / d frame;
- ``offsets``: ``with_offset``, a curve plus a smooth bump, exact outside the bump;
- ``ranges``: the keys that decide a frame range (``cropped``), slices and joins.

The public names are importable from here (``from ikd_addon.fcurves import FCurveKeys``). This
package must never import ``bpy`` or ``mathutils``.
"""

from __future__ import annotations

from .codes import (
    AUTO,
    BACK,
    BEZIER,
    BLENDER_KEY_THRESHOLD,
    BOUNCE,
    CIRC,
    CONSTANT,
    CUBIC,
    DEFAULT_AMPLITUDE,
    DEFAULT_BACK,
    DEFAULT_PERIOD,
    EASE_IN,
    EASE_IN_OUT,
    EASE_OUT,
    EASINGS,
    ELASTIC,
    EXPO,
    EXTRAPOLATIONS,
    HANDLE_TYPES,
    HD_ALIGNED,
    HD_AUTO,
    HD_AUTO_CLAMPED,
    HD_FREE,
    HD_VECTOR,
    INTERPOLATIONS,
    KEY_TOLERANCE,
    KEYFRAME_TYPES,
    LINEAR,
    QUAD,
    QUART,
    QUINT,
    SINE,
    names,
)
from .evaluate import evaluate, evaluate_many
from .keys import FCurveKeys
from .offsets import with_offset
from .ranges import cropped, deciding_keys, joined, key_range
from .slopes import slope

__all__ = [
    "AUTO",
    "BACK",
    "BEZIER",
    "BLENDER_KEY_THRESHOLD",
    "BOUNCE",
    "CIRC",
    "CONSTANT",
    "CUBIC",
    "DEFAULT_AMPLITUDE",
    "DEFAULT_BACK",
    "DEFAULT_PERIOD",
    "EASE_IN",
    "EASE_IN_OUT",
    "EASE_OUT",
    "EASINGS",
    "ELASTIC",
    "EXPO",
    "EXTRAPOLATIONS",
    "HANDLE_TYPES",
    "HD_ALIGNED",
    "HD_AUTO",
    "HD_AUTO_CLAMPED",
    "HD_FREE",
    "HD_VECTOR",
    "INTERPOLATIONS",
    "KEYFRAME_TYPES",
    "KEY_TOLERANCE",
    "LINEAR",
    "QUAD",
    "QUART",
    "QUINT",
    "SINE",
    "FCurveKeys",
    "cropped",
    "deciding_keys",
    "evaluate",
    "evaluate_many",
    "joined",
    "key_range",
    "names",
    "slope",
    "with_offset",
]
