"""The property groups: the names other scripts rely on (``Object.ikd``, ``PoseBone.ikd``...)."""
