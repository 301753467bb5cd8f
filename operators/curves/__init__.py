"""F-curves across Blender versions (channelbags, ``action.fcurves``) and keys moved in bulk."""
