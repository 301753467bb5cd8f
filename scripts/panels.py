"""Side-by-side Workbench renders of one motion played several ways (keyed, KD without IKD, KD
with IKD): each way gets its own copy of the rig (and of the props), moved one panel to the
right of the one before, and one orthographic render per frame sees them all; cut at the panel
edges, the compared poses never overlap (needs bpy).

Frames may be rendered in any order: KD is history-free, and the copies play baked actions.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

WORLD_COLOUR = (0.86, 0.86, 0.84)
TARGET_COLOUR = (0.85, 0.08, 0.08, 1.0)


@dataclass
class Variant:
    """One panel: ``armature`` (with the meshes parented to it) playing ``action``, in
    ``colour``; ``shape_action`` plays on the shape keys of those meshes; ``targets`` are
    world points marked with a red ball."""

    label: str
    colour: tuple[float, float, float, float]
    armature: object
    action: str
    shape_action: str | None = None
    targets: list[np.ndarray] = field(default_factory=list)


@dataclass
class _Copy:
    arm: object
    parts: list
    markers: list
    offset: np.ndarray  # the copy's origin relative to the first variant's

    def move(self, shift: np.ndarray) -> None:
        """Move the copy (its parts follow the armature) and its markers by ``shift``."""
        from mathutils import Matrix

        self.arm.matrix_world = Matrix.Translation(tuple(shift)) @ self.arm.matrix_world
        for marker in self.markers:
            marker.location = tuple(np.array(marker.location) + shift)


def copy_rig(obj, suffix: str, own_shapes: bool):
    """A copy of an armature object and of the meshes parented to it (armature modifiers
    pointed at the copy; with ``own_shapes`` each mesh gets its own data and shape keys)."""
    import bpy

    collection = bpy.context.scene.collection
    arm = obj.copy()
    arm.name = obj.name + suffix
    collection.objects.link(arm)
    for pb in arm.pose.bones:  # bone constraints aimed at the rig itself (Rigify's) follow
        for constraint in pb.constraints:
            if getattr(constraint, "target", None) == obj:
                constraint.target = arm
    parts = []
    for child in obj.children:
        if child.type != "MESH":
            continue
        part = child.copy()
        if own_shapes:
            part.data = child.data.copy()
        collection.objects.link(part)
        part.parent = arm
        part.matrix_parent_inverse = child.matrix_parent_inverse.copy()
        for modifier in part.modifiers:
            if modifier.type == "ARMATURE" and modifier.object == obj:
                modifier.object = arm
        parts.append(part)
    return arm, parts


def _marker(name: str, location, radius: float):
    import bmesh
    import bpy

    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=16, v_segments=8, radius=radius)
    bm.to_mesh(mesh)
    bm.free()
    obj = bpy.data.objects.new(name, mesh)
    obj.location = tuple(location)
    obj.color = TARGET_COLOUR
    bpy.context.scene.collection.objects.link(obj)
    return obj


def world_corners(obj) -> list[np.ndarray]:
    """The corners of an object's evaluated bounding box in world space."""
    import bpy

    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    matrix = evaluated.matrix_world
    return [np.array(matrix @ type(matrix.translation)(c)) for c in evaluated.bound_box]


def _points(copy: _Copy, focus: tuple[str, ...]) -> list[np.ndarray]:
    """Where the copy is now, relative to its own origin: its focus bones (all bones when
    empty) and, without focus, its meshes' bounding boxes."""
    arm = copy.arm
    points = [
        np.array(arm.matrix_world @ getattr(pb, end))
        for pb in arm.pose.bones
        if not focus or pb.name in focus
        for end in ("head", "tail")
    ]
    if not focus:
        points += [c for part in copy.parts for c in world_corners(part)]
    points += [np.array(m.location) for m in copy.markers]
    return [p - copy.offset for p in points]


def _fit(points: np.ndarray, view, size: tuple[int, int], margin: float):
    """The centre of ``points``, the camera rotation that looks at them from direction
    ``view``, its right axis, and the world units per pixel that fit them ``margin`` times
    over into a render of ``size``."""
    from mathutils import Vector

    centre = (points.min(axis=0) + points.max(axis=0)) / 2.0
    rotation = (-Vector(view).normalized()).to_track_quat("-Z", "Y")
    right = np.array(rotation @ Vector((1.0, 0.0, 0.0)))
    up = np.array(rotation @ Vector((0.0, 1.0, 0.0)))
    relative = points - centre
    width = np.ptp(relative @ right) + 1e-3
    height = np.ptp(relative @ up) + 1e-3
    per_pixel = margin * max(width / size[0], height / size[1])
    return centre, rotation, right, per_pixel


def _add_camera(scene, name: str, centre, rotation, view, scale: float):
    """An orthographic camera at ``centre`` seen from ``view``, ``scale`` across its longer
    side; it becomes the scene's camera."""
    import bpy
    from mathutils import Vector

    data = bpy.data.cameras.new(name)
    data.type, data.ortho_scale, data.clip_end = "ORTHO", scale, 100.0
    camera = bpy.data.objects.new(name, data)
    scene.collection.objects.link(camera)
    camera.rotation_euler = rotation.to_euler()
    camera.location = Vector(tuple(centre)) + Vector(view).normalized() * 10.0
    scene.camera = camera
    return camera


def ortho_camera(
    scene, points: np.ndarray, view, size: tuple[int, int], margin: float, name: str = "IKDCamera"
):
    """An orthographic camera (the scene's camera now) looking at ``points`` from direction
    ``view``, ``margin`` times wider than they are in a render of ``size``."""
    centre, rotation, _, per_pixel = _fit(points, view, size, margin)
    # The orthographic scale spans the longer side of the render.
    return _add_camera(scene, name, centre, rotation, view, per_pixel * max(size))


