"""What solve, clear, bake and invalidation do for each kind of object: an armature's dynamic bones
(``armature``) or a mesh's dynamic shape keys (``mesh``)."""