@dataclass
class Stage:
    """The copies side by side in the scene and the camera that sees them all."""

    scene: object
    copies: list[_Copy]
    panel_width: int  # pixels
    directory: Path

    def render(self, frame: int) -> Path:
        """All the panels at ``frame`` side by side, as a PNG (overwritten next time)."""
        import bpy

        self.scene.frame_set(frame)
        path = self.directory / "panels.png"
        self.scene.render.filepath = str(path)
        bpy.ops.render.render(write_still=True)
        return path

    def shape_value(self, index: int, name: str) -> float:
        """The value of shape key ``name`` on variant ``index``'s first mesh, as played now."""
        return float(self.copies[index].parts[0].data.shape_keys.key_blocks[name].value)


def _setup_render(scene, size: tuple[int, int], anti_aliasing: str) -> None:
    import bpy

    world = bpy.data.worlds.new("IKDPanelWorld")
    world.color = WORLD_COLOUR
    scene.world = world
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.render_aa = anti_aliasing
    scene.view_settings.view_transform = "Standard"  # the world colour as given
    shading = scene.display.shading
    shading.light, shading.color_type = "STUDIO", "OBJECT"
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    settings = scene.render.image_settings
    settings.file_format, settings.color_mode, settings.compression = "PNG", "RGB", 15
    scene.render.dither_intensity = 0.0


@contextmanager
def staged(
    variants: list[Variant],
    view,
    frames,
    panel_size: tuple[int, int],
    focus: tuple[str, ...] = (),
    marker_radius: float = 0.02,
    anti_aliasing: str = "5",
    margin: float = 1.12,
    props: Sequence = (),
) -> Iterator[Stage]:
    """The scene set up to render ``variants`` side by side, a panel of ``panel_size`` each;
    every panel is framed alike, on every variant and the ``props`` (objects every panel
    shows, copied per panel) over all ``frames``, so panels and frames line up. Everything
    added is removed and the render settings are put back afterwards."""
    import bpy
    from mathutils import Matrix

    from scripts.scenes import assign_action

    scene = bpy.context.scene
    view_settings = scene.view_settings.view_transform
    saved = (
        scene.render.engine,
        scene.camera,
        scene.frame_current,
        scene.world,
        scene.display.render_aa,
        view_settings,
    )
    added, hidden, copies = [], [], []
    origin = np.array(variants[0].armature.matrix_world.translation)
    temporary = tempfile.TemporaryDirectory(prefix="ikd-panels-")
    try:
        for k, variant in enumerate(variants):
            arm, parts = copy_rig(
                variant.armature, f".panel{k}", own_shapes=variant.shape_action is not None
            )
            added += [arm, *parts]
            assign_action(arm, bpy.data.actions[variant.action])
            for obj in (arm, *parts):  # the copies play baked actions (toggling is costly)
                if obj.ikd.live_preview:
                    obj.ikd.live_preview = False
            for part in parts:
                part.color = variant.colour
                if variant.shape_action is not None and part.data.shape_keys is not None:
                    keys = part.data.shape_keys
                    if keys.animation_data is None:
                        keys.animation_data_create()
                    assign_action(keys, bpy.data.actions[variant.shape_action])
            markers = [
                _marker(f"IKDTarget.panel{k}.{j}", where, marker_radius)
                for j, where in enumerate(variant.targets)
            ]
            added += markers
            offset = np.array(variant.armature.matrix_world.translation) - origin
            copies.append(_Copy(arm, parts, markers, offset))
        for variant in variants:
            for obj in [variant.armature, *variant.armature.children_recursive]:
                if not obj.hide_render:
                    obj.hide_render = True
                    hidden.append(obj)
        points = []
        for frame in frames:
            scene.frame_set(int(frame))
            bpy.context.view_layer.update()
            for copy in copies:
                points += _points(copy, focus)
            points += [c for prop in props for c in world_corners(prop)]
        centre, rotation, right, per_pixel = _fit(np.array(points), view, panel_size, margin)
        spacing = right * per_pixel * panel_size[0]  # one panel to the right, in metres
        for k, copy in enumerate(copies):
            copy.move(k * spacing - copy.offset)
        for prop in props:
            for k in range(1, len(copies)):
                twin = prop.copy()
                scene.collection.objects.link(twin)
                twin.matrix_world = Matrix.Translation(tuple(k * spacing)) @ prop.matrix_world
                added.append(twin)
        size = (panel_size[0] * len(copies), panel_size[1])
        _setup_render(scene, size, anti_aliasing)
        middle = centre + spacing * (len(copies) - 1) / 2.0
        scale = per_pixel * max(size)  # the orthographic scale spans the longer side
        added.append(_add_camera(scene, "IKDPanelCamera", middle, rotation, view, scale))
        yield Stage(scene, copies, panel_size[0], Path(temporary.name))
    finally:
        for obj in hidden:
            obj.hide_render = False
        for obj in reversed(added):
            data = obj.data
            bpy.data.objects.remove(obj)
            if isinstance(data, bpy.types.Camera):
                bpy.data.cameras.remove(data)
            elif isinstance(data, bpy.types.Mesh) and data.users == 0:
                bpy.data.meshes.remove(data)
        engine, camera, current, world, aa, transform = saved
        if scene.world is not world:
            created = scene.world
            scene.world = world
            bpy.data.worlds.remove(created)
        scene.render.engine, scene.camera = engine, camera
        scene.display.render_aa = aa
        scene.view_settings.view_transform = transform
        scene.frame_set(current)
        temporary.cleanup()
